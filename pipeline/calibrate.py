"""``pipeline calibrate``: the contact parameters of a sand from its laboratory triaxial curves.

Contract. :func:`calibrate` reads the material's ``[lab] cd_curves`` (drained triaxial
compression, CSV ``eps_a,q,eps_v``, at least two confining stresses) and the ``[calibrate]``
section (:class:`~pipeline.calibration_search.CalibrateSettings`: prior box, budget, grid), and
estimates ``young``, ``stiffness_ratio``, ``friction_deg``, ``rolling_beta`` and, unless ``[lab]
void_ratio`` gives the lab specimens' density, the sample density control
``compaction_friction_deg``; with it every sample is prepared to that void ratio
(``[sample] target_void_ratio``, :func:`dem.sample.compact_to_void_ratio`) and the density is no
parameter of the search. It writes into the run directory

* ``calibrated.toml``: the material file with the calibrated values, complete and runnable;
* ``calibration_search.nc``: every evaluated parameter set, its misfit per curve and its
  simulated curves on the common strain grid, the lab curves, the posterior;
* ``calibration.md`` and ``figures/calibration_search.png``: lab and calibrated curves overlaid, misfit
  per curve, peak q/p, E50, ε_v at the peak and peak friction angle of both, each parameter's
  spread, the correlated pairs.

One evaluation is one parameter set: for each lab curve a sample is built and consolidated to
that curve's p0 (:func:`dem.stages.sample_stage`) and the CD path is run on it
(:func:`dem.stages.path_stage`, the meridian stage's CD spec), every (set, curve) a task of
:func:`pipeline.execute.run_tasks` (local workers or ``--scheduler``). All sets use the material's
sample seed (common random numbers: the differences between sets are the parameters', not the
packings'). Each finished path is stored at once (``calibration/<hash>.nc``), so a killed
calibration reruns the same deterministic search and finds its evaluations stored; the result is
the same. The search and the posterior are :mod:`pipeline.calibration_search` (why a surrogate and
not GrainLearning: there).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from criteria.invariants import mobilised_friction_angle
from dem.drivers import PathError
from dem.params import MERIDIAN_PATHS
from dem.sample import StiffnessError, VoidRatioError
from dem.stages import ConsolidationError, path_stage, sample_stage
from pipeline import calibration_search as cs
from pipeline.calibration_settings import CalibrateSettings, PARAMETERS, PARAMETER_SECTION
from pipeline.calibration_report import FIGURE_FILE, REPORT_FILE, write_calibration_report
from pipeline import config as cfg
from pipeline.execute import run_tasks
from pipeline.run_dir import code_digests
from pipeline.store import RunStore, digest, file_sha256, write_bytes
import schema
from schema import software_version

#: Y/p0 below this gives mean contact overlaps near the engine's 1 % limit (measured 4.5–7.5·p/Y)
MIN_YOUNG_OVER_P0 = 1000.0
#: the CD path of the calibration: the meridian stage's own spec
CD = dataclasses.replace(MERIDIAN_PATHS["CD"], family="custom")
#: DEM failures that are a property of the parameter set (recorded, not raised)
DEM_FAILURES = (PathError, StiffnessError, ConsolidationError, VoidRatioError)
SEARCH_FILE = "calibration_search.nc"
CALIBRATED_FILE = "calibrated.toml"



# --- inputs -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LabSet:
    """The lab curves of a calibration, read, checked and put on their grids."""

    targets: tuple[cs.LabTarget, ...]
    raw: tuple[dict, ...]  #: the curves as read (eps_a, q, eps_v)
    problem: cs.Problem

    @property
    def p0(self) -> tuple[float, ...]:
        return tuple(t.p0 for t in self.targets)


def read_lab(config: cfg.RunConfig, settings: CalibrateSettings | None = None) -> LabSet:
    """The ``[lab] cd_curves`` of ``config`` ready for the misfit.

    Raises
    ------
    ConfigError
        one line naming the field: fewer than two curves, two curves at one p0, a curve that does
        not reach 0.1 % axial strain or has no deviator, a [calibrate] young bound too soft for the
        largest p0.
    """
    source = config.source
    settings = settings or config.calibrate
    curves = config.lab.cd_curves
    if len(curves) < 2:
        raise cfg.ConfigError(f"{source}: [lab] cd_curves: a calibration needs curves at two confining stresses "
                              f"at least, got {len(curves)}")
    p0s = [c.p0 for c in curves]
    if len(set(p0s)) != len(p0s):
        raise cfg.ConfigError(f"{source}: [lab] cd_curves: two curves at p0 = {sorted(p0s)[0]:g} Pa; one curve per "
                              "confining stress")
    raw, targets = [], []
    for i, curve in enumerate(curves):
        try:
            data = cfg.read_lab_curve(cfg.lab_curve_path(config, curve))
            targets.append(cs.lab_target(curve.p0, data["eps_a"], data["q"], data["eps_v"], settings.grid_points))
        except (cfg.LabCurveError, ValueError) as err:
            raise cfg.ConfigError(f"{source}: [lab] cd_curves[{i}] {err}") from None
        raw.append(data)
    young_low = config.contact.young if "young" in settings.fixed else settings.young[0]
    if young_low < MIN_YOUNG_OVER_P0 * max(p0s):
        raise cfg.ConfigError(f"{source}: [calibrate] young: lower bound {young_low:.3g} Pa is too soft for the "
                              f"lab's p0 = {max(p0s):.4g} Pa (Y/p0 >= {MIN_YOUNG_OVER_P0:g} keeps the contact "
                              f"overlaps below 1 % of the radius); raise it to at least "
                              f"{MIN_YOUNG_OVER_P0 * max(p0s):.3g} Pa")
    lab = np.concatenate([cs.lab_features(t) for t in targets])
    return LabSet(tuple(targets), tuple(raw), cs.Problem(lab, len(targets)))


def strain_limit(lab: LabSet) -> float:
    """ε_q at which the calibration's CD paths stop: past the lab curves' end.

    On CD, ε_q = ε_a − ε_v/3, so a dilating sample reaches a given ε_a at a larger ε_q; the limit
    covers the lab's largest ε_a with its dilation and a 5 % margin.
    """
    eps_a = max(float(np.max(r["eps_a"])) for r in lab.raw)
    dilation = max(0.0, -min(float(np.min(r["eps_v"])) for r in lab.raw))
    return min(0.5, 1.05 * (eps_a + dilation / 3.0) + 0.002)


# --- one evaluation -----------------------------------------------------------------------------

def materials_at(config: cfg.RunConfig, params: dict[str, float], p0: float, seed: int, n_particles: int,
                 preparation_p0: float | None = None):
    """(contact, sample) of ``config`` with ``params`` set, consolidated to ``p0`` from ``seed``
    (its packing expanded at ``preparation_p0``, by default at ``p0``, and brought there to
    ``config.sample.target_void_ratio`` when it is set)."""
    contact_changes = {k: v for k, v in params.items() if PARAMETER_SECTION[k] == "contact"}
    sample_changes = {k: v for k, v in params.items() if PARAMETER_SECTION[k] == "sample"}
    contact = dataclasses.replace(config.contact, **contact_changes)
    sample = dataclasses.replace(config.sample, p0=float(p0), seed=int(seed), n_particles=int(n_particles),
                                 preparation_p0=None if preparation_p0 is None else float(preparation_p0),
                                 **sample_changes)
    return contact, sample


def cd_series_task(contact, sizes, samples, loading, limit: float) -> list[xr.Dataset]:
    """Every lab curve of one parameter set on one sample seed, in a worker: for each of
    ``samples`` (one per lab p0, same seed) its sample (:func:`dem.stages.sample_stage`; with
    ``preparation_p0`` set, expanded at that stress and consolidated from there to the curve's p0)
    and its CD path.

    A DEM failure that belongs to the parameters (too soft for the stress, a path that collapses
    numerically) comes back as a dataset with the attribute ``failed`` (the one-line reason), so
    that it is stored and the search goes on without it.
    """
    out = []
    for sample in samples:
        try:
            sample_ds = sample_stage(contact, sizes, sample)
            ds = path_stage(sample_ds, CD, contact, loading, limit)
        except DEM_FAILURES as err:
            out.append(xr.Dataset(attrs={"failed": str(err), "p0": sample.p0}))
            continue
        ds.attrs["sample_void_ratio"] = float(sample_ds["void_ratio"])
        ds.attrs["failed"] = ""
        out.append(ds)
    return out


def path_curve(ds: xr.Dataset) -> dict[str, np.ndarray]:
    """(eps_a, q, eps_v) of a CD path dataset (ε_a is ε_z: z is axial on the meridian paths)."""
    one = ds.isel(path=0)
    n = int(one["n_records"])
    return {"eps_a": one["eps_z"].values[:n], "q": one["q"].values[:n], "eps_v": one["eps_v"].values[:n]}


def simulate_lab_curves(config: cfg.RunConfig, params: dict[str, float], p0s, folder: Path, *, seeds,
                        n_particles: int, limit: float = 0.10, workers: int | None = None,
                        preparation_p0: float | None = None) -> tuple[list[Path], float]:
    """Drained CD curves made by the tool, written as lab CSVs (``eps_a,q,eps_v``) into ``folder``.

    The material of ``config`` with ``params`` set, one sample of ``n_particles`` per seed of
    ``seeds`` and confining stress of ``p0s`` (Pa), expanded at ``preparation_p0`` (default: its p0); the
    curves of several seeds are averaged (:func:`mean_curve`). A lab data set whose true
    parameters are known, for a round trip through :func:`calibrate`. Returns the CSV paths,
    ``cd_<p0 in kPa>kPa.csv``, and the samples' mean void ratio after consolidation.
    """
    folder = Path(folder)
    seeds = [int(s) for s in np.atleast_1d(seeds)]
    p0s = [float(p) for p in p0s]
    tasks = {}
    for seed in seeds:
        samples = [materials_at(config, params, p0, seed, n_particles, preparation_p0)[1] for p0 in p0s]
        contact = materials_at(config, params, p0s[0], seed, n_particles)[0]
        tasks[seed] = (contact, config.sizes, samples, config.loading, limit)
    runs = {}
    run_tasks(cd_series_task, tasks, on_done=runs.__setitem__, workers=workers)
    paths = []
    for j, p0 in enumerate(p0s):
        for seed in seeds:
            if runs[seed][j].attrs.get("failed"):
                raise RuntimeError(f"the synthetic lab curve at p0 = {p0:g} Pa, seed {seed} failed: "
                                   f"{runs[seed][j].attrs['failed']}")
        c = mean_curve([runs[seed][j] for seed in seeds])
        path = folder / f"cd_{p0 * 1e-3:g}kPa.csv"
        rows = [f"{a:.9g},{q:.9g},{v:.9g}" for a, q, v in zip(c["eps_a"], c["q"], c["eps_v"])]
        prep = "" if preparation_p0 is None else f", prepared at {preparation_p0 * 1e-3:g} kPa"
        text = (f"# drained CD made by the tool at {json.dumps(params)}, seed(s) {seeds}{prep}, N = {n_particles}\n"
                "eps_a,q,eps_v\n" + "\n".join(rows) + "\n")
        write_bytes(path, text.encode())
        paths.append(path)
    void_ratio = float(np.mean([ds.attrs["sample_void_ratio"] for series in runs.values() for ds in series]))
    return paths, void_ratio


# --- summaries of a curve ---------------------------------------------------------------------

def curve_summary(p0: float, eps_a, q, eps_v, *, eps_a_max: float = math.inf) -> dict[str, float]:
    """Peak q/p, E50, ε_v at the peak and the peak friction angle of a drained CD curve.

    σ3 = p0 throughout, so p = p0 + q/3 and σ1 = p0 + q. E50 is the secant modulus to half the
    q of the peak, read on the first rise; φ the friction angle the peak mobilises. Only records
    up to ``eps_a_max`` count: a simulation is compared with a lab curve over the lab's range.
    """
    eps_a, q, eps_v = (np.asarray(a, float) for a in (eps_a, q, eps_v))
    ok = np.isfinite(eps_a) & np.isfinite(q) & np.isfinite(eps_v) & (eps_a <= eps_a_max)
    eps_a, q, eps_v = eps_a[ok], q[ok], eps_v[ok]
    eta = q / (p0 + q / 3.0)
    k = int(np.argmax(eta))
    half = 0.5 * q[k]
    j = int(np.argmax(q[: k + 1] >= half))
    if j == 0:
        e50 = eps_a[0]
    else:
        e50 = float(np.interp(half, [q[j - 1], q[j]], [eps_a[j - 1], eps_a[j]]))
    phi = float(mobilised_friction_angle(np.array([p0 + q[k], p0, p0])))
    return {"peak_q_over_p": float(eta[k]), "E50": float(half / e50) if e50 > 0 else math.nan,
            "eps_v_at_peak": float(eps_v[k]), "eps_a_at_peak": float(eps_a[k]), "peak_friction_deg": phi}


# --- the calibration ---------------------------------------------------------------------------

@dataclass
class Evaluator:
    """Runs (or finds stored) evaluations of unit-cube points; see the module docstring.

    One evaluation runs every lab curve on each of ``seeds`` and averages the curves' features
    over the seeds: the scatter of one sample's curve shrinks by √(seeds), at seeds times the cost.
    """

    config: cfg.RunConfig
    store: RunStore
    lab: LabSet
    box: cs.ParameterBox
    limit: float
    n_particles: int
    workers: int | None = None
    scheduler: str | None = None
    log: object = None
    seeds: tuple[int, ...] = ()  #: sample seeds of one evaluation (default: the material's seed)
    preparation_p0: float | None = None  #: Pa, stress every packing is expanded at (None: each curve's p0)
    ran: int = 0  #: tasks run (not found stored) by this evaluator
    failures: list = dataclasses.field(default_factory=list)  #: per evaluated row, why it failed ('' if not)
    void_ratios: list = dataclasses.field(default_factory=list)  #: per evaluated row, :func:`mean_void_ratio`

    def __post_init__(self):
        self.seeds = tuple(self.seeds) or (self.config.sample.seed,)

    def key(self, params: dict, p0: float, seed: int) -> tuple[str, str]:
        contact, sample = self.materials(params, p0, seed)
        h = digest({"stage": "calibration-cd", "contact": _plain(contact), "sizes": _plain(self.config.sizes),
                    "sample": _plain(sample), "loading": _plain(self.config.loading), "path": _plain(CD),
                    "limit": self.limit, "version": software_version(), "code": code_digests("sample")})
        return f"calibration/{h}.nc", h

    def materials(self, params: dict, p0: float, seed: int):
        return materials_at(self.config, params, p0, seed, self.n_particles, self.preparation_p0)

    def paths(self, points: list[tuple[dict, int]]) -> list[list[xr.Dataset]]:
        """For each (params, seed), the path dataset of every lab curve: stored, or run in parallel
        (one task per (params, seed) with a curve missing: :func:`cd_series_task`)."""
        found: dict[tuple[int, int], xr.Dataset] = {}
        tasks, names = {}, {}
        for i, (params, seed) in enumerate(points):
            missing = []
            for j, p0 in enumerate(self.lab.p0):
                name, h = self.key(params, p0, seed)
                ds = self.store.get_dataset(name, h)
                if ds is None:
                    missing.append((j, name, h))
                else:
                    found[(i, j)] = ds
            if not missing:
                continue
            # only the curves not stored: a run killed between a task's curves keeps the ones it
            # wrote, and each sample is built alone (bit for bit), so the rest need not run again
            samples = [self.materials(params, self.lab.p0[j], seed)[1] for j, _, _ in missing]
            contact = self.materials(params, self.lab.p0[0], seed)[0]
            tasks[i] = (contact, self.config.sizes, samples, self.config.loading, self.limit)
            names[i] = missing

        def finished(i, series):
            for (j, name, h), ds in zip(names[i], series):
                self.store.put_dataset(name, ds, h)
                found[(i, j)] = ds
            self.ran += len(series)

        if tasks:
            self._say(f"calibrate: {sum(map(len, names.values()))} CD path(s) of {len(tasks)} sample seed(s) to run, "
                      f"{len(points) - len(tasks)} sample seed(s) stored")
            run_tasks(cd_series_task, tasks, on_done=finished, workers=self.workers, scheduler=self.scheduler)
        return [[found[(i, j)] for j in range(len(self.lab.p0))] for i in range(len(points))]

    def features(self, runs: list[xr.Dataset]) -> np.ndarray:
        """(F,) features of one parameter set's paths on one seed; NaN when a path failed."""
        if any(ds.attrs.get("failed") for ds in runs):
            return np.full(self.lab.problem.lab.size, np.nan)
        return np.concatenate([cs.curve_features(t, **path_curve(ds)) for t, ds in zip(self.lab.targets, runs)])

    def __call__(self, u: np.ndarray) -> np.ndarray:
        points = [(self.params(x), s) for x in np.atleast_2d(u) for s in self.seeds]
        runs = self.paths(points)
        k = len(self.seeds)
        groups = [runs[i: i + k] for i in range(0, len(runs), k)]
        self.failures += ["; ".join(filter(None, (failure(r) for r in g))) for g in groups]
        self.void_ratios += [mean_void_ratio(g) for g in groups]
        return np.vstack([np.mean([self.features(r) for r in g], axis=0) for g in groups])

    def params(self, u) -> dict[str, float]:
        """All five parameters at unit-cube point ``u``: the free ones from it, the fixed ones from
        the material file."""
        out = {name: _current(self.config, name) for name in PARAMETERS}
        out.update(self.box.as_dict(u))
        return out

    def _say(self, text: str) -> None:
        if self.log is not None:
            self.log(text)


def mean_void_ratio(series: list[list[xr.Dataset]]) -> float:
    """Mean void ratio after consolidation of the samples of one evaluation (per seed, per curve);
    NaN when one failed."""
    values = [float(ds.attrs.get("sample_void_ratio", math.nan)) for runs in series for ds in runs]
    return float(np.mean(values)) if values else math.nan


def prepared_at_lab_void_ratio(config: cfg.RunConfig, settings: CalibrateSettings):
    """(config, settings) of a calibration: with ``[lab] void_ratio`` every sample is prepared to it
    (``[sample] target_void_ratio``) and ``compaction_friction_deg``, which it replaces, is fixed;
    without, both as they are."""
    e = config.lab.void_ratio
    if e is None:
        return config, settings
    config = config.replace("sample", target_void_ratio=e)
    if "compaction_friction_deg" not in settings.fixed:
        settings = dataclasses.replace(settings, fixed=tuple(settings.fixed) + ("compaction_friction_deg",))
    return config, settings


def failure(runs: list[xr.Dataset]) -> str:
    """Why one parameter set's simulations failed ('' when none did)."""
    return "; ".join(ds.attrs["failed"] for ds in runs if ds.attrs.get("failed"))


def _plain(section) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(section), default=str))


