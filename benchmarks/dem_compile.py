"""What a cold start costs: the engine compiled from an empty Numba cache, and where that time goes.

    python -m benchmarks.dem_compile [--repeats 3] [--against DIR] [--tag TAG] [--out DIR] [--smoke]

Writes ``dem_compile[_TAG].json`` in DIR (``benchmarks/results``).

Each repeat is a fresh process with an empty ``NUMBA_CACHE_DIR`` that imports the engine and makes
the first call a user's run makes (:func:`dem.engine.advance` of one step on two spheres with
servo walls and energy books, then :func:`dem.measure.measure`), then a second fresh process that
loads the same call from that cache. Figures: wall and CPU time of the first call (the CPU time
is the one to compare on a shared machine; under load it still varies by ±20 %), the number of
compilations Numba made (its ``numba:compile`` events: every function and overload specialisation,
a count that does not depend on the load), and the CPU time split into Numba's inlining of
``inline="always"`` helpers, the Python and C wrappers, LLVM's optimisation and LLVM's machine code
generation (timers around those Numba internals; the rest is Numba's typing and lowering).

``--against DIR``: a checkout of other code (e.g. ``git worktree add /tmp/before HEAD~1``), probed
in the same way, alternating with this tree's repeats, so that the two share one stretch of load.
``--smoke`` probes one small kernel instead of the engine.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.harness import argument_parser, git_commit, machine, write_result

ROOT = Path(__file__).resolve().parents[1]

#: run with ``python -c`` in the tree probed (its folder is then first on the import path)
PROBE = r"""
import functools, json, sys, time
t0 = time.perf_counter()
import numpy as np
from numba.core import event
split = dict(inline=0.0, wrappers=0.0, llvm_optimisation=0.0, llvm_code_generation=0.0)
depth = dict.fromkeys(split, 0)
unmeasured = []


def timed(owner, name, label):
    function = getattr(owner, name, None)
    if function is None:  # another Numba: that part of the split is not measured
        unmeasured.append(name)
        return
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        depth[label] += 1  # an inlined helper inlines its own: count the outermost call only
        c = time.process_time()
        try:
            return function(*args, **kwargs)
        finally:
            depth[label] -= 1
            if depth[label] == 0:
                split[label] += time.process_time() - c
    setattr(owner, name, wrapper)


from numba.core import codegen, cpu, inline_closurecall
timed(inline_closurecall.InlineWorker, "inline_function", "inline")
timed(cpu.CPUContext, "create_cpython_wrapper", "wrappers")
timed(cpu.CPUContext, "create_cfunc_wrapper", "wrappers")
timed(codegen.CPUCodeLibrary, "_optimize_functions", "llvm_optimisation")
timed(codegen.CPUCodeLibrary, "_optimize_final_module", "llvm_optimisation")
timed(codegen.CPUCodeLibrary, "_finalize_final_module", "llvm_code_generation")
from dem.contact import law_vector
from dem.engine import WallControl, advance, make_state
from dem.measure import measure
from dem.params import ContactLaw
t_import = time.perf_counter() - t0
law = law_vector(ContactLaw(young=800e6, friction_deg=22.0, rolling_beta=0.6, density=2650.0))
s = make_state(np.array([[0.0, 0, 0], [1.99e-3, 0, 0]]), np.array([1e-3, 1e-3]),
               [-2e-3, 4e-3, -2e-3, 2e-3, -2e-3, 2e-3], law, dt=1e-8)
with event.install_recorder("numba:compile") as recorder:
    t0 = time.perf_counter()
    c0 = time.process_time()
    if sys.argv[1] == "smoke":
        from dem.kernels import wall_areas
        wall_areas(np.zeros(6))
    else:
        advance(s, 1, WallControl.stress(1e5, max_velocity=0.01), energy_interval=1)
        measure(s)
    wall, cpu_s = time.perf_counter() - t0, time.process_time() - c0
