"""What limits a calibration at N = 1000: the scatter of one parameter set's CD curves over sample seeds.

At the true parameters of ``benchmarks.calibrate_roundtrip``, drained CD curves at 100 and 300 kPa
are run on several sample seeds, the samples prepared two ways:

* ``per_p0``: each confining stress expands and consolidates its own sample (radius expansion
  stops at that p0), as the calibration did;
* ``shared``: the packing of every p0 is expanded at the lowest p0 and consolidated from there
  to its own (``[sample] preparation_p0``: one density for all p0, as a lab series prepares its
  specimens alike).

Printed and written to ``calibrate_scatter.json``: per p0 and preparation, the mean and the
seed-to-seed standard deviation of the void ratio after consolidation, the peak q/p, E50, ε_v at
the peak and the peak friction angle (the goals' quantities), how much of each quantity's scatter
the void ratio explains (R² of a straight line over the seeds), the mean whole-curve misfit
between two seeds (the calibration's misfit, each seed's curves taken in turn as the lab), and
the CPU seconds of a sample and of a path.

``python -m benchmarks.calibrate_scatter [--seeds K] [--workers W]``; ``--smoke``: N = 100, two
seeds, ε_q = 0.01.
"""
from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np

from benchmarks.calibrate_roundtrip import GOALS, P0, TRUE, base_material
from benchmarks.harness import argument_parser, git_commit, machine, write_result
from pipeline import calibrate as cal
from pipeline import calibration_search as cs
from pipeline.execute import run_tasks

QUANTITIES = tuple(GOALS)


def one_curve(contact, sizes, sample, loading, limit: float) -> dict:
    """A CD curve at ``sample.p0`` (packing expanded at ``sample.preparation_p0``), with CPU times."""
    t0 = time.process_time()
    sample_ds = cal.sample_stage(contact, sizes, sample)
    t1 = time.process_time()
    ds = cal.path_stage(sample_ds, cal.CD, contact, loading, limit)
    t2 = time.process_time()
    return {"void_ratio": float(sample_ds["void_ratio"]), "sample_cpu": t1 - t0, "path_cpu": t2 - t1,
            **{k: v.tolist() for k, v in cal.path_curve(ds).items()}}


def pairwise_misfit(curves: list[dict], p0: float, grid_points: int, eps_a_max: float) -> float:
    """Mean whole-curve misfit (one curve, q and ε_v on the √ε_a grid) between two seeds' curves,
    each in turn the lab."""
    values = []
    for a, b in itertools.permutations(range(len(curves)), 2):
        lab = curves[a]
        eps_a = np.asarray(lab["eps_a"])
        keep = eps_a <= eps_a_max
        target = cs.lab_target(p0, eps_a[keep], np.asarray(lab["q"])[keep], np.asarray(lab["eps_v"])[keep],
                               grid_points)
        f = cs.curve_features(target, curves[b]["eps_a"], curves[b]["q"], curves[b]["eps_v"])
        values.append(float(cs.curve_misfits(f, cs.lab_features(target), 1)[0]))
    return float(np.mean(values))


def statistics(curves: list[dict], p0: float, eps_a_max: float, grid_points: int) -> dict:
    summaries = [cal.curve_summary(p0, c["eps_a"], c["q"], c["eps_v"], eps_a_max=eps_a_max) for c in curves]
    e = np.array([c["void_ratio"] for c in curves])
    out = {"void_ratio": {"mean": float(e.mean()), "std": float(e.std(ddof=1)), "values": e.tolist()}}
    for key in QUANTITIES:
        x = np.array([s[key] for s in summaries])
        r2 = float(np.corrcoef(e, x)[0, 1] ** 2) if len(x) > 2 and e.std() > 0 and x.std() > 0 else None
        out[key] = {"mean": float(x.mean()), "std": float(x.std(ddof=1)), "values": x.tolist(),
                    "r2_void_ratio": r2}
    out["pairwise_misfit"] = pairwise_misfit(curves, p0, grid_points, eps_a_max)
    return out


def main(argv=None) -> int:
    ap = argument_parser(__doc__)
    ap.add_argument("--seeds", type=int, default=8, help="sample seeds (1 … K)")
    ap.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    args = ap.parse_args(argv)
    if args.smoke:  # one worker process: each costs ~2.5 CPU s to start (imports, kernels from the cache)
        args.workers = args.workers or 1
        n, limit, eps_a_max, seeds = 100, 0.01, 0.008, [1, 2]
    else:
        n, limit, eps_a_max, seeds = 1000, 0.08, 0.075, list(range(1, args.seeds + 1))
    base = base_material(n, limit)
    lowest = min(P0)
    tasks = {}
    for seed in seeds:
        for p0 in P0:
            contact, sample = cal.materials_at(base, TRUE, p0, seed, n)
            tasks[(seed, "per_p0", p0)] = (contact, base.sizes, sample, base.loading, limit)
            if p0 != lowest:
                shared = cal.materials_at(base, TRUE, p0, seed, n, preparation_p0=lowest)[1]
                tasks[(seed, "shared", p0)] = (contact, base.sizes, shared, base.loading, limit)
    done = {}
    t0 = time.perf_counter()
    load_before = machine()["load_average"]
    run_tasks(one_curve, tasks, on_done=done.__setitem__, workers=args.workers)
    seconds = time.perf_counter() - t0
    for seed in seeds:  # the lowest p0 prepares at its own stress either way: the same sample
        done[(seed, "shared", lowest)] = done[(seed, "per_p0", lowest)]
    record = {"benchmark": "calibrate_scatter", "smoke": args.smoke, "commit": git_commit(), "machine": machine(),
              "load_average_before": load_before, "n_particles": n, "p0": list(P0), "seeds": seeds, "true": TRUE,
              "strain_limit": limit, "eps_a_max": eps_a_max, "inertial_number": base.loading.inertial_number,
              "goals": {k: {"tolerance": t, "relative": r} for k, (t, r) in GOALS.items()},
              "seconds": seconds, "preparations": {}}
    for prep in ("per_p0", "shared"):
        record["preparations"][prep] = {
            f"{p0 * 1e-3:g}kPa": statistics([done[(s, prep, p0)] for s in seeds], p0, eps_a_max, 24) for p0 in P0}
    samples = [v["sample_cpu"] for k, v in done.items() if k[1] == "per_p0"]
    paths = [v["path_cpu"] for k, v in done.items() if k[1] == "per_p0"]
    record["cpu_seconds"] = {"sample": float(np.mean(samples)), "path": float(np.mean(paths)),
                             "shared_sample": float(np.mean([v["sample_cpu"] for k, v in done.items()
                                                             if k[1] == "shared" and k[2] != lowest]))}
    write_result(args, "calibrate_scatter.json", record)
    print(f"N = {n}, seeds {seeds}, {seconds / 60:.1f} min (load {load_before[0]:.1f} before); CPU s per sample "
          f"{record['cpu_seconds']['sample']:.1f}, per path {record['cpu_seconds']['path']:.1f}")
    for prep, levels in record["preparations"].items():
        for level, st in levels.items():
            print(f"{prep:>7} {level:>7}: e = {st['void_ratio']['mean']:.4f} ± {st['void_ratio']['std']:.4f}; "
                  + "; ".join(f"{k} {st[k]['mean']:.4g} ± {st[k]['std']:.3g} (R² {st[k]['r2_void_ratio']})"
                              for k in QUANTITIES) + f"; pairwise misfit {st['pairwise_misfit']:.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