def _current(config: cfg.RunConfig, name: str) -> float:
    return float(getattr(getattr(config, PARAMETER_SECTION[name]), name))


def calibration_hash(config: cfg.RunConfig, settings: CalibrateSettings) -> str:
    """Hash of everything a calibration's result depends on (the lab curves by content, the source
    of the packages it runs); the stored DEM paths are keyed by the DEM's source alone, so an edit
    of the search reruns the search on them."""
    lab = []
    for c in config.lab.cd_curves:  # by content; a missing file hashes as None (read_lab reports it)
        path = cfg.lab_curve_path(config, c)
        lab.append({"p0": c.p0, "sha256": file_sha256(path) if path.is_file() else None})
    return digest({"stage": "calibrate", "calibrate": _plain(settings), "lab": lab,
                   "contact": _plain(config.contact), "sizes": _plain(config.sizes),
                   "sample": _plain(config.sample), "loading": _plain(config.loading),
                   "replicates": _plain(config.replicates), "version": software_version(),
                   "code": code_digests("calibrate")})


@dataclass(frozen=True)
class CalibrationResult:
    """What :func:`calibrate` made: the calibrated parameters, their posterior, the files."""

    params: dict[str, float]  #: all five parameters of the calibrated material
    posterior: cs.Posterior
    misfit: float  #: of the calibrated set's own simulation
    curve_misfit: tuple[float, ...]  #: per lab curve (and void ratio)
    replicate_misfit: float | None  #: misfit between the calibrated set on different sample seeds
    evaluations: int  #: parameter sets evaluated, the calibrated one and the replicates included
    tasks_run: int  #: CD paths run by this call (the rest came from the store)
    out: Path
    summaries: dict  #: per curve: lab and calibrated peak q/p, E50, ε_v at peak, peak φ


