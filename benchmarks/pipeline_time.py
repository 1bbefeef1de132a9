"""Wall time of the whole chain as a user runs it: ``pipeline all`` in a fresh run directory.

Run: ``python -m benchmarks.pipeline_time [--material chende] [--fidelity quick,default]
[--workers 2] [--stage all] [--seeds 1] [--out DIR] [--smoke]``. Prints a table and writes
``pipeline_time.json`` (``pipeline_time_<stage>_seeds.json`` for another stage or K: ``--stage
fit --seeds 1,3`` gives the cost of averaging samples, and of adding samples to a run).

For each fidelity the first K runs twice, each time in a new run directory, through the
installed entry point (``python -m pipeline.cli``) as a subprocess: first with an empty Numba
cache (``NUMBA_CACHE_DIR`` set to a new folder: the first run after a fresh install compiles every
kernel it uses; the README's first command adds the venv and the install to that), then again
with that cache now warm. Every further K runs warm in a new directory and in the first K's one.
The stage times come from ``pipeline.log`` (one-second time stamps: each line's interval is
counted to its stage), the totals from the wall clock. The load average before each run is part
of its figure: the machine is shared.

``--breakdown`` (``pipeline_time_breakdown.json``) says where one warm run's CPU time goes, the
figure that a shared machine does not distort as it does wall time. It runs the command as above
(its CPU time: the process and its workers), then the same command in this process with the
workers' tasks run here one after another, each part timed in CPU seconds: DEM samples and paths,
FEM analyses, the fit, the report, netCDF reads and writes; the rest is hashing, logging and the
assembly of datasets. A worker's start-up (a fresh interpreter importing what a spawned worker
imports, and the first path's kernels loaded from Numba's cache) is measured in a subprocess.
``--baseline-tree DIR`` also times the command with the package of another checkout (``DIR``
first on ``PYTHONPATH``), alternating with this one, ``--repeats`` times each.
"""
from __future__ import annotations

import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from datetime import datetime
from pathlib import Path

from benchmarks.harness import argument_parser, git_commit, machine, smoke_material, write_result

_LINE = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d) (\w+):")


def stage_seconds(log: str, started: float, ended: float) -> dict[str, float]:
    """Seconds per stage from the log's time stamps: the time from one line (or the start) to
    the next goes to the stage of the later line; the tail after the last line to the last stage."""
    totals: dict[str, float] = defaultdict(float)
    previous, stage = started, None
    for line in log.splitlines():
        m = _LINE.match(line)
        if not m:
            continue
        t = datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S").timestamp()
        stage = m.group(2)
        totals[stage] += max(0.0, t - previous)
        previous = max(previous, t)
    if stage is not None:
        totals[stage] += max(0.0, ended - previous)
    return {k: round(v, 1) for k, v in totals.items()}


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_once(material: str, fidelity: str | None, workers: int, cache: Path | None, out: Path,
             stage: str = "all", seeds: int = 1, tree: Path | None = None) -> dict:
    """One command in run directory ``out`` (new or not) with Numba's cache in ``cache``."""
    command = [sys.executable, "-m", "pipeline.cli", stage, "--material", material, "--out", str(out),
               "--workers", str(workers), "--seeds", str(seeds), "--quiet"]
    if fidelity:
        command += ["--fidelity", fidelity]
    env = dict(os.environ, **({"NUMBA_CACHE_DIR": str(cache)} if cache else {}))
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree), *filter(None, [env.get("PYTHONPATH")])])
    log = out / "pipeline.log"
    before = log.read_text() if log.exists() else ""
    load = machine()["load_average"]
    cpu0, started = _children_cpu(), time.time()
    # another tree runs from its own folder: `python -m` puts the working directory first on sys.path
    proc = subprocess.run(command, env=env, capture_output=True, text=True, cwd=tree)
    ended, cpu = time.time(), _children_cpu() - cpu0
    if proc.returncode != 0:
        raise SystemExit(f"pipeline {stage} failed (status {proc.returncode}): {proc.stderr.strip()[-500:]}")
    return {"seconds": round(ended - started, 1), "cpu_seconds": round(cpu, 1), "load_average_before": load,
            "stages": stage_seconds(log.read_text()[len(before):], started, ended)}


#: the parts of :func:`replay_parts`: (label, module attribute wrapped in the replay)
PARTS = (("DEM: samples (this process)", "pipeline.stages:sample_stage"),
         ("fit", "pipeline.stages:fit_stage"),
         ("report: figures and pages", "pipeline.stages:write_report"),
         ("netCDF writes", "pipeline.store:RunStore.put_dataset"),
         ("netCDF reads", "pipeline.store:RunStore.get_dataset"))