compilations = sum(1 for _, e in recorder.buffer if e.is_start)
print(json.dumps(dict(import_s=t_import, first_call_s=wall, first_call_cpu_s=cpu_s, compilations=compilations,
                      split_cpu_s=split, unmeasured=unmeasured)))
"""


def probe(tree: Path, cache: str, what: str) -> dict:
    """One fresh process in ``tree`` with ``NUMBA_CACHE_DIR=cache``: its figures and the load at its start."""
    load = os.getloadavg()[0]
    res = subprocess.run([sys.executable, "-c", PROBE, what], env=dict(os.environ, NUMBA_CACHE_DIR=cache),
                         capture_output=True, cwd=tree, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"compile probe failed in {tree}: {res.stderr[-2000:]}")
    return dict(json.loads(res.stdout.strip().splitlines()[-1]), load_average=round(load, 2))


def cold_and_cached(tree: Path, what: str = "engine") -> dict:
    """The first call compiled from an empty cache, then loaded from that cache, in fresh processes
    (the smoke probe's cached figure is its cold one: one process fewer)."""
    with tempfile.TemporaryDirectory() as empty:
        cold = probe(tree, empty, what)
        return dict(cold=cold, cached=cold if what == "smoke" else probe(tree, empty, what))


def tree_commit(tree: Path) -> str:
    res = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=tree)
    return res.stdout.strip() or "unknown"


def summary(runs: list[dict]) -> dict:
    """Best (least) CPU time of the cold runs, and that run's split; the spread of all of them."""
    cold = [r["cold"] for r in runs]
    best = min(cold, key=lambda r: r["first_call_cpu_s"])
    return dict(best_cold_cpu_s=best["first_call_cpu_s"], cold_cpu_s=[r["first_call_cpu_s"] for r in cold],
                cold_wall_s=[r["first_call_s"] for r in cold], compilations=best["compilations"],
                split_cpu_s_of_best=best["split_cpu_s"],
                cached_cpu_s=min(r["cached"]["first_call_cpu_s"] for r in runs),
                loads=[r["cold"]["load_average"] for r in runs])


def main(argv=None) -> int:
    ap = argument_parser(__doc__)
    ap.add_argument("--repeats", type=int, default=3, help="cold starts of each tree (alternating)")
    ap.add_argument("--against", type=Path, default=None, help="a checkout of other code, probed alternately")
    ap.add_argument("--tag", default="", help="the result file is dem_compile_TAG.json")
    args = ap.parse_args(argv)
    what = "smoke" if args.smoke else "engine"
    if args.smoke:
        args.repeats = 1
    trees = {"this tree": ROOT}
    if args.against is not None:
        if not (args.against / "dem" / "engine.py").exists():
            raise SystemExit(f"--against: {args.against} holds no dem/engine.py")
        trees["against"] = args.against.resolve()
    runs = {label: [] for label in trees}
    for _ in range(args.repeats):
        for label, tree in trees.items():
            runs[label].append(cold_and_cached(tree, what))
    result = dict(benchmark="dem_compile", commit=git_commit(), probe=what, repeats=args.repeats,
                  machine=machine(), trees={label: dict(path=str(tree), commit=tree_commit(tree))
                                            for label, tree in trees.items()},
                  runs=runs, summary={label: summary(r) for label, r in runs.items()})
    print(f"first call from an empty Numba cache ({what}; CPU seconds, best of {args.repeats}; machine shared, "
          f"load average {result['machine']['load_average'][0]:.2f} at the end)")
    for label, s in result["summary"].items():
        split = ", ".join(f"{k} {v:.2f}" for k, v in s["split_cpu_s_of_best"].items())
        print(f"  {label} ({result['trees'][label]['commit']}): {s['best_cold_cpu_s']:.2f} s CPU "
              f"(all: {', '.join(f'{x:.1f}' for x in s['cold_cpu_s'])}), {s['compilations']} compilations, "
              f"from the cache {s['cached_cpu_s']:.2f} s; split: {split}")
    write_result(args, "dem_compile" + (f"_{args.tag}" if args.tag else "") + ".json", result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