def calibrate(config: cfg.RunConfig, out: Path, *, settings: CalibrateSettings | None = None,
              workers: int | None = None, scheduler: str | None = None, force: bool = False,
              log=None) -> CalibrationResult:
    """Calibrate the material of ``config`` on its lab curves; outputs in ``out`` (module docstring).

    ``settings`` replaces the material's ``[calibrate]`` section. An up-to-date calibration in
    ``out`` is read back, not rerun (unless ``force``); its stored evaluations are reused either way.
    """
    t0 = time.perf_counter()
    config, settings = prepared_at_lab_void_ratio(config, settings or config.calibrate)
    lab = read_lab(config, settings)
    store = RunStore(Path(out), attrs={"material": config.material.name, "material_file": config.source})
    store.clean_temporaries()
    h = calibration_hash(config, settings)
    box = cs.ParameterBox.from_settings(settings)
    n_particles = settings.n_particles or config.sample.n_particles
    k = settings.seeds or config.replicates.seeds
    groups = [tuple(config.sample.seed + g * k + i for i in range(k)) for g in range(settings.noise_groups + 1)]
    evaluator = Evaluator(config, store, lab, box, strain_limit(lab), n_particles, workers, scheduler, log,
                          seeds=groups[0], preparation_p0=min(lab.p0) if settings.preparation == "shared" else None)
    say = log or (lambda text: None)
    if not force:
        ds = store.get_dataset(SEARCH_FILE, h)
        if ds is not None and store.is_current(CALIBRATED_FILE, h) and store.is_current(REPORT_FILE, h):
            say("calibrate: up to date")
            return _result_from_dataset(ds, Path(out))
    say(f"calibrate: {box.dim} parameters ({', '.join(box.names)}), {len(lab.targets)} curves, "
        f"N = {n_particles}, {k} sample seed(s) per evaluation, {settings.design_points} designed + "
        f"{settings.iterations} x {settings.batch} refined")
    found = cs.search(box, settings, lab.problem, evaluator)
    best_u = found["best_u"]
    best = evaluator.params(best_u)
    runs = evaluator.paths([(best, s) for g in groups for s in g])
    confirm = [runs[i * k: (i + 1) * k] for i in range(len(groups))]  # per group, per seed, per curve
    confirm_features = np.vstack([np.mean([evaluator.features(r) for r in g], axis=0) for g in confirm])
    if not np.all(np.isfinite(confirm_features[0])):
        raise RuntimeError(f"the calibrated parameters failed to simulate: "
                           f"{'; '.join(filter(None, (failure(r) for r in confirm[0])))}")
    replicate = _replicate_misfit(lab.problem, confirm_features)
    ok = np.all(np.isfinite(found["features"]), axis=1)
    u_all = np.vstack([found["u"], best_u])
    f_all = np.vstack([found["features"], confirm_features[0]])
    ok = np.append(ok, True)
    post = cs.posterior(box, u_all[ok], f_all[ok], lab.problem, best_u, replicate_misfit=replicate,
                        seed=settings.seed)
    per_curve = lab.problem.per_curve(confirm_features[0])
    summaries = {}
    for j, (t, raw) in enumerate(zip(lab.targets, lab.raw)):
        top = float(np.max(raw["eps_a"]))
        summaries[_curve_name(t.p0)] = {
            "lab": curve_summary(t.p0, raw["eps_a"], raw["q"], raw["eps_v"]),
            "calibrated": curve_summary(t.p0, **mean_curve([r[j] for r in confirm[0]], top)),
            "calibrated_per_seed": [curve_summary(t.p0, **path_curve(r[j]), eps_a_max=top) for r in confirm[0]],
            "other_seeds": [curve_summary(t.p0, **mean_curve([r[j] for r in g], top)) for g in confirm[1:]
                            if not any(r[j].attrs.get("failed") for r in g)]}
    dataset = _search_dataset(config, settings, evaluator, found, best_u, confirm, confirm_features, groups,
                              post, replicate, summaries)
    result = CalibrationResult(params=best, posterior=post, misfit=float(cs.misfit(per_curve)),
                               curve_misfit=tuple(map(float, per_curve)), replicate_misfit=replicate,
                               evaluations=len(found["u"]) + len(groups), tasks_run=evaluator.ran, out=Path(out),
                               summaries=summaries)
    store.put_file(CALIBRATED_FILE, lambda tmp: tmp.write_text(calibrated_material(config, best, Path(out), n_particles,
                                                                                 evaluator.preparation_p0)), h)
    store.put_dataset(SEARCH_FILE, dataset, h)
    store.put_file(REPORT_FILE, lambda tmp: write_calibration_report(tmp, Path(out), result, lab, dataset, config), h)
    say("calibrate: " + ", ".join(f"{n} = {post.best[n]:.4g} (posterior {post.mean[n]:.4g} ± {post.std[n]:.2g})"
                                  for n in post.names))
    say(f"calibrate: done in {time.perf_counter() - t0:.1f} s, misfit {result.misfit:.4g}, "
        f"{evaluator.ran} path(s) run; {Path(out) / CALIBRATED_FILE}")
    return result


