"""Where one time step of the DEM engine spends its time, phase by phase.

    python -m benchmarks.dem_step_profile [--n 2000] [--repeats 400] [--callgrind] [--tag TAG] [--out DIR]
        [--smoke]

Writes ``dem_step_profile[_TAG].json`` in DIR (``benchmarks/results``).

The scene is the one of :mod:`benchmarks.dem_throughput` (dense Chende sample at 300 kPa, six
servo walls, energy every 100 steps, one thread). Each phase of a step is one compiled kernel of
:mod:`dem.kernels`; here each is called on its own, ``--repeats`` times on the same state, and
compared with whole steps of :func:`dem.engine.advance` (the phases inside one compiled loop):

* ``pair loop``: :func:`dem.kernels.each_chunk` with :data:`~dem.kernels.PAIRS`, the contact law
  of every candidate pair (the history is stored in list order, so reading it is part of this
  phase);
* ``particle loop``: the same with :data:`~dem.kernels.MOVE`, gather, wall contacts, damped
  leapfrog, and the test whether the Verlet list must be rebuilt;
* ``servo``: :func:`dem.kernels.servo_wall_velocity`, every step;
* ``energy books``: the extra cost of a step with the stored energies evaluated (contact elastic
  energy and the kinetic sums), divided by the energy interval;
* ``list rebuild``: one Verlet rebuild (cell grid, scan, history carried by particle pair)
  times the number of rebuilds per step of a run of 4000 steps;
* ``Python between calls``: :func:`dem.engine.advance` of 0 steps (argument checks, the arrays
  handed over, the state checked after the call) plus one :func:`dem.measure.measure`, per chunk
  of 1000 steps as the apparatus runs them.

A call from Python to a compiled function costs a dispatch that the compiled loop does not pay:
a call of a trivial compiled function measures it and is subtracted from each phase, and for the
threaded kernel, whose named tuples of arrays Python must unbox at every call (some 60 k
instructions, eight times the trivial dispatch), the same call on a state of two spheres.

Wall-clock time is what the machine gives (it is shared: state the load). With ``--callgrind``
the same phases are counted in instructions instead (``valgrind --tool=callgrind``, one child
process; deterministic, independent of the load, blind to memory stalls): a tiny helper library
built with ``cc`` issues callgrind's client requests around each phase.
"""
from __future__ import annotations

import ctypes
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.harness import argument_parser, git_commit, machine, write_result

CHUNK = 1000
ENERGY_INTERVAL = 100
REBUILD_STEPS = 4000  #: steps of the run that counts the Verlet rebuilds
_CHILD = "TRUETRIAXIAL_PROFILE_CHILD"

_CALLGRIND_HELPER = r"""
#include <valgrind/callgrind.h>
void phase_start(void) { CALLGRIND_ZERO_STATS; CALLGRIND_TOGGLE_COLLECT; }
void phase_stop(const char *name) { CALLGRIND_TOGGLE_COLLECT; CALLGRIND_DUMP_STATS_AT(name); }
"""


class WallClock:
    """Seconds of each phase (perf_counter)."""

    def __init__(self):
        self.values = {}

    def measure(self, name, fn, count):
        t0 = time.perf_counter()
        fn()
        self.values[name] = (time.perf_counter() - t0) / count


class Instructions:
    """Instructions of each phase, from callgrind's dumps (this process runs under valgrind)."""

    def __init__(self, helper: str, dump_dir: Path):
        self.lib = ctypes.CDLL(helper)
        self.lib.phase_stop.argtypes = [ctypes.c_char_p]
        self.dump_dir = dump_dir
        self.counts = {}
        self.values = {}

    def measure(self, name, fn, count):
        self.counts[name] = count
        self.lib.phase_start()
        fn()
        self.lib.phase_stop(name.encode())

    def read(self):
        for f in self.dump_dir.glob("callgrind.out.*"):
            text = f.read_text(errors="replace")
            trigger = next((ln for ln in text.splitlines() if ln.startswith("desc: Trigger: Client Request:")), "")
            name = trigger.split("Client Request:", 1)[-1].strip()
            total = next((int(ln.split()[1]) for ln in text.splitlines() if ln.startswith(("totals:", "summary:"))),
                         None)
            if name in self.counts and total is not None:
                self.values[name] = total / self.counts[name]
        return self.values


