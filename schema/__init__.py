"""Every output variable of every dataset the tool writes, declared once.

The contract: a :class:`Variable` is a name, its dims, its units and its long name (and, where
the writer casts, its dtype). The datasets are

* ``sample`` (``sample.nc``, :data:`SAMPLE`): the restartable particle state and its measured
  summary, written by :func:`dem.sample_io.sample_dataset`;
* ``path`` (``paths/<name>.nc``, ``meridian.nc``, ``deviatoric.nc``, ``calibration.nc``;
  :data:`PATH_RECORDS` along ``path`` × ``record`` and :data:`PATH_INFO` along ``path``), written
  by :func:`dem.records.path_dataset`;
* ``criteria`` (``criteria.nc``, :data:`CRITERIA`), written by :func:`criteria.variables.build_dataset`;
* ``footing`` (``footing.nc``, :data:`FOOTING`), written by the FEM stage;
* ``calibration_search`` (``calibration_search.nc``, :data:`CALIBRATION_SEARCH`), written by
  ``pipeline calibrate``.

Writers build their datasets from these declarations, and :func:`check_dataset` tells whether a
dataset (a written file read back) matches them. The names are those on disk, which scripts and
other tools read (DESIGN.md stage 3): a name changes only with the files. This package imports
nothing of the project, so that every package may import it.
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata


@dataclass(frozen=True)
class Variable:
    """One declared output variable."""

    name: str
    dims: tuple[str, ...]
    units: str
    long_name: str
    #: the dtype the writer casts to; None where it stores the computed array as it is
    dtype: str | None = None

    def attrs(self) -> dict[str, str]:
        return {"units": self.units, "long_name": self.long_name}


def software_version() -> str:
    """The installed version of the project, recorded in every output and in every stage hash
    (``0+unknown``, a valid PEP 440 version, when the project is not installed)."""
    try:
        return metadata.version("truetriaxial")
    except metadata.PackageNotFoundError:  # pragma: no cover - the tests run an installed project
        return "0+unknown"


def _declare(*variables: Variable) -> dict[str, Variable]:
    out = {}
    for v in variables:
        if v.name in out:
            raise RuntimeError(f"variable {v.name!r} declared twice")
        out[v.name] = v
    return out


# --- sample.nc -----------------------------------------------------------------------------------

def _s(name, dims, units, long_name, dtype="float64"):
    return Variable(name, dims, units, long_name, dtype)


#: Variables of sample.nc: the restartable state first, then the measured summary.
SAMPLE: dict[str, Variable] = _declare(
    _s("position", ("particle", "axis"), "m", "particle centre"),
    _s("velocity", ("particle", "axis"), "m s-1", "particle velocity at the last half step"),
    _s("angular_velocity", ("particle", "axis"), "rad s-1", "particle angular velocity at the last half step"),
    _s("radius", ("particle",), "m", "particle radius"),
    _s("particle_id", ("particle",), "1", "original particle index", "int64"),
    _s("mass", ("particle",), "kg", "particle mass"),
    _s("moment_of_inertia", ("particle",), "kg m2", "particle moment of inertia"),
    _s("inverse_mass", ("particle",), "kg-1", "1/mass; 0 where the particle's motion is prescribed"),
    _s("inverse_moment_of_inertia", ("particle",), "kg-1 m-2", "1/moment of inertia; 0 where prescribed"),
    _s("position_at_build", ("particle", "axis"), "m", "particle centre when the Verlet list was built"),
    _s("radius_at_build", ("particle",), "m", "particle radius when the Verlet list was built"),
    _s("wall_position", ("wall",), "m", "wall plane coordinate along its axis"),
    _s("wall_velocity", ("wall",), "m s-1", "wall velocity along its axis"),
    _s("wall_force", ("wall",), "N", "normal force of the particles on the wall"),
    _s("wall_stiffness", ("wall",), "N m-1", "sum of the normal stiffnesses of the wall's contacts"),
    _s("wall_previous", ("wall_term", "wall"), "1", "wall force (N) and displacement (m) of the last step"),
    _s("pair_i", ("pair",), "1", "first particle (row) of a Verlet-list pair", "int64"),
    _s("pair_j", ("pair",), "1", "second particle (row) of a Verlet-list pair", "int64"),
    _s("contact_history", ("pair", "history_term"), "1",
       "contact normal (3), shear force (3, N), rolling moment (3, N m), twisting moment (1, N m)"),
    _s("contact_output", ("pair", "output_term"), "1",
       "force on i (3, N), torque on i (3, N m), torque on j (3, N m) of the last step"),
    _s("contact_law", ("law_term",), "1", "contact-law vector of the engine (dem.contact.law_vector)"),
    _s("energy_state", ("energy_term",), "J", "energy bookkeeping vector of the engine"),
    _s("counters", ("counter",), "1", "steps run and Verlet-list rebuilds", "int64"),
    # measured summary
    _s("wall_stress", ("wall",), "Pa", "normal stress on the wall"),
    _s("axis_stress", ("axis",), "Pa", "mean wall stress of the axis"),
    _s("stress_tensor", ("axis", "axis2"), "Pa", "Love-Weber average stress of the contacts"),
    _s("fabric_tensor", ("axis", "axis2"), "1", "fabric tensor (1/Nc) sum n n over particle contacts"),
    _s("box_length", ("axis",), "m", "distance between the two walls of the axis"),
    _s("porosity", (), "1", "void fraction of the box"),
    _s("void_ratio", (), "1", "void ratio e = n/(1 - n)"),
    _s("coordination", (), "1", "mean number of particle-particle contacts per particle"),
    _s("mechanical_coordination", (), "1", "coordination number without rattlers"),
    _s("unbalanced", (), "1", "unbalanced-force ratio"),
    _s("stored_energy", ("energy_name",), "J", "kinetic and elastic energy stored in the sample now"),
)


# --- path datasets -------------------------------------------------------------------------------

PATH_DIMS = ("path", "record")


def _rec(name, units, long_name):
    return Variable(name, PATH_DIMS, units, long_name, "float64")


def _info(name, units, long_name, dtype="float64"):
    return Variable(name, ("path",), units, long_name, dtype)


#: Per-record variables of a stress path (DESIGN.md stage 3). Energies are counted from the start
#: of the path (the consolidated sample); stored terms are values, the others are cumulative.
PATH_RECORDS: dict[str, Variable] = _declare(
    _rec("sigma_x", "Pa", "mean normal stress on the two x walls (compression positive)"),
    _rec("sigma_y", "Pa", "mean normal stress on the two y walls (compression positive)"),
    _rec("sigma_z", "Pa", "mean normal stress on the two z walls, axial (compression positive)"),
    _rec("eps_x", "1", "logarithmic strain ln(L0/L) along x since the start of the path"),
    _rec("eps_y", "1", "logarithmic strain ln(L0/L) along y since the start of the path"),
    _rec("eps_z", "1", "logarithmic strain ln(L0/L) along z since the start of the path"),
    _rec("p", "Pa", "mean stress (sigma_1 + sigma_2 + sigma_3)/3"),
    _rec("q", "Pa", "deviator stress sqrt(((s1-s2)^2 + (s2-s3)^2 + (s3-s1)^2)/2)"),
    _rec("b", "1", "intermediate principal stress ratio (s2 - s3)/(s1 - s3); NaN where s1 - s3 < 1 % of p"),
    _rec("lode_angle", "degree", "Lode angle, tan(theta) = (2b - 1)/sqrt(3), -30 in triaxial compression; "
         "NaN where b is"),
    _rec("eps_v", "1", "volumetric strain eps_x + eps_y + eps_z (contraction positive)"),
    _rec("eps_q", "1", "generalised shear strain (sqrt(2)/3) sqrt(sum of squared principal strain differences)"),
    _rec("porosity", "1", "void fraction of the box between the walls"),
    _rec("coordination", "1", "mean number of particle-particle contacts per particle"),
    _rec("unbalanced", "1", "unbalanced-force ratio (mean resultant over mean contact force)"),
    _rec("kinetic_energy", "J", "kinetic energy, translational plus rotational"),
    _rec("elastic_energy_normal", "J", "elastic energy stored in the normal springs (walls included)"),
    _rec("elastic_energy_shear", "J", "elastic energy stored in the shear springs"),
    _rec("elastic_energy_rolling", "J", "elastic energy stored in the rolling springs"),
    _rec("elastic_energy_twisting", "J", "elastic energy stored in the twisting springs"),
    _rec("friction_dissipation", "J", "energy dissipated by Coulomb sliding since the start of the path"),
    _rec("rolling_dissipation", "J", "energy dissipated by plastic rolling and twisting since the start of the path"),
    _rec("opening_loss", "J", "elastic energy lost when contacts open since the start of the path"),
    _rec("damping_dissipation", "J", "energy dissipated by local damping since the start of the path"),
    _rec("wall_work", "J", "work done by the walls on the particles since the start of the path"),
    _rec("energy_balance_error", "J", "stored + dissipated - (initial + wall work): bookkeeping residual"),
    _rec("strain_rate", "s-1", "loading strain rate in effect: driven wall pair (mixed) or wall speed-limit "
         "reference (stress), from the inertial number at the current mean stress"),
    _rec("time", "s", "simulated time since the start of the path"),
    _rec("wall_time", "s", "elapsed computing time since the start of the path"),
    _rec("steps", "1", "time steps since the start of the path"),
)

#: Per-path description of what was run and how it ended.
PATH_INFO: dict[str, Variable] = _declare(
    _info("hold", "1", "stress held constant on the path: sigma1, sigma3 or p", "str"),
    _info("b_target", "1", "intermediate principal stress ratio held on the path"),
    _info("driven_axis", "1", "axis whose wall pair is strain-driven in mixed mode: x, y or z", "str"),
    _info("end_reason", "1",
          "why the path ended: strain_limit, failure (no equilibrium under stress control), "
          "stress_limit (stress-mode targets exhausted) or tension (minor stress reached zero)", "str"),
    _info("end_message", "1", "a sentence on how the path ended", "str"),
    _info("timestep", "s", "time step at the end of the path"),
    _info("n_records", "1", "number of valid records of the path", "int64"),
)

#: the values of ``end_reason``
END_REASONS = ("strain_limit", "failure", "stress_limit", "tension")

#: Coordinates along ``path`` of a dataset that holds the paths of several samples (``--seeds K``)
PATH_NAME = _info("path_name", "1", "path name (the same on every sample)", "str")
SAMPLE_SEED = _info("sample_seed", "1", "random seed of the sample the path was run on", "int64")


# --- criteria.nc ---------------------------------------------------------------------------------

POINT, CRITERION, LODE, MEAN = "point", "criterion", "lode_angle", "mean_stress"


def _v(name, dims, units, long_name):
    return Variable(name, dims, units, long_name)


# coordinates
POINT_INDEX = _v(POINT, (POINT,), "1", "failure point index")
POINT_LABEL = _v("point_label", (POINT,), "1", "failure point label: DEM path or input row")
CRITERION_NAME = _v(CRITERION, (CRITERION,), "1", "criterion short name")
LODE_GRID = _v(LODE, (LODE,), "degree", "Lode angle of the sampled sections, -30 compression, +30 extension")
MEAN_GRID = _v(MEAN, (MEAN,), "Pa", "mean stress of the sampled surfaces")

# failure points
FAILURE_SIGMA = tuple(_v(f"failure_sigma_{k}", (POINT,), "Pa", f"principal stress sigma_{k} at failure "
                         f"(sorted, compression positive)") for k in (1, 2, 3))
FAILURE_P = _v("failure_p", (POINT,), "Pa", "mean stress at failure")
FAILURE_Q = _v("failure_q", (POINT,), "Pa", "deviator stress at failure")
FAILURE_LODE = _v("failure_lode_angle", (POINT,), "degree", "Lode angle at failure, tan(theta) = (2b - 1)/sqrt(3)")
FAILURE_B = _v("failure_b", (POINT,), "1", "intermediate principal stress ratio at failure")
FAILURE_RATIO = _v("failure_stress_ratio", (POINT,), "1", "stress ratio q/p at failure")
FAILURE_RECORD = _v("failure_record", (POINT,), "1", "record index of the failure state in its path (-1: given point)")
FAILURE_KIND = _v("failure_kind", (POINT,), "1", "peak (stress-ratio maximum), last (still hardening) or given")
FAILURE_EPS_Q = _v("failure_eps_q", (POINT,), "1", "generalised shear strain at failure")
FAILURE_EPS_V = _v("failure_eps_v", (POINT,), "1", "volumetric strain at failure (contraction positive)")
DILATANCY_RATE = _v("dilatancy_rate", (POINT,), "1", "d eps_v / d eps_q at failure (negative: dilation)")
DILATANCY_ANGLE = _v("dilatancy_angle", (POINT,), "degree",
                     "dilatancy angle at failure from the Mohr-Coulomb potential at the point's Lode angle")

# fits
FIT_RESIDUAL = _v("fit_residual", (CRITERION, POINT), "1",
                  "relative error of the surface radius at the point's p and Lode angle, r_model/r - 1")
FIT_RMS = _v("fit_rms_rel", (CRITERION,), "1", "root-mean-square relative radius error of the fit")
FIT_MAX = _v("fit_max_rel", (CRITERION,), "1", "largest absolute relative radius error of the fit")
FIT_AIC = _v("fit_aic", (CRITERION,), "1", "Akaike information criterion n ln(RSS/n) + 2k")
FIT_AICC = _v("fit_aicc", (CRITERION,), "1", "small-sample corrected AIC (NaN when n <= k + 1)")
FIT_BIC = _v("fit_bic", (CRITERION,), "1", "Bayesian information criterion n ln(RSS/n) + k ln n")
FIT_N_FITTED = _v("fit_n_fitted", (CRITERION,), "1", "number of fitted parameters k")
FIT_COMPRESSION_ANGLE = _v("friction_angle_compression", (CRITERION,), "degree",
                           "Mohr-Coulomb friction angle of the fitted surface in triaxial compression")
FIT_EXTENSION_ANGLE = _v("friction_angle_extension", (CRITERION,), "degree",
                         "Mohr-Coulomb friction angle of the fitted surface in triaxial extension")
SECTION_RATIO = _v("section_radius_ratio", (CRITERION, LODE), "1",
                   "deviatoric section r/(p + a) of the fitted surface, r = sqrt(2 J2)")
SURFACE_RADIUS = _v("surface_radius", (CRITERION, MEAN, LODE), "Pa",
                    "deviatoric radius r = sqrt(2 J2) of the fitted surface (0 past the apex)")

# elastic constants (scalars, present when measured)
YOUNGS_MODULUS = _v("youngs_modulus", (), "Pa", "Young's modulus from the initial loading branch of CD")
POISSON_RATIO = _v("poisson_ratio", (), "1", "Poisson's ratio from the initial loading branch of CD")

#: the coordinates of criteria.nc
CRITERIA_COORDINATES = (POINT_INDEX, POINT_LABEL, CRITERION_NAME, LODE_GRID, MEAN_GRID)
#: every variable of criteria.nc; the elastic constants only when they were measured
CRITERIA: dict[str, Variable] = _declare(
    *CRITERIA_COORDINATES, *FAILURE_SIGMA, FAILURE_P, FAILURE_Q, FAILURE_LODE, FAILURE_B, FAILURE_RATIO,
    FAILURE_RECORD, FAILURE_KIND, FAILURE_EPS_Q, FAILURE_EPS_V, DILATANCY_RATE, DILATANCY_ANGLE,
    FIT_RESIDUAL, FIT_RMS, FIT_MAX, FIT_AIC, FIT_AICC, FIT_BIC, FIT_N_FITTED, FIT_COMPRESSION_ANGLE,
    FIT_EXTENSION_ANGLE, SECTION_RATIO, SURFACE_RADIUS, YOUNGS_MODULUS, POISSON_RATIO)
CRITERIA_OPTIONAL = frozenset({YOUNGS_MODULUS.name, POISSON_RATIO.name})


# --- footing.nc ----------------------------------------------------------------------------------

#: Every variable of the footing dataset. Dimension ``criterion`` labels the runs (the chosen
#: criterion first), ``increment`` the converged load increments (0 = geostatic state; NaN past
#: a run's end), ``iteration`` the Newton iterates of an increment.
FOOTING: dict[str, Variable] = _declare(
    Variable("settlement", ("criterion", "increment"), "m", "footing settlement"),
    Variable("pressure", ("criterion", "increment"), "Pa", "average footing pressure on the full width"),
    Variable("bearing_capacity", ("criterion",), "Pa", "bearing capacity (limit pressure) of the strip footing from "
             "the criterion's own load-settlement plateau; NaN when the own run reached none (termination says why)"),
    Variable("equivalent_capacity", ("criterion",), "Pa", "cross-check: bearing capacity of the criterion's "
             "plane-strain Mohr-Coulomb equivalent (NaN = not run or no plateau)"),
    Variable("termination", ("criterion",), "1", "how the own run ended: 0 plateau, 1 stalled (failed or vanishing "
             "increments), 2 attempt budget spent, 3 maximum settlement without a plateau", "int8"),
    Variable("termination_reason", ("criterion",), "1", "how the own run ended, in words (plateau, or where and "
             "why it stopped)"),
    Variable("plane_strain_friction_angle", ("criterion",), "deg", "friction angle of the analysed surface at a "
             "plane-strain limit state"),
    Variable("davis_factor", ("criterion",), "1", "deviatoric scale of Davis's associated equivalent surface "
             "(NaN = no Davis reduction)"),
    Variable("davis_friction_angle", ("criterion",), "deg", "Davis's reduced plane-strain friction angle phi*"),
    Variable("apex_shift", ("criterion",), "Pa", "tensile strength added at the stress-free ground surface"),
    Variable("apex_rounding", ("criterion",), "Pa", "hyperbolic rounding delta of the analysed surface's apex "
             "(0 = sharp apex)"),
    Variable("shift_correction", ("criterion",), "Pa", "subtracted from the limit pressure for the apex shift: "
             "apex_shift (surcharge_sensitivity - 1), or apex_shift (N_q - 1) under a Drucker-Prager potential"),
    Variable("surcharge_sensitivity", ("criterion",), "1", "heave beside the footing per unit footing settlement "
             "in the own run's last increment: dq_u/dq0 of its collapse mechanism under associated flow"),
    Variable("equivalent_settlement", ("criterion", "increment"), "m", "settlement of the plane-strain equivalent run"),
    Variable("equivalent_pressure", ("criterion", "increment"), "Pa", "footing pressure of the plane-strain "
             "equivalent run (NaN if not run)"),
    Variable("accepted_increments", ("criterion",), "1", "increments accepted by the out-of-balance test"),
    Variable("largest_pressure", ("criterion",), "Pa", "largest footing pressure of the own curve (a lower bound of "
             "the bearing capacity when no limit was reached)"),
    Variable("final_settlement", ("criterion",), "m", "settlement at which the own analysis stopped"),
    Variable("limit_reached", ("criterion",), "1", "1 if the own load-settlement curve reached its plateau", "int8"),
    Variable("dilatancy_angle", ("criterion",), "deg", "dilatancy angle psi of the plastic potential (NaN = associated)"),
    Variable("friction_angle", ("criterion",), "deg", "Mohr-Coulomb friction angle of the criterion in triaxial compression"),
    Variable("newton_iterations", ("criterion", "increment"), "1", "Newton iterations of each converged increment"),
    Variable("newton_residual", ("criterion", "increment", "iteration"), "1",
             "relative residual norm after each Newton iterate"),
    Variable("total_newton_iterations", ("criterion",), "1", "Newton iterations of all converged increments"),
    Variable("step_cuts", ("criterion",), "1", "increments that failed to converge and were retried halved"),
    Variable("wall_time", ("criterion",), "s", "wall time of the own footing analysis"),
    Variable("elements", (), "1", "number of quadratic triangles of the mesh"),
    Variable("dofs", (), "1", "number of displacement degrees of freedom"),
    Variable("edge_element_size", (), "m", "element size at the footing edge"),
    # the collapse state of every run on the shared mesh
    Variable("vertex_x", ("vertex",), "m", "horizontal coordinate of a mesh vertex (half model, footing on "
             "0 <= x <= B/2, x = 0 the symmetry plane)"),
    Variable("vertex_y", ("vertex",), "m", "vertical coordinate of a mesh vertex (upward, ground surface y = 0)"),
    Variable("cell_vertices", ("cell", "corner"), "1", "vertex indices of each triangle", "int64"),
    Variable("incremental_displacement_x", ("criterion", "vertex"), "m", "horizontal displacement of the last "
             "converged increment (at collapse: the failure mechanism)"),
    Variable("incremental_displacement_y", ("criterion", "vertex"), "m", "vertical displacement (upward) of the "
             "last converged increment"),
    Variable("plastic_shear_strain_increment", ("criterion", "cell"), "1", "equivalent plastic shear strain "
             "sqrt(2/3 e:e) of the last increment, averaged over the triangle"),
    Variable("last_settlement_increment", ("criterion",), "m", "footing settlement of the last converged increment"),
    # the chosen criterion's capacity at other flow rules (dilatancy_sensitivity of [fem])
    Variable("sensitivity_dilatancy_angle", ("dilatancy_case",), "deg", "dilatancy angle psi of the chosen "
             "criterion's run (NaN = associated, or not resolved)"),
    Variable("sensitivity_capacity", ("dilatancy_case",), "Pa", "bearing capacity of the chosen criterion at that "
             "flow, from its own plateau; NaN when the run reached none or was not run (reason says why)"),
    Variable("sensitivity_friction_angle", ("dilatancy_case",), "deg", "plane-strain friction angle of the "
             "surface analysed at that flow (Davis's phi* under a non-associated flow)"),
    Variable("sensitivity_reason", ("dilatancy_case",), "1", "how that run ended (plateau, or where and why it "
             "stopped), or why it was not run"),
    Variable("sensitivity_wall_time", ("dilatancy_case",), "s", "wall time of that run"),
)
#: Variables of footing.nc present only when [fem] dilatancy_sensitivity lists flows.
FOOTING_SENSITIVITY = frozenset(name for name in FOOTING if name.startswith("sensitivity_"))


# --- calibration_search.nc -------------------------------------------------------------------------

#: Every variable of the calibration's search dataset. ``evaluation`` is one evaluated parameter
#: set (the mean over its sample seeds), ``parameter`` the five calibrated quantities,
#: ``free_parameter`` those the search varied, ``curve`` the lab curves, ``grid`` each curve's
#: axial-strain grid, ``term`` the misfit's terms (one per curve).
#: Parameter values are in SI units except the angles, in degrees ("mixed" below).
CALIBRATION_SEARCH: dict[str, Variable] = _declare(
    Variable("value", ("evaluation", "parameter"), "mixed", "parameter value (Pa for young, degrees for the angles)"),
    Variable("unit_point", ("evaluation", "free_parameter"), "1", "point of the prior box mapped to the unit cube"),
    Variable("misfit", ("evaluation",), "1", "mean of the per-curve misfits"),
    Variable("curve_misfit", ("evaluation", "term"), "1",
             "mean squared normalised residual of q plus that of eps_v"),
    Variable("role", ("evaluation",), "1", "design, refine-k, calibrated, noise-group-g"),
    Variable("sample_seed", ("evaluation",), "1",
             "first of the evaluation's seeds_per_evaluation consecutive sample seeds", "int64"),
    Variable("failed", ("evaluation",), "1", "why a simulation failed ('' if not)"),
    Variable("sim_q", ("evaluation", "curve", "grid"), "Pa",
             "simulated deviator stress on the curve's strain grid, mean over the sample seeds"),
    Variable("sim_eps_v", ("evaluation", "curve", "grid"), "1",
             "simulated volumetric strain on the curve's strain grid, mean over the sample seeds"),
    Variable("sim_void_ratio", ("evaluation",), "1", "mean void ratio of the samples after consolidation"),
    Variable("lab_q", ("curve", "grid"), "Pa", "lab deviator stress on the curve's strain grid"),
    Variable("lab_eps_v", ("curve", "grid"), "1", "lab volumetric strain on the curve's strain grid"),
    Variable("eps_a", ("curve", "grid"), "1", "axial strain of the common grid (uniform in sqrt)"),
    Variable("p0", ("curve",), "Pa", "confining stress"),
    Variable("posterior_mean", ("free_parameter",), "mixed", "posterior mean"),
    Variable("posterior_std", ("free_parameter",), "mixed", "posterior standard deviation"),
    Variable("posterior_q05", ("free_parameter",), "mixed", "posterior 5 % quantile"),
    Variable("posterior_q95", ("free_parameter",), "mixed", "posterior 95 % quantile"),
    Variable("calibrated", ("free_parameter",), "mixed", "calibrated value"),
    Variable("correlation", ("free_parameter", "free_parameter_2"), "1",
             "posterior correlation of the (prior-scaled) parameters"),
    Variable("prior_low", ("free_parameter",), "mixed", "prior lower bound"),
    Variable("prior_high", ("free_parameter",), "mixed", "prior upper bound"),
)


#: the declarations of each dataset, and the variables a dataset may lack
DATASETS: dict[str, dict[str, Variable]] = {
    "sample": SAMPLE, "path": {**PATH_RECORDS, **PATH_INFO, PATH_NAME.name: PATH_NAME, SAMPLE_SEED.name: SAMPLE_SEED},
    "criteria": CRITERIA, "footing": FOOTING, "calibration_search": CALIBRATION_SEARCH}
OPTIONAL: dict[str, frozenset] = {"sample": frozenset(), "path": frozenset({PATH_NAME.name, SAMPLE_SEED.name}),
                                  "criteria": CRITERIA_OPTIONAL, "footing": FOOTING_SENSITIVITY,
                                  "calibration_search": frozenset({"sim_void_ratio"})}


def check_dataset(ds, dataset: str) -> list[str]:
    """What in ``ds`` (an ``xarray.Dataset``, e.g. a written file read back) differs from the
    declarations of ``dataset`` (a key of :data:`DATASETS`): undeclared or missing variables, and
    dims, units or long names other than declared. Empty when it matches.

    Dimension coordinates without attributes (``path``, ``record``, ``wall``, …) are labels, not
    variables; coordinates that carry attributes are checked like variables.
    """
    declared = DATASETS[dataset]
    problems = []
    names = list(ds.data_vars) + [c for c in ds.coords if ds[c].attrs]
    for name in names:
        var = declared.get(name)
        if var is None:
            problems.append(f"{dataset}: {name!r} is not declared")
            continue
        got = ds[name]
        if tuple(got.dims) != var.dims:
            problems.append(f"{dataset}: {name!r} has dims {tuple(got.dims)}, declared {var.dims}")
        for key, want in var.attrs().items():
            if got.attrs.get(key) != want:
                problems.append(f"{dataset}: {name!r} has {key} {got.attrs.get(key)!r}, declared {want!r}")
    missing = sorted(set(declared) - set(names) - OPTIONAL[dataset])
    if missing:
        problems.append(f"{dataset}: missing {', '.join(missing)}")
    return problems
