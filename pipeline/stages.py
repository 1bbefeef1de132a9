"""The stage graph of a run: sample → meridian + deviatoric (+ calibration) → fit → fem → report.

:data:`STAGES` is the graph: for each stage the stages it reads, the configuration sections its
hash covers, the package function that computes it (each a pure function in its own package:
``dem.stages``, ``criteria.stage``, ``fem.stage``, :mod:`pipeline.report`) and the files it
writes. :class:`Run` dispatches: it decides which stages must run, hands each its inputs and writes
its outputs through :class:`~pipeline.store.RunStore`; file names and hashes are
:class:`~pipeline.run_dir.RunDirectory`'s, log lines :mod:`pipeline.messages`'. A stage's hash
covers its configuration sections, the hashes of the stages it reads from and the software
version, so changing the FEM mesh reruns only ``fem`` and ``report``. Paths are stored one file
each (``paths/<name>.nc``) as soon as they finish, so an interrupted run keeps its finished paths.

With ``[replicates] seeds = K`` (``--seeds K``) the run makes K independent samples (seeds
``sample.seed``, ``sample.seed + 1``, …; ``sample.nc`` and ``sample_s<seed>.nc``) and runs every
path on each (``paths/<name>.nc`` for the first sample, ``paths/<name>_s<seed>.nc`` for the
others, all K × paths in parallel). Each sample and path keeps its own hash, so adding seeds reuses
the ones already stored. The family datasets then label the paths ``<name>_s<seed>`` with the
coordinates ``path_name`` and ``sample_seed`` along ``path``; the fit pools the failure states of
all samples. The calibration CDs stay on the first sample.

One :class:`~pipeline.execute.WorkerPool` serves every stage of a :class:`Run` (a worker's start-up
is paid once per run, not per stage), and ``pipeline all`` hands the paths of the meridian,
deviatoric and calibration stages to it as one batch, the longest first, so that no stage waits
for its last path while a worker idles.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import xarray as xr

import schema
from criteria.export import read_criteria_json
from criteria.points import read_points
from criteria.stage import fit_stage
from dem.params import MERIDIAN_PATHS
from dem.records import concat_paths
from dem.sample_io import read_packing
from dem.stages import path_stage, sample_stage
from fem.output import write_vtu
from fem.stage import FootingInputError, footing
from fem.verify import run_cases
from pipeline import messages
from pipeline import progress as progress_mod
from pipeline.calibrate import calibrate as calibrate_material
from pipeline.calibrate import calibration_hash
from pipeline.config import ConfigError, RunConfig, lab_curve_path, read_lab_curve
from pipeline.execute import WorkerPool, run_tasks
from pipeline.report import ReportInputs, write_report
from pipeline.run_dir import KPA, RunDirectory, RunOptions
from pipeline.store import digest

__all__ = ["STAGES", "STAGE_ORDER", "Run", "RunOptions", "Stage", "StageFailed"]


class StageFailed(RuntimeError):
    """A stage that ran and failed for a reason the user can act on (one line)."""


def sample_task(contact, sizes, sample, packing):
    """One sample in a worker process (several seeds are consolidated in parallel)."""
    return sample_stage(contact, sizes, sample, packing=packing)


def path_task(sample_ds: xr.Dataset, spec, contact, loading, max_shear_strain: float, progress_file: str | None):
    """One path in a worker process (module level, so that it pickles by reference)."""
    progress = None
    if progress_file:
        report = progress_mod.file_reporter(progress_file)

        def progress(strain: float, q_over_p: float) -> None:
            report(strain, max_shear_strain, q_over_p)

    return path_stage(sample_ds, spec, contact, loading, max_shear_strain, progress=progress)


@dataclass
class Run:
    """Runs (or reuses) the stages of one run directory; one method per stage of :data:`STAGES`."""

    config: RunConfig
    options: RunOptions
    log: progress_mod.Log = field(default=None)

    def __post_init__(self):
        self.dir = RunDirectory(self.config, self.options)
        self.store = self.dir.store
        self.store.clean_temporaries()
        if self.log is None:
            self.log = progress_mod.Log(Path(self.options.out) / "pipeline.log", quiet=self.options.quiet)
        self.wall_times: dict[str, float] = {}
        self.pool = WorkerPool(self.options.workers)

    def close(self) -> None:
        """End the worker processes (after the running tasks)."""
        self.pool.close()

    def run(self, stage: str):
        """Run ``stage`` and what it needs (whatever is not up to date)."""
        return STAGES[stage].run(self)

    def _forced(self, stage: str) -> bool:
        return stage in self.options.force

    def _timed(self, stage: str, t0: float) -> None:
        self.wall_times[stage] = self.wall_times.get(stage, 0.0) + time.perf_counter() - t0

    # -- sample ------------------------------------------------------------------------------
    def _stored_sample(self, name: str, h: str) -> xr.Dataset | None:
        """A sample made or read earlier in this invocation, or a current stored one (unless forced)."""
        ds = self.dir.remembered(name, h)
        if ds is not None or self._forced("sample"):
            return ds
        ds = self.store.get_dataset(name, h)
        if ds is not None:
            self.log.info(messages.up_to_date("sample", name))
            self.dir.keep(name, h, ds)
        return ds

    def sample(self, p0: float | None = None, seed: int | None = None) -> xr.Dataset:
        """The consolidated sample at the material's p0, or at another ``p0`` (calibration), from
        the material's seed or ``seed``."""
        name, h = self.dir.sample_file(p0, seed), self.dir.hash_sample(p0, seed)
        ds = self._stored_sample(name, h)
        if ds is not None:
            return ds
        c = self.config
        settings = self.dir.sample_settings(p0, seed)
        packing = self.options.packing
        t0 = time.perf_counter()
        n = len(read_packing(packing).radius) if packing else settings.n_particles
        self.log.info(messages.consolidating(n, settings.p0, packing=packing,
                                             seed=settings.seed if c.replicates.seeds > 1 else None))
        ds = sample_stage(c.contact, c.sizes, settings, packing=packing)
        self.store.put_dataset(name, ds, h)
        self.dir.keep(name, h, ds)
        self._timed("sample", t0)
        self.log.info(messages.done("sample", name, time.perf_counter() - t0))
        return ds

    def samples(self) -> dict[int, xr.Dataset]:
        """Seed -> consolidated sample, for every seed of the run; the missing ones are made in
        parallel (the same workers as the paths) and each stored as it finishes."""
        d = self.dir
        seeds = d.seeds()
        if len(seeds) > 1 and self.options.packing:
            raise StageFailed("an imported packing is one sample: replicates.seeds must be 1 with --packing")
        found = {s: self._stored_sample(d.sample_file(seed=s), d.hash_sample(seed=s)) for s in seeds}
        missing = [s for s in seeds if found[s] is None]
        if len(missing) <= 1:  # a worker process would only add its start-up time
            return {s: found[s] if found[s] is not None else self.sample(seed=s) for s in seeds}
        c = self.config
        t0 = time.perf_counter()
        self.log.info(messages.consolidating_in_parallel(len(missing), c.sample.n_particles, missing, c.sample.p0))
        tasks = {s: (c.contact, c.sizes, d.sample_settings(seed=s), None) for s in missing}

        def finished(seed, ds):
            name, h = d.sample_file(seed=seed), d.hash_sample(seed=seed)
            self.store.put_dataset(name, ds, h)
            d.keep(name, h, ds)
            found[seed] = ds
            self.log.info(messages.done("sample", name))

        run_tasks(sample_task, tasks, on_done=finished, scheduler=self.options.scheduler, pool=self.pool)
        self._timed("sample", t0)
        return found

    # -- paths -------------------------------------------------------------------------------
    def paths(self, family: str) -> xr.Dataset:
        """The ``meridian`` or ``deviatoric`` dataset, running only the paths not yet stored."""
        d = self.dir
        name = f"{family}.nc"
        h = d.hash_family(family)
        if not self._forced(family):
            ds = self.store.get_dataset(name, h)
            if ds is not None:
                self.log.info(messages.up_to_date(family))
                return ds
        specs = d.family_specs(family)
        seeds = d.seeds()
        jobs = self._family_jobs(family)
        t0 = time.perf_counter()
        done = self._run_paths(family, jobs, d.limit(family), force=self._forced(family))
        if len(seeds) == 1:
            combined = concat_paths([done[s.name] for s in specs])
        else:  # path-major: CD_s1, CD_s2, ..., CMS_s1, ...
            combined = concat_paths([
                done[d.path_key(spec.name, seed)].assign_coords(
                    path=[d.path_label(spec.name, seed)], path_name=("path", [spec.name]),
                    sample_seed=("path", [seed]))
                for spec in specs for seed in seeds])
            for coord in (schema.PATH_NAME, schema.SAMPLE_SEED):
                combined[coord.name].attrs.update(coord.attrs())
            combined.attrs["sample_seeds"] = seeds
        self.store.put_dataset(name, combined, h)
        self._timed(family, t0)
        return combined

    def _family_jobs(self, family: str) -> dict[str, tuple]:
        """Path key -> (sample, spec, hash) of every path of ``family`` on every sample."""
        d = self.dir
        specs = d.family_specs(family)
        if not specs:
            raise StageFailed(f"{family}: no paths selected")
        samples = self.samples()
        return {d.path_key(spec.name, seed): (samples[seed], spec, d.hash_path(spec, family, seed))
                for seed in d.seeds() for spec in specs}

    def meridian(self) -> xr.Dataset:
        return self.paths("meridian")

    def deviatoric(self) -> xr.Dataset:
        return self.paths("deviatoric")

    def _run_paths(self, stage: str, jobs: dict, limit: float, *, force: bool) -> dict[str, xr.Dataset]:
        """One dataset per path name of ``jobs`` (name -> (sample, spec, hash)): the stored
        ``paths/<name>.nc`` where current, the others run in parallel and stored as each finishes."""
        return self._run_path_batches([(stage, jobs, limit, force)])[stage]

    def _run_path_batches(self, batches: list[tuple]) -> dict[str, dict[str, xr.Dataset]]:
        """:meth:`_run_paths` of several stages ``(stage, jobs, limit, force)`` with one call of the
        workers: stage -> path name -> dataset."""
        done: dict[str, dict[str, xr.Dataset]] = {}
        tasks, owner = {}, {}
        progress_dir = Path(self.options.out) / "progress"
        for stage, jobs, limit, force in batches:
            done[stage], kept = {}, {}
            for name, (sample_ds, spec, h) in jobs.items():
                ds = self.dir.remembered(f"paths/{name}.nc", h)  # run earlier in this invocation
                if ds is None and not force:
                    ds = kept[name] = self.store.get_dataset(f"paths/{name}.nc", h)
                if ds is not None:
                    done[stage][name] = ds
                    continue
                tasks[name] = (sample_ds, spec, self.config.contact, self.config.loading, limit,
                               str(progress_dir / f"{name}.json"))
                owner[name] = stage, h
            kept = {name: ds for name, ds in kept.items() if ds is not None}
            if kept:
                self.log.info(messages.paths_kept(stage, kept))
        # the longest paths (largest strain limit) first: the last ones to finish are short ones
        order = sorted(tasks, key=lambda name: -tasks[name][4])

        def finished(key, ds):
            stage, h = owner[key]
            self.store.put_dataset(f"paths/{key}.nc", ds, h)
            self.dir.keep(f"paths/{key}.nc", h, ds)
            done[stage][key] = ds
            self.log.info(messages.path_done(stage, key))

        with progress_mod.PathMonitor(progress_dir, order, self.log):
            run_tasks(path_task, {name: tasks[name] for name in order}, on_done=finished,
                      scheduler=self.options.scheduler, pool=self.pool)
        return done

    def calibration(self) -> xr.Dataset:
        """CD at each calibration confining stress (``calibration.nc``, paths ``CD-100kPa`` ...).

        The CD path at the material's own p0 is taken from the meridian stage (it is the same
        computation); other confining stresses consolidate their own sample from the same seed.
        """
        d = self.dir
        cd = dataclasses.replace(MERIDIAN_PATHS["CD"], family="custom")
        levels = list(self.config.paths.calibration_p0)
        names = d.calibration_names()
        h = d.hash_calibration()
        if not self._forced("calibration"):
            ds = self.store.get_dataset("calibration.nc", h)
            if ds is not None:
                return ds
        t0 = time.perf_counter()
        reused = {}
        for name, p0 in zip(names, levels):
            if self._calibration_reuses_meridian(p0):
                first = self.paths("meridian").sel(path=[d.path_label("CD")])
                reused[name] = first.drop_vars(["path_name", "sample_seed"], errors="ignore").assign_coords(path=[name])
        done = {**reused, **self._run_paths("calibration", self._calibration_jobs(), d.limit("meridian"),
                                            force=self._forced("calibration"))}
        combined = concat_paths([done[n] for n in names])
        self.store.put_dataset("calibration.nc", combined, h)
        self._timed("calibration", t0)
        return combined

    def _calibration_reuses_meridian(self, p0: float) -> bool:
        return p0 == self.config.sample.p0 and "CD" in self.config.paths.meridian

    def _calibration_jobs(self) -> dict[str, tuple]:
        """Path key -> (sample, spec, hash) of the calibration CDs not taken from the meridian stage."""
        d = self.dir
        cd = dataclasses.replace(MERIDIAN_PATHS["CD"], family="custom")
        return {name: (self.sample(p0), dataclasses.replace(cd, name=name), d.hash_calibration_path(p0))
                for name, p0 in zip(d.calibration_names(), self.config.paths.calibration_p0)
                if not self._calibration_reuses_meridian(p0)}

    def _all_paths(self) -> None:
        """Every path that the meridian, deviatoric and calibration stages will run, as one batch.

        The workers start first, so that they import and load their kernels while this process
        consolidates the samples.
        """
        d = self.dir
        batches = []
        for stage, name, h in (("meridian", "meridian.nc", d.hash_family("meridian")),
                               ("deviatoric", "deviatoric.nc", d.hash_family("deviatoric")),
                               ("calibration", "calibration.nc", d.hash_calibration())):
            if self._forced(stage) or not self.store.is_current(name, h):
                batches.append(stage)
        if not batches:
            return
        if self.options.scheduler is None:
            seeds = len(d.seeds())
            self.pool.start(sum(len(self.config.paths.calibration_p0) if stage == "calibration"
                                else seeds * len(d.family_specs(stage)) for stage in batches))
        work = [(stage, self._calibration_jobs() if stage == "calibration" else self._family_jobs(stage),
                 d.limit("meridian" if stage == "calibration" else stage), self._forced(stage)) for stage in batches]
        t0 = time.perf_counter()
        self._run_path_batches(work)
        self._timed(" + ".join(batches), t0)

    # -- fit and fem -------------------------------------------------------------------------
    def fit(self) -> tuple[xr.Dataset, dict]:
        h = self.dir.hash_fit()
        if not self._forced("fit"):
            ds = self.store.get_dataset("criteria.nc", h)
            js = self.store.get_json("criteria.json", h)
            if ds is not None and js is not None:
                self.log.info(messages.up_to_date("fit"))
                return ds, js
        if self.options.points:
            inputs = read_points(self.options.points)
        else:
            inputs = concat_paths([self.paths("meridian"), self.paths("deviatoric")])
        t0 = time.perf_counter()
        ds, js = fit_stage(self.config.fit, inputs)
        self.store.put_dataset("criteria.nc", ds, h)
        self.store.put_json("criteria.json", js, h)
        self._timed("fit", t0)
        self.log.info(messages.chosen(js.get("chosen")))
        return ds, js

    def criteria_json(self) -> dict:
        if self.options.criterion_file:
            return read_criteria_json(self.options.criterion_file)
        return self.fit()[1]

    def fem(self) -> xr.Dataset:
        h = self.dir.hash_fem()
        if not self._forced("fem"):
            ds = self.store.get_dataset("footing.nc", h)
            if ds is not None and self.store.is_current("footing.vtu", h):
                self.log.info(messages.up_to_date("fem"))
                return ds
        criteria = self.criteria_json()
        t0 = time.perf_counter()
        try:
            ds, mesh = footing(self.config.fem, criteria, map_tasks=self._local_map)
        except FootingInputError as err:  # criteria.json and [fem] do not define a footing: bad input
            source = self.options.criterion_file or Path(self.options.out) / "criteria.json"
            raise ConfigError(f"{source}: {err} (with [fem] of {self.config.source})") from None
        self.store.put_file("footing.vtu", lambda tmp: write_vtu(mesh, tmp), h)
        self.store.put_dataset("footing.nc", ds, h)
        self._timed("fem", t0)
        for name in ds["criterion"].values:
            self.log.info(messages.bearing_capacity(name, ds.sel(criterion=name), self.config.fem.width))
        return ds

    def _local_map(self, fn, items) -> list:
        """``[fn(item) for item in items]`` on the local worker processes (the FEM's analyses:
        independent, one-threaded, and small to ship, so never sent to a cluster)."""
        results = {}
        run_tasks(fn, {k: (item,) for k, item in enumerate(items)}, on_done=results.__setitem__, pool=self.pool)
        return [results[k] for k in range(len(items))]

    def verify(self) -> list[dict]:
        cases = run_cases(self.config.fem.mesh_level)
        self.store.put_json("verification.json", cases, digest(cases))
        for c in cases:
            self.log.info(messages.verification_case(c))
        return cases

    # -- report ------------------------------------------------------------------------------
    def report(self) -> Path:
        h = self.dir.hash_report()
        if not self._forced("report") and self.store.is_current("report.md", h):
            self.log.info(messages.up_to_date("report"))
            return Path(self.options.out) / "report.md"
        inputs = self.report_inputs()
        t0 = time.perf_counter()
        path = write_report(inputs, self.store, h)
        self._timed("report", t0)
        return path

    def report_inputs(self) -> ReportInputs:
        """Everything the report shows, made or read first (in the order of the stage graph's needs)."""
        c = self.config
        footing_ds = self.fem()
        crit, js = self.fit()
        families = {family: self.paths(family) for family in ("meridian", "deviatoric")}
        calibration = self.calibration()
        lab = [(f"{KPA * curve.p0:g} kPa", read_lab_curve(lab_curve_path(c, curve))) for curve in c.lab.cd_curves]
        return ReportInputs(config=c, out=Path(self.options.out), calibration=calibration, families=families,
                            criteria=crit, criteria_json=js, footing=footing_ds, lab_curves=lab,
                            wall_times=self.wall_times)

    # -- calibrate: a new material from the lab curves (not part of ``all``) --------------------
    def calibrate(self):
        """The material's contact parameters from its ``[lab]`` curves (:mod:`pipeline.calibrate`)."""
        return calibrate_material(self.config, Path(self.options.out), workers=self.options.workers,
                                  scheduler=self.options.scheduler, force=self._forced("calibrate"),
                                  log=self.log.info)

    def all(self) -> Path:
        self._all_paths()
        self.fem()
        return self.report()