def phases(state, control, repeats: int, meter) -> None:
    """Run every phase on copies of ``state`` through ``meter``."""
    from dem import kernels
    from dem.engine import advance
    from dem.measure import measure

    mode, table, coupling = control.arrays()
    s = state.copy()
    p, w, v = s.particles(), s.walls(), s.verlet()
    law, dt = s.law, s.dt

    def run(fn, count):
        def loop():
            for _ in range(count):
                fn()
        return loop

    sums = np.zeros((1, kernels.S_SIZE))
    stepping = s.stepping()

    def task(name, do_energy=False):
        return lambda: kernels.each_chunk(name, stepping, law, p, v, w, do_energy, sums)

    # the threaded kernel called from Python on two spheres: the unboxing of its named tuples of
    # arrays, which a call from Python pays and the compiled loop does not (far more than `dispatch`)
    from dem.engine import make_state

    two = make_state(np.array([[0.0, 0, 0], [1.99e-3, 0, 0]]), np.array([1e-3, 1e-3]),
                     [-2e-3, 4e-3, -2e-3, 2e-3, -2e-3, 2e-3], law, dt=1e-8)
    advance(two, 1, control, energy_interval=ENERGY_INTERVAL, threaded=False)  # its list built
    two_args = (two.stepping(), two.law, two.particles(), two.verlet(), two.walls(), False, sums)
    kernels.each_chunk(np.int64(kernels.MOVE), *two_args)

    whole = state.copy()
    meter.measure("step", lambda: advance(whole, repeats, control, energy_interval=ENERGY_INTERVAL, threaded=False),
                  repeats)
    meter.measure("dispatch", run(lambda: kernels.wall_areas(w.pos), repeats), repeats)
    meter.measure("threaded call", run(lambda: kernels.each_chunk(np.int64(kernels.MOVE), *two_args), repeats),
                  repeats)
    meter.measure("pair loop", run(task(kernels.PAIRS), repeats), repeats)
    meter.measure("particle loop", run(task(kernels.MOVE), repeats), repeats)
    meter.measure("particle loop with energy", run(task(kernels.MOVE, True), repeats), repeats)
    meter.measure("contact energy", run(task(kernels.ENERGY, True), repeats), repeats)
    meter.measure("servo", run(lambda: kernels.servo_wall_velocity(mode, table, coupling, w.pos, w.vel, w.force,
                                                                   w.stiffness, dt), repeats), repeats)
    few = max(2, repeats // 20)
    meter.measure("list rebuild", run(lambda: kernels._rebuilt(p, v, s.skin), few), few)
    meter.measure("advance of 0 steps", run(lambda: advance(s, 0, control, energy_interval=ENERGY_INTERVAL,
                                                            threaded=False), few), few)
    meter.measure("measure", run(lambda: measure(s), few), few)


def breakdown(raw: dict, rebuilds_per_step: float) -> dict:
    """Per-step cost of each phase from the raw per-call figures."""
    d = raw["dispatch"]
    t = raw.get("threaded call", d)  # profiles before it was measured subtracted the dispatch only
    out = {
        "pair loop": raw["pair loop"] - t,
        "particle loop": raw["particle loop"] - t,
        "servo": raw["servo"] - d,
        "energy books": (raw["particle loop with energy"] - raw["particle loop"] + raw["contact energy"] - t)
        / ENERGY_INTERVAL,
        "list rebuild": (raw["list rebuild"] - d) * rebuilds_per_step,
        "Python between calls": (raw["advance of 0 steps"] + raw["measure"]) / CHUNK,
    }
    if "rebuild check" in raw:  # a pass of its own in engines before the particle loop tested it
        out["rebuild check"] = raw["rebuild check"] - d
    out["sum of the phases"] = sum(out.values())
    out["step in the compiled loop"] = raw["step"] - raw["advance of 0 steps"] / max(1, raw.get("_repeats", 1))
    return out


def load_sample(n: int, seed: int):
    from benchmarks.dem_throughput import sample_for

    return sample_for(n, seed, log=lambda msg: print("  sample:", msg))


def scene_control(state):
    from benchmarks.dem_throughput import CHENDE, P0, R_MEAN
    from dem.engine import WallControl

    vmax = 0.5 * 1e-3 / (2 * R_MEAN * np.sqrt(CHENDE.density / P0)) * state.box_lengths
    return WallControl.stress(P0, gain=0.5, max_velocity=vmax)


def child() -> int:
    """The process valgrind runs: phases counted in instructions, written as JSON (or, natively,
    every kernel compiled into the cache the counting process loads)."""
    spec = json.loads(os.environ[_CHILD])
    from dem.jit import set_threads

    set_threads(1)
    with open(spec["sample"], "rb") as f:
        state = pickle.load(f)
    control = scene_control(state)
    phases(state, control, 2, WallClock())  # every kernel compiled or loaded before counting
    if spec["prepare"]:
        return 0
    meter = Instructions(spec["helper"], Path(spec["dumps"]))
    phases(state, control, spec["repeats"], meter)
    meter.read()
    Path(spec["result"]).write_text(json.dumps(meter.values))
    return 0


def valgrind_cpu() -> dict:
    """The CPU LLVM sees under valgrind (an emulated one, without AVX-512), as Numba's settings:
    the kernels are compiled natively for it first, since compiling under valgrind takes an hour."""
    probe = "import llvmlite.binding as ll; print(ll.get_host_cpu_name()); print(ll.get_host_cpu_features().flatten())"
    res = subprocess.run(["valgrind", "--tool=none", "-q", sys.executable, "-c", probe], capture_output=True,
                         text=True, check=True)
    name, features = res.stdout.split()[-2:]
    return dict(NUMBA_CPU_NAME=name, NUMBA_CPU_FEATURES=features)


def count_instructions(state, repeats: int) -> dict:
    """Run :func:`child` under callgrind on ``state``; returns its raw counts per call."""
    root = Path(__file__).resolve().parents[1]
    cache = Path(tempfile.gettempdir()) / "truetriaxial-dem-bench" / "numba-valgrind"
    with tempfile.TemporaryDirectory() as work:
        work = Path(work)
        helper_src = work / "phase.c"
        helper_src.write_text(_CALLGRIND_HELPER)
        helper = work / "libphase.so"
        subprocess.run(["cc", "-O1", "-shared", "-fPIC", "-o", str(helper), str(helper_src)], check=True)
        sample = work / "sample.pkl"
        with open(sample, "wb") as f:
            pickle.dump(state, f)
        result = work / "result.json"
        spec = dict(sample=str(sample), helper=str(helper), dumps=str(work), repeats=repeats, result=str(result))
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), **valgrind_cpu())
        module = [sys.executable, "-m", "benchmarks.dem_step_profile"]
        subprocess.run(module, env=dict(env, **{_CHILD: json.dumps(dict(spec, prepare=True))}), check=True, cwd=root)
        cmd = ["valgrind", "--tool=callgrind", "--collect-atstart=no", f"--callgrind-out-file={work}/callgrind.out.%p"]
        res = subprocess.run(cmd + module, env=dict(env, **{_CHILD: json.dumps(dict(spec, prepare=False))}),
                             capture_output=True, text=True, cwd=root)
        if not result.exists():
            raise RuntimeError(f"callgrind run failed: {res.stderr[-2000:]}")
        return json.loads(result.read_text())


