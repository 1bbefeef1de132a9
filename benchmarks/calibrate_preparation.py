"""Sample preparation to a void ratio: where the density of a prepared sample comes from, and what holding it buys.

Two measurements at the round trip's true parameters (``benchmarks.calibrate_roundtrip``):

1. **The density of the default preparation** (radius expansion at ``compaction_friction_deg``,
   then consolidation to p0 at the material's friction): the void ratio at p0 = 100 kPa against the
   compaction friction and the seed, at N = 500 and 1000, with the expansion's steps.
2. **Holding it**: drained CD curves at 100 and 300 kPa on seeds 1…K, every packing prepared at
   100 kPa either by the default preparation at the true compaction friction or to
   ``--target-void-ratio`` (``[sample] target_void_ratio``, the void-ratio controller of
   ``dem.sample.compact_to_void_ratio``), then consolidated to each p0: per p0 the mean and the
   seed-to-seed standard deviation of the void ratio, peak q/p, E50, ε_v at the peak and peak φ
   (the goals' quantities), the share of their variance a straight line in e explains, the misfit
   between two seeds' curves, and the CPU seconds of a sample and of a path.

``python -m benchmarks.calibrate_preparation [--seeds K] [--workers W] [--target-void-ratio E]``;
``--smoke``: N = 100, two seeds, ε_q = 0.01.
"""
from __future__ import annotations

import time

import numpy as np

from benchmarks.calibrate_roundtrip import GOALS, P0, TRUE, base_material
from benchmarks.calibrate_scatter import one_curve, statistics
from benchmarks.harness import argument_parser, git_commit, machine, write_result
from dem.sample import build_sample, void_ratio
from dem.stages import one_thread
from pipeline import calibrate as cal
from pipeline.execute import run_tasks

#: compaction frictions (deg) of the first measurement: frictionless, the truth's 3°, and up to its φ_μ
FRICTIONS = (0.0, 3.0, 10.0, 26.0)


def default_density(contact, sizes, sample) -> dict:
    """Void ratio at p0 of the default preparation, its steps, its CPU seconds."""
    t0 = time.process_time()
    with one_thread():
        state, info = build_sample(contact, sizes, sample)
    return {"void_ratio": void_ratio(state), "expansion_steps": info["expansion_steps"],
            "consolidation_steps": info["consolidation_steps"], "cpu": time.process_time() - t0}


def main(argv=None) -> int:
    ap = argument_parser(__doc__)
    ap.add_argument("--seeds", type=int, default=6, help="sample seeds of the CD curves (1 … K)")
    ap.add_argument("--density-seeds", type=int, default=3, help="sample seeds of the density measurement")
    ap.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    ap.add_argument("--target-void-ratio", type=float, default=0.87,
                    help="void ratio at 100 kPa (default: the round trip's lab samples, 0.870)")
    args = ap.parse_args(argv)
    if args.smoke:  # one worker process: each costs ~2.5 CPU s to start (imports, kernels from the cache)
        args.workers = args.workers or 1
        sizes_n, limit, eps_a_max, seeds, density_seeds, frictions = (100,), 0.01, 0.008, [1, 2], [1], (3.0,)
        target, tolerance = 1.05, 0.05  # 100 spheres pack no denser than e = 0.95
    else:
        sizes_n, limit, eps_a_max = (500, 1000), 0.08, 0.075
        seeds, density_seeds, frictions = list(range(1, args.seeds + 1)), list(range(1, args.density_seeds + 1)), FRICTIONS
        target, tolerance = args.target_void_ratio, 0.005
    n = sizes_n[-1]
    lowest = min(P0)
    load_before = machine()["load_average"]
    t0 = time.perf_counter()

    density_tasks = {}
    for count in sizes_n:
        base = base_material(count, limit)
        for friction in frictions:
            for seed in density_seeds:
                contact, sample = cal.materials_at(base, dict(TRUE, compaction_friction_deg=friction), lowest, seed,
                                                   count)
                density_tasks[(count, friction, seed)] = (contact, base.sizes, sample)
    densities = {}
    run_tasks(default_density, density_tasks, on_done=densities.__setitem__, workers=args.workers)

    base = base_material(n, limit)
    held = base.replace("sample", target_void_ratio=target, void_ratio_tolerance=tolerance)
    tasks = {}
    for seed in seeds:
        for label, config in (("default", base), ("target", held)):
            for p0 in P0:
                contact, sample = cal.materials_at(config, TRUE, p0, seed, n, preparation_p0=lowest)
                tasks[(label, seed, p0)] = (contact, base.sizes, sample, base.loading, limit)
    curves = {}
    run_tasks(one_curve, tasks, on_done=curves.__setitem__, workers=args.workers)
    seconds = time.perf_counter() - t0

    record = {"benchmark": "calibrate_preparation", "smoke": args.smoke, "commit": git_commit(),
              "machine": machine(), "load_average_before": load_before, "true": TRUE, "p0": list(P0),
              "preparation_p0": lowest, "target_void_ratio": target, "void_ratio_tolerance": tolerance,
              "inertial_number": base.loading.inertial_number, "strain_limit": limit, "eps_a_max": eps_a_max,
              "goals": {k: {"tolerance": t, "relative": r} for k, (t, r) in GOALS.items()}, "seconds": seconds,
              "density": [{"n_particles": c, "compaction_friction_deg": f, "seed": s, **v}
                          for (c, f, s), v in sorted(densities.items())],
              "n_particles": n, "seeds": seeds, "preparations": {}, "cpu_seconds": {}}
    for label in ("default", "target"):
        record["preparations"][label] = {
            f"{p0 * 1e-3:g}kPa": statistics([curves[(label, s, p0)] for s in seeds], p0, eps_a_max, 24) for p0 in P0}
        record["cpu_seconds"][label] = {
            "sample": float(np.mean([v["sample_cpu"] for k, v in curves.items() if k[0] == label])),
            "path": float(np.mean([v["path_cpu"] for k, v in curves.items() if k[0] == label]))}
    write_result(args, "calibrate_preparation.json", record)
    print(f"{seconds / 60:.1f} min (load {load_before[0]:.1f} before, {machine()['load_average'][0]:.1f} after)")
    for row in record["density"]:
        print(f"N = {row['n_particles']:>5}, compaction friction {row['compaction_friction_deg']:>4g}°, seed "
              f"{row['seed']}: e = {row['void_ratio']:.4f} ({row['expansion_steps']} expansion steps, "
              f"{row['cpu']:.1f} CPU s)")
    for label, levels in record["preparations"].items():
        cpu = record["cpu_seconds"][label]
        for level, st in levels.items():
            print(f"{label:>7} {level:>7}: e = {st['void_ratio']['mean']:.4f} ± {st['void_ratio']['std']:.4f}; "
                  + "; ".join(f"{k} {st[k]['mean']:.4g} ± {st[k]['std']:.3g} (R² {st[k]['r2_void_ratio']})"
                              for k in GOALS) + f"; pairwise misfit {st['pairwise_misfit']:.3g}")
        print(f"{label:>7}: CPU s per sample {cpu['sample']:.1f}, per path {cpu['path']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
