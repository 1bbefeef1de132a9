"""The ``[calibrate]`` section of a material file: the prior box, the search budget, the grid.

Kept apart from :mod:`pipeline.calibration_search` so that loading a material file imports no
scipy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: The parameters a calibration estimates: [contact] four and the [sample] density control.
PARAMETERS = ("young", "stiffness_ratio", "friction_deg", "rolling_beta", "compaction_friction_deg")
#: The section of the material file each parameter belongs to.
PARAMETER_SECTION = {"young": "contact", "stiffness_ratio": "contact", "friction_deg": "contact",
                     "rolling_beta": "contact", "compaction_friction_deg": "sample"}
#: How the samples of one evaluation are prepared: "shared" expands one packing per seed at the
#: lowest lab p0 and consolidates it to each curve's p0 (one density for all p0, as a lab series
#: prepares its specimens alike); "per_p0" expands each curve's sample at its own p0.
PREPARATIONS = ("shared", "per_p0")
#: Physical limits of each parameter (the dataclasses' own validation), for the bounds' check.
PHYSICAL_LIMITS = {"young": (0.0, math.inf), "stiffness_ratio": (0.0, 1.0), "friction_deg": (0.0, 90.0),
                   "rolling_beta": (0.0, math.inf), "compaction_friction_deg": (0.0, 90.0)}


@dataclass(frozen=True, kw_only=True)
class CalibrateSettings:
    """The ``[calibrate]`` section: the prior box, the search budget and the misfit grid.

    Each parameter's bounds are its prior: uniform on [low, high], log-uniform for the names in
    ``log_scale``. ``fixed`` keeps parameters at the material file's value. The defaults cover
    sands from loose to dense and from smooth to angular grains with the Chende material inside.
    """

    young: tuple[float, float] = (400e6, 4e9)  #: Pa, contact modulus Y (log-uniform by default)
    stiffness_ratio: tuple[float, float] = (0.05, 0.5)  #: -, α = k_s/k_n
    friction_deg: tuple[float, float] = (10.0, 40.0)  #: deg, inter-particle friction angle
    rolling_beta: tuple[float, float] = (0.0, 1.5)  #: -, rolling stiffness coefficient β_r
    #: deg, friction during radius expansion (fixed when [lab] void_ratio is given: the samples are
    #: then prepared to the lab's void ratio)
    compaction_friction_deg: tuple[float, float] = (0.0, 25.0)
    log_scale: tuple[str, ...] = ("young",)  #: parameters with a log-uniform prior
    fixed: tuple[str, ...] = ()  #: parameters kept at the material's value
    design_points: int = 16  #: -, quasi-random start (scrambled Sobol)
    iterations: int = 4  #: -, surrogate refinements after the design
    batch: int = 8  #: -, evaluations proposed per refinement
    seeds: int | None = None  #: -, sample seeds each evaluation averages (default: [replicates] seeds)
    preparation: str = "shared"  #: "shared": one packing per seed for all p0; "per_p0": one per curve
    noise_groups: int = 1  #: -, further groups of ``seeds`` seeds the calibrated point runs on (noise floor)
    grid_points: int = 24  #: -, points of the common strain grid of each curve
    n_particles: int | None = None  #: -, DEM sample size (default: [sample] n_particles)
    seed: int = 0  #: -, seed of the design and of the proposals

    def __post_init__(self):
        for name in PARAMETERS:
            low, high = getattr(self, name)
            lo_lim, hi_lim = PHYSICAL_LIMITS[name]
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(f"{name}: bounds must be two finite numbers [low, high] with low < high, "
                                 f"got [{low!r}, {high!r}]")
            if low < lo_lim or high > hi_lim or (name in ("stiffness_ratio",) and low <= 0) or \
                    (name in ("friction_deg", "compaction_friction_deg") and high >= hi_lim):
                raise ValueError(f"{name}: bounds [{low:g}, {high:g}] leave the parameter's range "
                                 f"[{lo_lim:g}, {hi_lim:g}{']' if name == 'stiffness_ratio' else ')'}")
        for key in ("log_scale", "fixed"):
            for name in getattr(self, key):
                if name not in PARAMETERS:
                    raise ValueError(f"{key}: unknown parameter {name!r}; parameters are {', '.join(PARAMETERS)}")
        for name in self.log_scale:
            if getattr(self, name)[0] <= 0:
                raise ValueError(f"{name}: a log-uniform prior needs a positive lower bound, got {getattr(self, name)[0]!r}")
        if len(set(self.fixed)) == len(PARAMETERS):
            raise ValueError("fixed: every parameter is fixed; nothing to calibrate")
        free = len(PARAMETERS) - len(set(self.fixed))
        if self.design_points < free + 2:
            raise ValueError(f"design_points: {self.design_points} cannot span {free} free parameters; "
                             f"give at least {free + 2}")
        for key, low in (("iterations", 0), ("batch", 1), ("noise_groups", 0), ("grid_points", 4)):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{key}: must be an integer >= {low}, got {value!r}")
        if self.preparation not in PREPARATIONS:
            raise ValueError(f"preparation: must be one of {', '.join(PREPARATIONS)}, got {self.preparation!r}")
        if self.seeds is not None and (isinstance(self.seeds, bool) or not isinstance(self.seeds, int)
                                       or self.seeds < 1):
            raise ValueError(f"seeds: must be an integer >= 1 or absent, got {self.seeds!r}")
        if self.n_particles is not None and self.n_particles < 50:
            raise ValueError(f"n_particles: must be an integer >= 50 or absent, got {self.n_particles!r}")
        if self.seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")

    def free(self) -> tuple[str, ...]:
        return tuple(p for p in PARAMETERS if p not in self.fixed)