def mean_curve(runs: list[xr.Dataset], eps_a_max: float = math.inf) -> dict[str, np.ndarray]:
    """(eps_a, q, eps_v) of one curve averaged over sample seeds (one path dataset each), up to
    ``eps_a_max`` and to where the shortest path ends; the axial strains are the union of the
    paths' records, so that one seed gives its own records back."""
    curves = [path_curve(ds) for ds in runs]
    top = min([eps_a_max] + [float(np.max(c["eps_a"])) for c in curves])
    grid = np.unique(np.concatenate([c["eps_a"][c["eps_a"] <= top] for c in curves]))
    out = {"eps_a": grid}
    for name in ("q", "eps_v"):
        out[name] = np.mean([np.interp(grid, c["eps_a"], c[name]) for c in curves], axis=0)
    return out


def _replicate_misfit(problem: cs.Problem, features: np.ndarray) -> float | None:
    """Mean misfit between the calibrated set's curves on different sample seeds (the noise floor),
    normalised like the lab misfit; None without replicates or when one failed."""
    rows = [f for f in features if np.all(np.isfinite(f))]
    if len(rows) < 2:
        return None
    values = []
    for a in range(len(rows)):
        for b in range(a + 1, len(rows)):
            values.append(float(cs.Problem(rows[b], problem.n_curves).misfit(rows[a])))
    return float(np.mean(values))