#: task function name -> label of its CPU time
TASKS = {"path_task": "DEM: paths (workers)", "sample_task": "DEM: samples (workers)",
         "_footing_task": "FEM: analyses (workers)"}


def replay_parts(material: str, fidelity: str | None, out: Path) -> dict:
    """CPU seconds of each part of ``pipeline all`` run in this process, the workers' tasks
    included (run here one after another): label -> seconds, with ``total``."""
    import importlib

    from pipeline import cli, stages

    spent = defaultdict(float)
    saved = []

    def timed(label, fn):
        def wrapper(*args, **kwargs):
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[label] += time.process_time() - t0
        return wrapper

    def here(fn, tasks, *, on_done, **_):
        label = TASKS[fn.__name__]
        for key, args in tasks.items():
            t0 = time.process_time()
            result = fn(*args)
            spent[label] += time.process_time() - t0
            on_done(key, result)

    for label, where in PARTS:
        module, attr = where.split(":")
        owner = importlib.import_module(module)
        if "." in attr:
            owner, attr = getattr(owner, attr.split(".")[0]), attr.split(".")[1]
        saved.append((owner, attr, getattr(owner, attr)))
        setattr(owner, attr, timed(label, getattr(owner, attr)))
    saved.append((stages, "run_tasks", stages.run_tasks))
    stages.run_tasks = here
    command = ["all", "--material", material, "--out", str(out), "--quiet"] + (["--fidelity", fidelity] if fidelity else [])
    t0 = time.process_time()
    try:
        status = cli.main(command)
    finally:
        total = time.process_time() - t0
        for owner, attr, original in reversed(saved):
            setattr(owner, attr, original)
    if status != 0:
        raise SystemExit(f"pipeline all (in this process) failed with status {status}")
    # a part called inside another (a read inside the report) is counted once, in the inner part
    parts = {label: round(seconds, 2) for label, seconds in spent.items()}
    return {"parts": parts, "total": round(total, 2)}


_WORKER_START = """
import json, sys, time
t0 = time.process_time()
import pipeline.cli  # what a spawned worker imports first: the main module of `python -m pipeline.cli`
from pipeline.stages import path_task
imported = time.process_time() - t0
import xarray as xr
from pipeline import config as cfg, fidelity as fid
from dem.params import MERIDIAN_PATHS
run = cfg.load(sys.argv[1])
run = fid.apply(run, sys.argv[3]) if sys.argv[3] else run
sample = xr.load_dataset(sys.argv[2])
before_first = time.process_time()  # the interpreter's start, the imports, the inputs
times = []
for _ in range(2):
    t0 = time.process_time()
    path_task(sample, MERIDIAN_PATHS["CD"], run.contact, run.loading, run.loading.max_shear_strain_meridian, None)
    times.append(time.process_time() - t0)
print(json.dumps({"import_cpu_s": imported, "before_first_path_cpu_s": before_first,
                  "first_path_cpu_s": times[0], "second_path_cpu_s": times[1]}))
"""


def worker_start(material: str, fidelity: str | None, sample: Path, cache: Path | None) -> dict:
    """CPU seconds of a worker's start-up, measured in a fresh interpreter."""
    env = dict(os.environ, **({"NUMBA_CACHE_DIR": str(cache)} if cache else {}))
    cpu0 = _children_cpu()
    proc = subprocess.run([sys.executable, "-c", _WORKER_START, material, str(sample), fidelity or ""],
                          env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"worker start-up probe failed: {proc.stderr.strip()[-500:]}")
    d = json.loads(proc.stdout.strip().splitlines()[-1])
    d["kernel_load_cpu_s"] = d["first_path_cpu_s"] - d["second_path_cpu_s"]
    # what a worker spends before its first task's own work: start, imports, kernels from the cache
    d["start_up_cpu_s"] = d["before_first_path_cpu_s"] + d["kernel_load_cpu_s"]
    d["process_cpu_s"] = _children_cpu() - cpu0
    return {k: round(v, 2) for k, v in d.items()}


