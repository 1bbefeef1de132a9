"""Round trip of ``pipeline calibrate``: curves made by the tool, calibrated back.

Lab curves: drained CD at 100 and 300 kPa made by the tool with contact parameters other than
Chende's, the mean curve of ``--lab-seeds`` samples on other sample seeds than the calibration's
(11, 12, …; a laboratory specimen has no sample-to-sample scatter of a 1000-sphere packing, the
mean of several comes closer), one packing per seed prepared at 100 kPa to the void ratio
``--void-ratio`` (``[sample] target_void_ratio``, as a lab prepares its specimens to a density)
and consolidated to each p0; the file's ``[lab] void_ratio`` says so. The calibration then runs
at N = 1000 on ``--seeds`` seeds per evaluation (1, 2, …), its samples prepared to that void ratio
too, the four contact parameters free, and must reproduce them: peak q/p within 2 %, E50 within
10 %, ε_v at the peak within 0.3 % absolute, the peak friction angle within 1°, in 20 minutes or
less on this machine.
Printed and written to JSON beside: the recovered parameters against the true ones with their
posterior spread, the wall time, the CPU time and the machine load, the unseen-seed check (the
calibrated set re-simulated on seeds the search never used, ``noise_groups``: its reproduction
against the goals, ``reproduction_on_other_seeds``, and its misfit against the lab curves,
``unseen_seed_check``), and the true parameters' own reproduction on the calibration's seeds
(how far the seed-to-seed scatter alone puts the curves apart).

Both the lab curves and the calibration load at the inertial number 3e-3 of ``--fidelity quick``
(the round trip compares the tool with itself, so the rate only has to be the same on both sides).

``python -m benchmarks.calibrate_roundtrip [--seeds K] [--lab-seeds L] [--workers W] [--work DIR]
[--out DIR]`` (the goal, ``calibrate_roundtrip.json``); ``--smoke``: N = 100, two free
parameters, six evaluations of one seed, one worker process.
"""
from __future__ import annotations

import dataclasses
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.harness import argument_parser, git_commit, machine, write_result
from pipeline import calibrate as cal
from pipeline import calibration_search as cs
from pipeline.calibration_settings import CalibrateSettings, PARAMETERS
from pipeline import config as cfg

#: contact parameters of the synthetic sand (Chende: 800 MPa, 0.1, 22°, 0.6, compaction 5°)
TRUE = {"young": 1.2e9, "stiffness_ratio": 0.25, "friction_deg": 26.0, "rolling_beta": 0.3,
        "compaction_friction_deg": 3.0}
P0 = (100e3, 300e3)
LAB_SEED = 11  #: the first of the lab's seeds
#: the goals of the issue: (summary key, tolerance, relative?)
GOALS = {"peak_q_over_p": (0.02, True), "E50": (0.10, True), "eps_v_at_peak": (0.003, False),
         "peak_friction_deg": (1.0, False)}
GOAL_MINUTES = 20.0


def base_material(n: int, limit: float) -> cfg.RunConfig:
    config = cfg.load("chende")
    config = config.replace("loading", inertial_number=3e-3, strain_rate=None, max_shear_strain_meridian=limit)
    return config.replace("sample", n_particles=n)


def deviations(summaries: dict) -> dict:
    """Per curve and quantity: calibrated − lab (relative where the goal is relative) and whether
    it is within its goal."""
    out = {}
    for curve, s in summaries.items():
        out[curve] = {}
        for key, (tol, relative) in GOALS.items():
            lab, sim = s["lab"][key], s["calibrated"][key]
            dev = (sim - lab) / lab if relative else sim - lab
            out[curve][key] = {"lab": lab, "calibrated": sim, "deviation": dev, "goal": tol,
                               "met": bool(abs(dev) <= tol)}
    return out


def cpu_seconds() -> float:
    """CPU seconds of this process and of its finished children (the worker pools) so far."""
    return sum(resource.getrusage(who).ru_utime + resource.getrusage(who).ru_stime
               for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))


def summaries_of(lab_set, runs_per_seed, lab_summaries) -> dict:
    """Per curve: the lab's summary and that of the mean curve of ``runs_per_seed``."""
    out = {}
    for j, t in enumerate(lab_set.targets):
        name = cal._curve_name(t.p0)
        out[name] = {"lab": lab_summaries[name]["lab"],
                     "calibrated": cal.curve_summary(t.p0, **cal.mean_curve([r[j] for r in runs_per_seed],
                                                                            float(lab_set.raw[j]["eps_a"].max())))}
    return out