def _curve_name(p0: float) -> str:
    return f"CD-{p0 * 1e-3:g}kPa"


def calibrated_material(config: cfg.RunConfig, params: dict[str, float], out: Path, n_particles: int,
                        preparation_p0: float | None = None) -> str:
    """Material-file text of ``config`` with the calibrated ``params``, the sample size they were
    calibrated at (the parameters absorb that size's behaviour) and the stress its packings were
    expanded at (``[sample] preparation_p0``: the samples of ``pipeline all`` are then prepared as
    the calibration's were); lab CSV paths rewritten relative to ``out`` (where the file is
    written), so that it runs and recalibrates as it is."""
    contact = dataclasses.replace(config.contact, **{k: _round(v) for k, v in params.items()
                                                     if PARAMETER_SECTION[k] == "contact"})
    sample = dataclasses.replace(config.sample, n_particles=int(n_particles), preparation_p0=preparation_p0,
                                 **{k: _round(v) for k, v in params.items() if PARAMETER_SECTION[k] == "sample"})
    curves = tuple(dataclasses.replace(c, file=os.path.relpath(cfg.lab_curve_path(config, c).resolve(),
                                                               Path(out).resolve()))
                   for c in config.lab.cd_curves)
    material = dataclasses.replace(config.material, description=(
        f"{config.material.description} (calibrated by pipeline calibrate on its [lab] cd_curves)").strip())
    calibrated = dataclasses.replace(config, contact=contact, sample=sample, material=material,
                                     lab=dataclasses.replace(config.lab, cd_curves=curves))
    header = (f"# {config.material.name}: calibrated from {config.source} by pipeline calibrate "
              f"(software {software_version()}); see calibration.md beside this file.\n")
    return header + cfg.dump(calibrated)


