"""Parameters of the DEM material, sample and loading, as frozen dataclasses.

Each class validates itself on construction and raises :class:`ParameterError` (a ``ValueError``)
whose message names the field and what is wrong; the material-file loader adds the file and the
key path. Units are given in the ``#:`` comments; everything is SI.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field


class ParameterError(ValueError):
    """An invalid parameter value. ``field`` names the offending field."""

    def __init__(self, field_name: str, message: str):
        super().__init__(f"{field_name}: {message}")
        self.field = field_name
        self.reason = message


def _require(condition: bool, field_name: str, message: str) -> None:
    if not condition:
        raise ParameterError(field_name, message)


def _finite(value: float) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


@dataclass(frozen=True, kw_only=True)
class ContactLaw:
    """Linear contact law with Coulomb friction and rolling resistance (DESIGN.md, "Contact law").

    k_n = 2·Y·R_A·R_B/(R_A+R_B), k_s = α·k_n, k_r = β_r·R_A·R_B·k_s; walls k_n = Y_w·R.
    """

    young: float  #: Pa, contact modulus Y
    stiffness_ratio: float = 0.1  #: -, α = k_s/k_n, in (0, 1]
    friction_deg: float  #: deg, inter-particle friction angle φ, in [0, 90)
    rolling_beta: float = 0.0  #: -, rolling stiffness coefficient β_r ≥ 0 (0 switches rolling off)
    rolling_eta: float | None = None  #: -, plastic rolling limit |M| ≤ η_r·R̄·F_n; None = elastic
    twisting_beta: float = 0.0  #: -, twisting stiffness coefficient (0 = off)
    twisting_eta: float | None = None  #: -, plastic twisting limit |M_t| ≤ η_t·R̄·F_n; None = elastic
    wall_young: float | None = None  #: Pa, wall-particle modulus Y_w (k_n = Y_w·R); None = young
    density: float  #: kg/m³, particle density
    #: "incremental" (moments integrated from the relative angular velocity; caps allowed) or
    #: "total" (M = k_r·θ_r from the relative rotation since contact, the seed paper's Eq. 4; elastic)
    rolling_form: str = "incremental"

    def __post_init__(self):
        _require(_finite(self.young) and self.young > 0, "young", f"must be a positive modulus in Pa, got {self.young!r}")
        _require(_finite(self.stiffness_ratio) and 0 < self.stiffness_ratio <= 1, "stiffness_ratio",
                 f"must be in (0, 1], got {self.stiffness_ratio!r}")
        _require(_finite(self.friction_deg) and 0 <= self.friction_deg < 90, "friction_deg",
                 f"must be in [0, 90) degrees, got {self.friction_deg!r}")
        _require(_finite(self.rolling_beta) and self.rolling_beta >= 0, "rolling_beta",
                 f"must be >= 0, got {self.rolling_beta!r}")
        _require(self.rolling_eta is None or (_finite(self.rolling_eta) and self.rolling_eta >= 0), "rolling_eta",
                 f"must be >= 0 or absent, got {self.rolling_eta!r}")
        _require(_finite(self.twisting_beta) and self.twisting_beta >= 0, "twisting_beta",
                 f"must be >= 0, got {self.twisting_beta!r}")
        _require(self.twisting_eta is None or (_finite(self.twisting_eta) and self.twisting_eta >= 0), "twisting_eta",
                 f"must be >= 0 or absent, got {self.twisting_eta!r}")
        _require(self.wall_young is None or (_finite(self.wall_young) and self.wall_young > 0), "wall_young",
                 f"must be a positive modulus in Pa or absent, got {self.wall_young!r}")
        _require(_finite(self.density) and self.density > 0, "density",
                 f"must be a positive density in kg/m^3, got {self.density!r}")
        _require(self.rolling_form in ("incremental", "total"), "rolling_form",
                 f"must be 'incremental' or 'total', got {self.rolling_form!r}")
        for name in ("rolling_eta", "twisting_eta"):
            _require(self.rolling_form == "incremental" or getattr(self, name) is None, name,
                     "a plastic cap needs rolling_form = 'incremental' (the total form M = k_r·θ_r is elastic)")

    @property
    def friction(self) -> float:
        """tan φ, the Coulomb coefficient."""
        return math.tan(math.radians(self.friction_deg))


@dataclass(frozen=True, kw_only=True)
class SizeDistribution:
    """Particle radii, uniform in [r_min, r_max] (by number)."""

    kind: str = "uniform"  #: distribution family; only "uniform" by number for now
    r_min: float  #: m, smallest radius
    r_max: float  #: m, largest radius

    def __post_init__(self):
        _require(self.kind == "uniform", "kind", f"must be 'uniform', got {self.kind!r}")
        _require(_finite(self.r_min) and self.r_min > 0, "r_min", f"must be a positive radius in m, got {self.r_min!r}")
        _require(_finite(self.r_max) and self.r_max > 0, "r_max", f"must be a positive radius in m, got {self.r_max!r}")
        _require(self.r_min <= self.r_max, "r_min", f"r_min = {self.r_min} is larger than r_max = {self.r_max}")

    @property
    def r_mean(self) -> float:
        return 0.5 * (self.r_min + self.r_max)


@dataclass(frozen=True, kw_only=True)
class SampleSettings:
    """How the consolidated sample is made (DESIGN.md stage 1)."""

    n_particles: int  #: -, number of spheres (≥ 50)
    seed: int = 1  #: -, random seed of the cloud
    box_aspect: tuple[float, float, float] = (1.0, 1.0, 1.0)  #: -, box proportions x:y:z
    initial_porosity: float = 0.75  #: -, porosity of the loose cloud before radius expansion
    compaction_friction_deg: float = 5.0  #: deg, friction during radius expansion (controls density)
    p0: float  #: Pa, isotropic consolidation stress
    #: Pa, stress at which the radius expansion stops (default p0); the packing is consolidated
    #: there and then to p0, so that samples of one preparation stress share a density at any p0
    preparation_p0: float | None = None
    #: -, void ratio e = n/(1 − n) of the packing at preparation_p0 (default p0): the friction under
    #: the servo is lowered from the material's until e reaches it; compaction_friction_deg is then
    #: unused (None: the radius expansion at compaction_friction_deg sets the density)
    target_void_ratio: float | None = None
    void_ratio_tolerance: float = 0.005  #: -, |e − target_void_ratio| accepted
    stress_tolerance: float = 0.005  #: -, relative wall-stress error accepted at the end
    unbalanced_tolerance: float = 1e-3  #: -, unbalanced-force ratio accepted at the end
    damping: float = 0.2  #: -, local non-viscous damping coefficient
    dt_safety: float = 0.3  #: -, fraction of the critical timestep

    def __post_init__(self):
        _require(isinstance(self.n_particles, int) and self.n_particles >= 50, "n_particles",
                 f"must be an integer >= 50, got {self.n_particles!r}")
        _require(isinstance(self.seed, int) and self.seed >= 0, "seed", f"must be an integer >= 0, got {self.seed!r}")
        _require(len(self.box_aspect) == 3 and all(_finite(a) and a > 0 for a in self.box_aspect), "box_aspect",
                 f"must be three positive numbers, got {self.box_aspect!r}")
        _require(_finite(self.initial_porosity) and 0.36 < self.initial_porosity < 0.99, "initial_porosity",
                 f"must be in (0.36, 0.99), got {self.initial_porosity!r}")
        _require(_finite(self.compaction_friction_deg) and 0 <= self.compaction_friction_deg < 90,
                 "compaction_friction_deg", f"must be in [0, 90) degrees, got {self.compaction_friction_deg!r}")
        _require(_finite(self.p0) and self.p0 > 0, "p0", f"must be a positive stress in Pa, got {self.p0!r}")
        _require(self.preparation_p0 is None or (_finite(self.preparation_p0) and self.preparation_p0 > 0),
                 "preparation_p0", f"must be a positive stress in Pa or absent, got {self.preparation_p0!r}")
        _require(self.target_void_ratio is None or (_finite(self.target_void_ratio) and 0 < self.target_void_ratio < 5),
                 "target_void_ratio", f"must be a void ratio in (0, 5) or absent, got {self.target_void_ratio!r}")
        _require(_finite(self.void_ratio_tolerance) and 0 < self.void_ratio_tolerance < 0.5, "void_ratio_tolerance",
                 f"must be in (0, 0.5), got {self.void_ratio_tolerance!r}")
        _require(_finite(self.stress_tolerance) and 0 < self.stress_tolerance < 1, "stress_tolerance",
                 f"must be in (0, 1), got {self.stress_tolerance!r}")
        _require(_finite(self.unbalanced_tolerance) and 0 < self.unbalanced_tolerance < 1, "unbalanced_tolerance",
                 f"must be in (0, 1), got {self.unbalanced_tolerance!r}")
        _require(_finite(self.damping) and 0 <= self.damping < 1, "damping", f"must be in [0, 1), got {self.damping!r}")
        _require(_finite(self.dt_safety) and 0 < self.dt_safety <= 1, "dt_safety",
                 f"must be in (0, 1], got {self.dt_safety!r}")


#: What each stress path holds constant: the major principal stress, the minor one, or the mean.
HOLDS = ("sigma1", "sigma3", "p")


@dataclass(frozen=True, kw_only=True)
class PathSpec:
    """A stress path: one stress held constant and the intermediate-stress ratio b held fixed.

    The deviator grows from the isotropic state until failure or the strain limit. With z the axial
    direction: b = 0 puts σ1 on z (σx = σy = σ3), b = 1 puts σ3 on z (σx = σy = σ1), other b put
    σ1 on z, σ2 on x, σ3 on y. Holding σ3 raises σ1 (CD, LC); holding σ1 lowers σ3 (LE, AE);
    holding p does both (CMS, deviatoric paths).
    """

    name: str  #: label used in datasets, e.g. "CD" or "b0.4"
    hold: str  #: "sigma1", "sigma3" or "p"
    b: float  #: -, (σ2−σ3)/(σ1−σ3) in [0, 1]
    family: str = "custom"  #: "meridian", "deviatoric" or "custom"

    def __post_init__(self):
        _require(isinstance(self.name, str) and self.name.strip() != "", "name", "must be a non-empty label")
        _require(self.hold in HOLDS, "hold", f"must be one of {', '.join(HOLDS)}, got {self.hold!r}")
        _require(_finite(self.b) and 0 <= self.b <= 1, "b", f"must be in [0, 1], got {self.b!r}")
        _require(self.family in ("meridian", "deviatoric", "custom"), "family",
                 f"must be meridian, deviatoric or custom, got {self.family!r}")


#: The five meridian paths of the reference study (laterals x, y equal; z axial).
MERIDIAN_PATHS = {
    "CD": PathSpec(name="CD", hold="sigma3", b=0.0, family="meridian"),   # conventional drained compression
    "CMS": PathSpec(name="CMS", hold="p", b=0.0, family="meridian"),      # compression at constant mean stress
    "LE": PathSpec(name="LE", hold="sigma1", b=0.0, family="meridian"),   # lateral extension
    "AE": PathSpec(name="AE", hold="sigma1", b=1.0, family="meridian"),   # axial extension
    "LC": PathSpec(name="LC", hold="sigma3", b=1.0, family="meridian"),   # lateral compression
}


def deviatoric_path(b: float) -> PathSpec:
    """The constant-p path at intermediate-stress ratio ``b``, labelled like ``b0.4``."""
    return PathSpec(name=f"b{b:g}", hold="p", b=float(b), family="deviatoric")


CONTROL_MODES = ("stress", "mixed")


@dataclass(frozen=True, kw_only=True)
class LoadingSettings:
    """How the stress paths are driven (DESIGN.md, "Control modes")."""

    control: str = "mixed"  #: "stress" (reference) or "mixed" (strain-driven with servo constraints)
    strain_rate: float | None = None  #: 1/s, driving strain rate; exclusive with inertial_number
    inertial_number: float | None = None  #: -, I = ε̇·d̄·sqrt(ρ/p); exclusive with strain_rate
    max_shear_strain_meridian: float = 0.10  #: -, ε_q limit of the meridian paths
    max_shear_strain_deviatoric: float = 0.20  #: -, ε_q limit of the deviatoric paths
    record_interval: float = 0.002  #: -, ε_q between two records
    damping: float = 0.2  #: -, local non-viscous damping coefficient
    dt_safety: float = 0.3  #: -, fraction of the critical timestep
    stress_increment: float = 0.02  #: -, stress-mode target step as a fraction of p0
    equilibrium_tolerance: float = 1e-3  #: -, unbalanced-force ratio that ends a stress-mode sub-step
    energy_interval: int = 100  #: steps between energy-bookkeeping updates (0 = off)
    servo_gain: float = 0.5  #: -, fraction of a wall's stress error closed per step via its stiffness
    stress_tolerance: float = 0.005  #: -, stress mode: wall stresses within this fraction of p0 count as on target
    runaway_strain: float = 0.03  #: -, stress mode: ε_q growth under one target step that counts as failure
    post_peak_strain: float | None = None  #: -, mixed: end this far in ε_q past a clear q/p peak (None: to the limit)

    def __post_init__(self):
        _require(self.control in CONTROL_MODES, "control", f"must be 'stress' or 'mixed', got {self.control!r}")
        _require((self.strain_rate is None) != (self.inertial_number is None), "strain_rate",
                 "give exactly one of strain_rate and inertial_number")
        if self.strain_rate is not None:
            _require(_finite(self.strain_rate) and self.strain_rate > 0, "strain_rate",
                     f"must be a positive rate in 1/s, got {self.strain_rate!r}")
        if self.inertial_number is not None:
            _require(_finite(self.inertial_number) and 0 < self.inertial_number < 1, "inertial_number",
                     f"must be in (0, 1), got {self.inertial_number!r}")
        for name in ("max_shear_strain_meridian", "max_shear_strain_deviatoric", "record_interval"):
            value = getattr(self, name)
            _require(_finite(value) and 0 < value < 1, name, f"must be a strain in (0, 1), got {value!r}")
        _require(self.record_interval < min(self.max_shear_strain_meridian, self.max_shear_strain_deviatoric),
                 "record_interval", "must be smaller than the strain limits")
        _require(_finite(self.damping) and 0 <= self.damping < 1, "damping", f"must be in [0, 1), got {self.damping!r}")
        _require(_finite(self.dt_safety) and 0 < self.dt_safety <= 1, "dt_safety",
                 f"must be in (0, 1], got {self.dt_safety!r}")
        _require(_finite(self.stress_increment) and 0 < self.stress_increment < 1, "stress_increment",
                 f"must be in (0, 1), got {self.stress_increment!r}")
        _require(_finite(self.equilibrium_tolerance) and 0 < self.equilibrium_tolerance < 1, "equilibrium_tolerance",
                 f"must be in (0, 1), got {self.equilibrium_tolerance!r}")
        _require(isinstance(self.energy_interval, int) and self.energy_interval >= 0, "energy_interval",
                 f"must be an integer >= 0, got {self.energy_interval!r}")
        _require(_finite(self.servo_gain) and 0 < self.servo_gain <= 1, "servo_gain",
                 f"must be in (0, 1], got {self.servo_gain!r}")
        _require(_finite(self.stress_tolerance) and 0 < self.stress_tolerance < 0.5, "stress_tolerance",
                 f"must be in (0, 0.5), got {self.stress_tolerance!r}")
        _require(_finite(self.runaway_strain) and 0 < self.runaway_strain < 1, "runaway_strain",
                 f"must be a strain in (0, 1), got {self.runaway_strain!r}")
        _require(self.post_peak_strain is None or (_finite(self.post_peak_strain) and 0 < self.post_peak_strain < 1),
                 "post_peak_strain", f"must be a strain in (0, 1) or absent, got {self.post_peak_strain!r}")


@dataclass(frozen=True, kw_only=True)
class PathSet:
    """Which paths a run loads, and the calibration confining stresses of CD."""

    meridian: tuple[str, ...] = tuple(MERIDIAN_PATHS)  #: names among CD, CMS, LE, AE, LC
    deviatoric_b: tuple[float, ...] = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)  #: -, b of the constant-p paths
    calibration_p0: tuple[float, ...] = (100e3, 300e3)  #: Pa, confining stresses of the CD checks
    custom: tuple[PathSpec, ...] = field(default=())  #: user-defined paths

    def __post_init__(self):
        for name in self.meridian:
            _require(name in MERIDIAN_PATHS, "meridian",
                     f"unknown path name {name!r}; known: {', '.join(MERIDIAN_PATHS)}")
        _require(len(set(self.meridian)) == len(self.meridian), "meridian", "lists a path twice")
        for b in self.deviatoric_b:
            _require(_finite(b) and 0 <= b <= 1, "deviatoric_b", f"b must be in [0, 1], got {b!r}")
        _require(len(set(self.deviatoric_b)) == len(self.deviatoric_b), "deviatoric_b", "lists a b value twice")
        for p0 in self.calibration_p0:
            _require(_finite(p0) and p0 > 0, "calibration_p0", f"must be positive stresses in Pa, got {p0!r}")
        names = [p.name for p in self.paths()]
        duplicated = sorted({n for n in names if names.count(n) > 1})
        _require(not duplicated, "custom", f"path name(s) {', '.join(duplicated)} used twice")

    def paths(self) -> tuple[PathSpec, ...]:
        """Every path of the set, meridian first, then deviatoric, then custom."""
        return (tuple(MERIDIAN_PATHS[n] for n in self.meridian)
                + tuple(deviatoric_path(b) for b in self.deviatoric_b) + tuple(self.custom))