def main(argv=None) -> int:
    if os.environ.get(_CHILD):
        return child()
    ap = argument_parser(__doc__)
    ap.add_argument("--n", type=int, default=2000, help="number of particles")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=400, help="calls of each phase (steps of the whole step)")
    ap.add_argument("--callgrind", action="store_true", help="count instructions under valgrind as well")
    ap.add_argument("--tag", default="", help="the result file is dem_step_profile_TAG.json")
    args = ap.parse_args(argv)
    if args.smoke:
        args.n, args.repeats = 100, 20
    from dem.jit import set_threads

    set_threads(1)
    state, _ = load_sample(args.n, args.seed)
    control = scene_control(state)
    from dem.engine import advance

    warm = state.copy()
    advance(warm, CHUNK if not args.smoke else 50, control, energy_interval=ENERGY_INTERVAL, threaded=False)
    state = warm  # a running state, every kernel compiled
    meter = WallClock()
    meter.measure("warm-up", lambda: phases(state, control, 2, WallClock()), 1)
    rate = state.copy()  # the rebuild rate, from a run as long as the throughput benchmark's chunks
    advance(rate, REBUILD_STEPS if not args.smoke else 100, control, energy_interval=ENERGY_INTERVAL, threaded=False)
    rebuilds_per_step = (rate.rebuilds - state.rebuilds) / (REBUILD_STEPS if not args.smoke else 100)
    phases(state, control, args.repeats, meter)
    raw = dict(meter.values, _repeats=args.repeats)
    result = dict(benchmark="dem_step_profile", commit=git_commit(), n=state.n, repeats=args.repeats,
                  candidate_pairs=int(len(state.pair_i)),
                  energy_interval=ENERGY_INTERVAL, chunk=CHUNK, machine=machine(), rebuilds_per_step=rebuilds_per_step,
                  wall_clock=dict(raw_s=raw, per_step_s=breakdown(raw, rebuilds_per_step)))
    if args.callgrind:
        repeats = args.repeats if not args.smoke else 5
        counted = dict(count_instructions(state, repeats), _repeats=repeats)
        result["instructions"] = dict(raw=counted, per_step=breakdown(counted, rebuilds_per_step))
    print(f"one step, N = {state.n}, {result['candidate_pairs']} candidate pairs, one thread "
          f"(load average {result['machine']['load_average'][0]:.2f}; machine shared)")
    wc = result["wall_clock"]["per_step_s"]
    ins = result.get("instructions", {}).get("per_step")
    total = wc["step in the compiled loop"]
    for name, t in wc.items():
        line = f"  {name:28s} {t * 1e6:9.1f} us  {100 * t / total:5.1f} %"
        if ins:
            line += f"   {ins[name] / 1e3:10.1f} k instructions  {100 * ins[name] / ins['step in the compiled loop']:5.1f} %"
        print(line)
    write_result(args, "dem_step_profile" + (f"_{args.tag}" if args.tag else "") + ".json", result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