def unseen_seed_check(search_file: Path) -> list[dict]:
    """The calibrated set re-simulated on seeds the search never used (``noise-group-g`` rows of
    ``calibration_search.nc``): per group its first seed, its misfit against the lab curves, per
    curve, its samples' mean void ratio and why it failed ('' when it did not)."""
    import xarray as xr

    with xr.open_dataset(search_file) as ds:
        rows = np.flatnonzero([str(r).startswith("noise-group-") for r in ds["role"].values])
        return [{"role": str(ds["role"].values[k]), "first_seed": int(ds["sample_seed"].values[k]),
                 "misfit": float(ds["misfit"].values[k]), "curve_misfit": ds["curve_misfit"].values[k].tolist(),
                 "void_ratio": float(ds["sim_void_ratio"].values[k]), "failed": str(ds["failed"].values[k])}
                for k in rows]


def main(argv=None) -> int:
    ap = argument_parser(__doc__)
    ap.add_argument("--work", default=None, help="scratch folder of the lab curves and the run (default: a new "
                    "temporary folder); its run is started afresh")
    ap.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    ap.add_argument("--reuse", action="store_true", help="keep the DEM paths stored in --work by an earlier run "
                    "(the search and the figures are recomputed; the time is then not a calibration's)")
    ap.add_argument("--seeds", type=int, default=4, help="sample seeds per evaluation")
    ap.add_argument("--lab-seeds", type=int, default=8, help="sample seeds averaged into the lab curves")
    ap.add_argument("--batch", type=int, default=6, help="evaluations per refinement")
    ap.add_argument("--design", type=int, default=16, help="designed evaluations (scrambled Sobol)")
    ap.add_argument("--void-ratio", type=float, default=0.87, help="void ratio of the lab specimens at 100 kPa "
                    "(default: the mean of the lab samples the default preparation made at the true compaction "
                    "friction of 3°)")
    args = ap.parse_args(argv)
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="calibrate_roundtrip_"))
    for scratch in ("run", "truth") if not args.reuse else ():  # a timed calibration reuses nothing
        shutil.rmtree(work / scratch, ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    if args.smoke:  # the smallest case: one seed each; one worker process (each costs ~2.5 CPU s to start)
        n, limit, seeds, lab_seeds = 100, 0.03, 1, 1
        args.workers = args.workers or 1
        settings = CalibrateSettings(fixed=("young", "stiffness_ratio", "compaction_friction_deg"),
                                     friction_deg=(20.0, 35.0), design_points=4, iterations=0, batch=1,
                                     noise_groups=1, grid_points=6, seeds=seeds)
        void_ratio, tolerance = 1.0, 0.05  # 100 spheres pack no denser than e = 0.95
    else:
        n, limit, seeds, lab_seeds = 1000, 0.08, args.seeds, args.lab_seeds
        settings = CalibrateSettings(design_points=args.design, iterations=2, batch=args.batch, noise_groups=1, grid_points=24,
                                     seeds=seeds)
        void_ratio, tolerance = args.void_ratio, 0.005
    base = base_material(n, limit).replace("sample", target_void_ratio=void_ratio, void_ratio_tolerance=tolerance)
    preparation = min(P0)
    t0 = time.perf_counter()
    csvs, lab_void_ratio = cal.simulate_lab_curves(base, TRUE, P0, work, seeds=range(LAB_SEED, LAB_SEED + lab_seeds),
                                                   n_particles=n, limit=limit, workers=args.workers,
                                                   preparation_p0=preparation)
    lab_seconds = time.perf_counter() - t0
    if args.smoke:  # the fixed parameters are the truth's: the smoke run calibrates friction and rolling only
        base = base.replace("contact", **{k: TRUE[k] for k in ("young", "stiffness_ratio")})
    # unused with the void ratio held, but the truth's, so that no table shows another value
    base = base.replace("sample", compaction_friction_deg=TRUE["compaction_friction_deg"])
    lab = cfg.LabData(cd_curves=tuple(cfg.LabCurve(p0=p0, file=c.name) for p0, c in zip(P0, csvs)),
                      void_ratio=void_ratio)
    material = work / "synthetic.toml"
    # the material file as a user has it: the lab's void ratio in [lab], the sample's own preparation
    base = base.replace("sample", target_void_ratio=None)
    material.write_text(cfg.dump(dataclasses.replace(base, lab=lab)))
    config = cfg.load(str(material))
    load_before = os.getloadavg()
    t1, cpu0 = time.perf_counter(), cpu_seconds()
    result = cal.calibrate(config, work / "run", settings=settings, workers=args.workers, force=True,
                           log=lambda text: print(text, flush=True))
    seconds, cpu = time.perf_counter() - t1, cpu_seconds() - cpu0
    load_after = os.getloadavg()
    # the truth on the calibration's seeds: the reproduction seed-to-seed scatter alone allows
    held, held_settings = cal.prepared_at_lab_void_ratio(config, settings)
    lab_set = cal.read_lab(held, held_settings)
    box = cs.ParameterBox.from_settings(held_settings)
    calibration_seeds = tuple(config.sample.seed + k for k in range(seeds))
    evaluator = cal.Evaluator(held, cal.RunStore(work / "truth"), lab_set, box, cal.strain_limit(lab_set), n,
                              workers=args.workers, seeds=calibration_seeds, preparation_p0=preparation)
    truth_runs = evaluator.paths([(TRUE, s) for s in calibration_seeds])
    truth_features = np.mean([evaluator.features(r) for r in truth_runs], axis=0)
    truth_summaries = summaries_of(lab_set, truth_runs, result.summaries)
    other = {name: {"lab": s["lab"], "calibrated": s["other_seeds"][0]} for name, s in result.summaries.items()
             if s.get("other_seeds")}
    post = result.posterior
    unseen = unseen_seed_check(work / "run" / cal.SEARCH_FILE)
    record = {
        "benchmark": "calibrate_roundtrip", "smoke": args.smoke, "commit": git_commit(), "machine": machine(), "n_particles": n, "p0": list(P0),
        "lab_seeds": list(range(LAB_SEED, LAB_SEED + lab_seeds)), "calibration_seeds": list(calibration_seeds),
        "lab_void_ratio": lab_void_ratio, "target_void_ratio": void_ratio, "void_ratio_tolerance": tolerance,
        "preparation_p0": preparation, "strain_limit_lab": limit,
        "inertial_number": base.loading.inertial_number, "settings": dataclasses.asdict(settings),
        "true": TRUE, "calibrated": result.params,
        "posterior": {k: {"mean": post.mean[k], "std": post.std[k], "q05": post.q05[k], "q95": post.q95[k]}
                      for k in post.names},
        "correlated_pairs": post.correlated_pairs(),
        "misfit": result.misfit, "curve_misfit": list(result.curve_misfit),
        "replicate_misfit": result.replicate_misfit,
        "truth_misfit_on_calibration_seed": float(lab_set.problem.misfit(truth_features)),
        "evaluations": result.evaluations, "paths_run": result.tasks_run, "seconds": seconds, "lab_seconds": lab_seconds,
        "cpu_seconds": cpu, "idle_minutes_estimate": cpu / os.cpu_count() / 60,
        "goal_minutes": GOAL_MINUTES, "time_met": seconds <= 60 * GOAL_MINUTES,
        "load_average_before": load_before, "load_average_after": load_after, "cpu_count": os.cpu_count(),
        "workers": args.workers, "reproduction": deviations(result.summaries),
        "truth_reproduction_on_calibration_seed": deviations(truth_summaries),
        "reproduction_on_other_seeds": deviations(other) if other else None,
        "unseen_seed_check": unseen,
        "calibrated_per_seed": {name: s["calibrated_per_seed"] for name, s in result.summaries.items()},
    }
    record["goals_met"] = all(v["met"] for c in record["reproduction"].values() for v in c.values())
    record["goals_met_on_other_seeds"] = (all(v["met"] for c in record["reproduction_on_other_seeds"].values()
                                              for v in c.values()) if other else None)
    write_result(args, "calibrate_roundtrip.json", record)
    print(f"calibration: {result.evaluations} evaluations of N = {n}, {seeds} seeds each, in {seconds / 60:.1f} min "
          f"(goal {GOAL_MINUTES:g} min; load average {load_before[0]:.1f} before, {load_after[0]:.1f} after, "
          f"{os.cpu_count()} cores; {cpu / 60:.1f} CPU min, {cpu / os.cpu_count() / 60:.1f} min on idle cores)")
    print(f"{'parameter':<26}{'true':>12}{'calibrated':>13}{'posterior mean ± std':>28}")
    for k in PARAMETERS:
        spread = f"{post.mean[k]:.4g} ± {post.std[k]:.2g}" if k in post.names else "fixed"
        print(f"{k:<26}{TRUE[k]:>12.4g}{result.params[k]:>13.4g}{spread:>28}")
    for label, rep in (("calibrated", record["reproduction"]),
                       ("calibrated on other seeds", record["reproduction_on_other_seeds"] or {}),
                       ("truth on the calibration seeds", record["truth_reproduction_on_calibration_seed"])):
        print(f"reproduction by the {label}:")
        for curve, values in rep.items():
            print("  " + curve + ": " + ", ".join(
                f"{k} {v['deviation']:+.3g} ({'met' if v['met'] else 'NOT met'}, goal {v['goal']:g})"
                for k, v in values.items()))
    print(f"misfit {result.misfit:.4g}; the truth on the calibration seed {record['truth_misfit_on_calibration_seed']:.4g}; "
          f"seed-to-seed {result.replicate_misfit}")
    for check in unseen:
        print(f"unseen seeds from {check['first_seed']}: misfit against the lab {check['misfit']:.4g}, void ratio "
              f"{check['void_ratio']:.4f}" + (f"; FAILED: {check['failed']}" if check["failed"] else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