def breakdown(args, tmp: Path) -> dict:
    fidelity = None if args.smoke else args.fidelity.split(",")[0]
    material = smoke_material(tmp) if args.smoke else args.material
    cache = None if args.smoke else tmp / "numba-cache"
    runs = []
    trees = [("current", None)] + ([("baseline", Path(args.baseline_tree).resolve())] if args.baseline_tree else [])
    if not args.smoke:  # fill the cache (Numba keys it by source file: each tree its own): the runs below are warm
        for label, tree in trees:
            run_once(material, fidelity, args.workers, cache, tmp / f"fill-cache-{label}", tree=tree)
    for repeat in range(args.repeats):
        for label, tree in trees:
            row = {"tree": label, "repeat": repeat,
                   **run_once(material, fidelity, args.workers, cache, tmp / f"{label}-{repeat}", tree=tree)}
            print(f"{label} run {repeat}: {row['seconds']:.1f} s wall, {row['cpu_seconds']:.1f} s CPU "
                  f"(load {row['load_average_before'][0]:.1f})")
            runs.append(row)
    if cache is not None:
        os.environ["NUMBA_CACHE_DIR"] = str(cache)
    replay = replay_parts(material, fidelity, tmp / "replay")
    start = worker_start(material, fidelity, tmp / "replay" / "sample.nc", cache)
    for label, seconds in sorted(replay["parts"].items(), key=lambda kv: -kv[1]):
        print(f"{label:>32}: {seconds:6.1f} CPU s")
    print(f"worker start-up: {start['start_up_cpu_s']:.2f} CPU s (imports {start['import_cpu_s']:.2f} s, kernels "
          f"from the cache {start['kernel_load_cpu_s']:.2f} s)")
    baseline_commit = None
    if args.baseline_tree:
        baseline_commit = subprocess.run(["git", "-C", args.baseline_tree, "rev-parse", "--short", "HEAD"],
                                         capture_output=True, text=True).stdout.strip() or None
    return {"benchmark": "pipeline_time_breakdown", "material": args.material, "fidelity": fidelity,
            "workers": args.workers, "commit": git_commit(), "baseline_commit": baseline_commit,
            "machine": machine(), "runs": runs, "replay": replay, "worker_start": start}


def show(row: dict) -> None:
    stages = ", ".join(f"{k} {v:g}" for k, v in row["stages"].items())
    print(f"{row['fidelity']:>8} K={row['seeds']} {row['cache']:>4} cache{row.get('after', '')}: "
          f"{row['seconds']:7.1f} s (load {row['load_average_before'][0]:.1f}; {stages})")


def main(argv=None):
    ap = argument_parser(__doc__)
    ap.add_argument("--material", default="chende")
    ap.add_argument("--fidelity", default="quick,default")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--stage", default="all", help="the command to time (all, fit, ...)")
    ap.add_argument("--breakdown", action="store_true", help="where one warm run's CPU time goes (see above)")
    ap.add_argument("--baseline-tree", default=None, help="with --breakdown: a checkout to time against")
    ap.add_argument("--repeats", type=int, default=1, help="with --breakdown: runs of each tree")
    ap.add_argument("--seeds", default="1",
                    help="comma-separated K of --seeds K; each K > the first also runs in the first's "
                         "directory (the samples and paths it already has are reused)")
    args = ap.parse_args(argv)
    seeds = [int(k) for k in args.seeds.split(",")]
    name = "pipeline_time.json" if args.stage == "all" and seeds == [1] else f"pipeline_time_{args.stage}_seeds.json"
    runs = []
    with tempfile.TemporaryDirectory(prefix="pipeline-time-") as tmp:
        tmp = Path(tmp)
        if args.breakdown:
            write_result(args, "pipeline_time_breakdown.json", breakdown(args, tmp))
            return 0
        if args.smoke:  # the sample and two short paths, on the test suite's warm cache: seconds
            row = {"fidelity": "smoke", "seeds": 1, "cache": "warm",
                   **run_once(smoke_material(tmp), None, args.workers, None, tmp / "run", "meridian")}
            show(row)
            write_result(args, name, {"benchmark": "pipeline_time", "runs": [row]})
            return 0
        for fidelity in args.fidelity.split(","):
            cache = tmp / f"numba-cache-{fidelity}"
            first = tmp / f"{fidelity}-K{seeds[0]}-warm"
            for k in seeds:
                states = ("cold", "warm") if k == seeds[0] else ("warm",)
                for cache_state in states:
                    out = tmp / f"{fidelity}-K{k}-{cache_state}"
                    runs.append({"fidelity": fidelity, "seeds": k, "cache": cache_state,
                                 **run_once(args.material, fidelity, args.workers, cache, out, args.stage, k)})
                    show(runs[-1])
                if k != seeds[0]:
                    runs.append({"fidelity": fidelity, "seeds": k, "cache": "warm", "after": seeds[0],
                                 **run_once(args.material, fidelity, args.workers, cache, first, args.stage, k)})
                    show(runs[-1])
    write_result(args, name, {
        "benchmark": "pipeline_time", "material": args.material, "stage": args.stage,
        "workers": args.workers, "commit": git_commit(), "machine": machine(), "runs": runs})
    return 0


if __name__ == "__main__":
    sys.exit(main())