def _round(value: float) -> float:
    """Six significant digits: far below the posterior spread, and a readable material file."""
    return float(f"{value:.6g}")


# --- the search dataset ----------------------------------------------------------------------

def _search_dataset(config, settings, evaluator: Evaluator, found: dict, best_u, confirm, confirm_features, groups,
                    post, replicate, summaries) -> xr.Dataset:
    lab, box = evaluator.lab, evaluator.box
    n_search = len(found["u"])
    u = np.vstack([found["u"]] + [best_u] * len(groups))
    features = np.vstack([found["features"], confirm_features])
    role = (["design" if b == 0 else f"refine-{b}" for b in found["batch"]]
            + ["calibrated"] + [f"noise-group-{g}" for g in range(1, len(groups))])
    seed_of = [groups[0][0]] * (n_search + 1) + [g[0] for g in groups[1:]]
    n_curves, g = len(lab.targets), lab.targets[0].grid.size
    per = lab.problem.per_curve(features)
    sim = features[:, : lab.problem.lab.size].reshape(len(u), n_curves, 2, g)
    scales_q = np.array([t.q_scale for t in lab.targets])
    scales_v = np.array([t.eps_v_scale for t in lab.targets])
    params = np.array([[evaluator.params(x)[n] for n in PARAMETERS] for x in u])
    curves = [_curve_name(t.p0) for t in lab.targets]
    failed = evaluator.failures + ["; ".join(filter(None, (failure(r) for r in g))) for g in confirm]
    values = {
        "value": params, "unit_point": u, "misfit": cs.misfit(per), "curve_misfit": per,
        "role": np.array(role, dtype=object), "sample_seed": np.array(seed_of, dtype=np.int64),
        "failed": np.array(failed, dtype=object),
        "sim_q": sim[:, :, 0, :] * scales_q[None, :, None], "sim_eps_v": sim[:, :, 1, :] * scales_v[None, :, None],
        "lab_q": np.array([t.q for t in lab.targets]), "lab_eps_v": np.array([t.eps_v for t in lab.targets]),
        "eps_a": np.array([t.grid for t in lab.targets]), "p0": np.array(lab.p0),
        "posterior_mean": [post.mean[n] for n in box.names], "posterior_std": [post.std[n] for n in box.names],
        "posterior_q05": [post.q05[n] for n in box.names], "posterior_q95": [post.q95[n] for n in box.names],
        "calibrated": [post.best[n] for n in box.names], "correlation": post.correlation,
        "prior_low": box.low, "prior_high": box.high,
    }
    values["sim_void_ratio"] = np.array(evaluator.void_ratios + [mean_void_ratio(g) for g in confirm])
    declared = schema.CALIBRATION_SEARCH
    ds = xr.Dataset(
        {name: (declared[name].dims, value, declared[name].attrs()) for name, value in values.items()},
        coords={"parameter": list(PARAMETERS), "free_parameter": list(box.names),
                "free_parameter_2": list(box.names), "curve": curves, "term": curves,
                "evaluation": np.arange(len(u))},
    )
    ds.attrs.update({"stage": "calibrate", "temperature": post.temperature,
                     "replicate_misfit": replicate if replicate is not None else "none",
                     "effective_samples": post.effective_samples, "strain_limit": evaluator.limit,
                     "n_particles": evaluator.n_particles, "summaries": json.dumps(summaries),
                     "seeds_per_evaluation": len(groups[0]),
                     "preparation_p0": evaluator.preparation_p0 if evaluator.preparation_p0 is not None else "each p0",
                     "target_void_ratio": (config.sample.target_void_ratio
                                           if config.sample.target_void_ratio is not None else "none"),
                     "log_scale": ",".join(n for n in box.names if n in settings.log_scale)})
    return ds


