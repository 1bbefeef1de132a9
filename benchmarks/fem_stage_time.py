"""The fem stage as `pipeline fem` runs it: wall time on the pipeline's worker processes, CPU per task.

A Chende-like criteria.json (the VE of benchmarks.fem_criteria_footing chosen, MC and DP matched
to it in compression, ψ_DEM = 4.77°, E = 77.7 MPa, ν = 0.25), the default footing
(``FootingSettings()``: level 2, rough, self-weight, Davis, the ψ sensitivity), analysed by
:func:`fem.stage.footing` with its tasks on ``--workers`` processes (:func:`pipeline.execute.run_tasks`,
the pipeline's own). Each configuration of ``--sensitivity-levels`` (the ψ-sensitivity runs' mesh
level; "main" = the main runs' level) runs ``--repeat`` times, the configurations alternating,
so that they meet the same load. Reports the stage's wall seconds, the CPU seconds of every
task (measured in its worker) and the capacities, and writes fem_stage_time.json.

    python -m benchmarks.fem_stage_time [--workers 2] [--sensitivity-levels main,0] [--repeat 1] [--smoke]

``--workers 0`` runs the tasks one after the other in this process.

Goal (issue 13): ``pipeline fem`` (the chosen criterion plus MC and DP) ≤ 15 s of wall time on 2 cores.
"""
from __future__ import annotations

from benchmarks.blas_one_thread import BLAS_THREADS
import os
import time

import numpy as np

from benchmarks.fem_criteria_footing import CRITERIA
from benchmarks.harness import argument_parser, write_result
from fem import stage
from fem.settings import FootingSettings

GOAL_WALL_SECONDS = 15.0
CRITERIA_JSON = {"chosen": "VE", **CRITERIA["VE"].to_dict(), "elastic": {"E": 77.7e6, "nu": 0.25},
                 "dilatancy": {"psi_deg": 4.77}}


def timed_task(task):
    """:func:`fem.stage._footing_task` with its CPU seconds (of the process that ran it) attached."""
    start = time.process_time()
    name, kind, result = stage._footing_task(task)
    result.cpu_seconds = time.process_time() - start
    return name, kind, result


def run_stage(settings: FootingSettings, workers: int):
    """(dataset, wall seconds, [(name, kind, CPU s)]) of one stage on ``workers`` processes."""
    from pipeline.execute import run_tasks

    cpu = []

    def in_processes(fn, items):
        if workers < 1:  # in this process (the smoke run)
            results = [timed_task(item) for item in items]
        else:
            out = {}
            run_tasks(timed_task, {k: (item,) for k, item in enumerate(items)}, on_done=out.__setitem__,
                      workers=workers)
            results = [out[k] for k in range(len(items))]
        cpu.extend((str(name), kind, r.cpu_seconds) for name, kind, r in results)
        return results

    start = time.perf_counter()
    ds, _ = stage.footing(settings, CRITERIA_JSON, map_tasks=in_processes)
    return ds, time.perf_counter() - start, cpu


def main(argv=None):
    parser = argument_parser(__doc__)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sensitivity-levels", default="main,0")
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args(argv)
    base = {}
    if args.smoke:
        base = dict(mesh_level=0, max_settlement=0.001, compare=(), dilatancy_sensitivity=(0.0,))
        args.sensitivity_levels, args.repeat, args.workers = "main", 1, 0
    rows = []
    for _ in range(args.repeat):
        for level in args.sensitivity_levels.split(","):
            settings = FootingSettings(**base, sensitivity_mesh_level=None if level == "main" else int(level))
            load = os.getloadavg()[0]
            ds, wall, cpu = run_stage(settings, args.workers)
            row = {"sensitivity_mesh_level": ds.attrs["sensitivity_mesh_level"], "mesh_level": ds.attrs["mesh_level"],
                   "wall_seconds": wall, "load_average": load, "cpu_seconds": sum(c for *_, c in cpu),
                   "tasks": [{"name": n, "kind": k, "cpu_seconds": c} for n, k, c in cpu],
                   "bearing_capacity": dict(zip(map(str, ds.criterion.values), map(float, ds.bearing_capacity.values))),
                   "equivalent_capacity": dict(zip(map(str, ds.criterion.values),
                                                   map(float, ds.equivalent_capacity.values))),
                   "goal_met": wall <= GOAL_WALL_SECONDS}
            if "dilatancy_case" in ds.dims:
                row["sensitivity"] = {str(c): float(q) for c, q in zip(ds.dilatancy_case.values,
                                                                      ds.sensitivity_capacity.values)}
            rows.append(row)
            tasks = ", ".join(f"{n}/{k} {c:.1f}" for n, k, c in cpu)
            print(f"sensitivity level {row['sensitivity_mesh_level']}: wall {wall:.1f} s (load {load:.1f}), "
                  f"CPU {row['cpu_seconds']:.1f} s [{tasks}]", flush=True)
            if "sensitivity" in row:
                print("   ψ sensitivity kPa: " + ", ".join(f"{c} {q / 1e3:.1f}" for c, q in row["sensitivity"].items()))
    out = {"benchmark": "fem_stage_time", "workers": args.workers, "goal_wall_seconds": GOAL_WALL_SECONDS,
           "criteria": CRITERIA_JSON, "blas_threads": BLAS_THREADS,
           "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "note": "shared machine; load_average is the 1-minute load when each stage started", "rows": rows,
           "wall_seconds_median": float(np.median([r["wall_seconds"] for r in rows]))}
    write_result(args, "fem_stage_time.json", out)


if __name__ == "__main__":
    main()