@dataclass(frozen=True)
class Stage:
    """One node of the stage graph."""

    name: str
    inputs: tuple[str, ...]  #: the stages whose outputs it reads
    sections: tuple[str, ...]  #: the configuration sections its hash covers
    function: Callable  #: the package function that computes it
    outputs: tuple[str, ...]  #: the files that carry its hash (per-path files and figures aside)
    run: Callable[[Run], object]  #: runs it (and what it needs) in a :class:`Run`
    hash: Callable[[RunDirectory], str]  #: the hash its outputs must carry


STAGES: dict[str, Stage] = {s.name: s for s in (
    Stage("sample", (), ("contact", "sizes", "sample"), sample_stage, ("sample.nc",),
          Run.samples, RunDirectory.hash_sample),
    Stage("meridian", ("sample",), ("contact", "loading", "paths", "replicates"), path_stage, ("meridian.nc",),
          Run.meridian, lambda d: d.hash_family("meridian")),
    Stage("deviatoric", ("sample",), ("contact", "loading", "paths", "replicates"), path_stage, ("deviatoric.nc",),
          Run.deviatoric, lambda d: d.hash_family("deviatoric")),
    Stage("calibration", ("sample", "meridian"), ("contact", "loading", "paths"), path_stage, ("calibration.nc",),
          Run.calibration, RunDirectory.hash_calibration),
    Stage("fit", ("meridian", "deviatoric"), ("fit",), fit_stage, ("criteria.nc", "criteria.json"),
          Run.fit, RunDirectory.hash_fit),
    Stage("fem", ("fit",), ("fem",), footing, ("footing.nc", "footing.vtu"), Run.fem, RunDirectory.hash_fem),
    Stage("report", ("meridian", "deviatoric", "calibration", "fit", "fem"), ("lab",), write_report,
          ("report.md", "report.html"), Run.report, RunDirectory.hash_report),
    Stage("calibrate", (), ("calibrate", "lab", "contact", "sizes", "sample", "loading", "replicates"), calibrate_material,
          ("calibrated.toml", "calibration_search.nc", "calibration.md"), Run.calibrate,
          lambda d: calibration_hash(d.config, d.config.calibrate)),
)}
STAGE_ORDER = tuple(STAGES)