def _result_from_dataset(ds: xr.Dataset, out: Path) -> CalibrationResult:
    """The result of a stored calibration, read back from its search dataset."""
    names = tuple(str(n) for n in ds["free_parameter"].values)
    k = int(np.flatnonzero(ds["role"].values == "calibrated")[0])
    params = {str(n): float(v) for n, v in zip(ds["parameter"].values, ds["value"].values[k])}
    post = cs.Posterior(names=names, best={n: float(v) for n, v in zip(names, ds["calibrated"].values)},
                        mean=dict(zip(names, map(float, ds["posterior_mean"].values))),
                        std=dict(zip(names, map(float, ds["posterior_std"].values))),
                        q05=dict(zip(names, map(float, ds["posterior_q05"].values))),
                        q95=dict(zip(names, map(float, ds["posterior_q95"].values))),
                        correlation=ds["correlation"].values, temperature=float(ds.attrs["temperature"]),
                        effective_samples=float(ds.attrs["effective_samples"]))
    rep = ds.attrs["replicate_misfit"]
    return CalibrationResult(params=params, posterior=post, misfit=float(ds["misfit"].values[k]),
                             curve_misfit=tuple(map(float, ds["curve_misfit"].values[k])),
                             replicate_misfit=None if isinstance(rep, str) else float(rep),
                             evaluations=int(ds.sizes["evaluation"]), tasks_run=0, out=out,
                             summaries=json.loads(ds.attrs["summaries"]))
