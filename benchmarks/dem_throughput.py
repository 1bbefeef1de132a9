"""Throughput of the DEM engine on a dense Chende sample consolidated at 300 kPa.

    python -m benchmarks.dem_throughput --n 2000 --steps 20000 --threads 1,2 [--vs-yade] [--tag n2000]
        [--out DIR] [--smoke]

Writes ``dem_throughput[_TAG].json`` in DIR (``benchmarks/results``).

The full engine is timed, as the apparatus runs it: chunks of 1000 steps of ``advance`` with all
six walls servo-controlled at p0 and energy bookkeeping every 100 steps, each chunk followed by
``measure`` (wall stresses, Love-Weber tensor, porosity, coordination, unbalanced force).
Printed and written: particle-steps/s (per wall-clock and per CPU second: on a shared machine the
CPU time is the steadier figure), contact-steps/s, s/step, peak memory, contacts per
particle, first-call compile time with an empty Numba cache (a fresh process; wall and CPU time,
the CPU time being the figure that does not depend on what else the machine runs) and the load
time from the cache; for several thread counts the speed-up, measured in the same run (the thread
counts alternate, best of ``--repeats``). With ``--vs-yade`` the same scene (same packing, contact
law, damping, dt, servo walls at p0) runs in Yade single-threaded after each repeat of ours, so
that the two alternate, and the ratios of the best of each (wall and CPU time) are printed;
without a ``yade`` executable that part is skipped and the JSON says so.

The sample is built once per (N, seed) and cached in the temporary directory.
"""
from __future__ import annotations

import json
import os
import pickle
import platform
import resource
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.dem_compile import cold_and_cached
from benchmarks.harness import argument_parser, git_commit, write_result
from dem.engine import WallControl, advance, permute_particles
from dem.jit import set_threads
from dem.measure import coordination_number, measure, touching
from dem.params import ContactLaw, SampleSettings, SizeDistribution
from dem.sample import build_sample

ROOT = Path(__file__).resolve().parents[1]

CHENDE = ContactLaw(young=800e6, stiffness_ratio=0.1, friction_deg=22.0, rolling_beta=0.6, density=2650.0)
R_MEAN = 1.0e-3
SIZES = SizeDistribution(r_min=0.8 * R_MEAN, r_max=1.2 * R_MEAN)
P0 = 300e3
CHUNK = 1000
ENERGY_INTERVAL = 100

def sample_for(n: int, seed: int, log) -> tuple[object, dict]:
    cache = Path(tempfile.gettempdir()) / "truetriaxial-dem-bench" / f"chende_n{n}_seed{seed}.pkl"
    if cache.exists():
        with open(cache, "rb") as f:
            return pickle.load(f)
    settings = SampleSettings(n_particles=n, p0=P0, seed=seed)
    state, info = build_sample(CHENDE, SIZES, settings, log=log)
    cache.parent.mkdir(parents=True, exist_ok=True)
    with open(cache, "wb") as f:
        pickle.dump((state, info), f)
    return state, info


def time_engine(state, steps: int, threads: int, order: str = "cell") -> dict:
    set_threads(threads)
    s = state.copy()
    if order == "random":
        permute_particles(s, np.random.default_rng(0).permutation(s.n))
    vmax = 0.5 * 1e-3 / (2 * R_MEAN * np.sqrt(CHENDE.density / P0)) * s.box_lengths
    control = WallControl.stress(P0, gain=0.5, max_velocity=vmax)
    threaded = threads > 1
    advance(s, min(CHUNK, steps), control, energy_interval=ENERGY_INTERVAL, threaded=threaded)  # warm-up
    rebuilds0 = s.rebuilds
    contacts = []
    t0 = time.perf_counter()
    c0 = time.process_time()
    done = 0
    while done < steps:
        k = min(CHUNK, steps - done)
        advance(s, k, control, energy_interval=ENERGY_INTERVAL, threaded=threaded)
        m = measure(s)
        contacts.append(int(touching(s).sum()))
        done += k
    elapsed = time.perf_counter() - t0
    cpu = time.process_time() - c0
    n = s.n
    return dict(threads=threads, order=order, seconds=elapsed, cpu_seconds=cpu, s_per_step=elapsed / steps,
                particle_steps_per_s=n * steps / elapsed, particle_steps_per_cpu_s=n * steps / cpu,
                contact_steps_per_s=float(np.mean(contacts)) * steps / elapsed,
                rebuilds=s.rebuilds - rebuilds0, candidate_pairs=int(len(s.pair_i)),
                mean_stress=float(m.axis_stress.mean()), unbalanced=m.unbalanced)


def run_yade(state, steps: int, warmup: int, workdir: Path) -> dict:
    exe = shutil.which("yade")
    if exe is None:
        return dict(error="yade not installed (apt-get install yade)")
    packing = workdir / "packing.txt"
    with open(packing, "w") as f:
        f.write("# x y z r (m)\n")
        np.savetxt(f, np.column_stack([state.pos, state.radius]), fmt="%.17g")
    vmax = 0.5 * 1e-3 / (2 * R_MEAN * np.sqrt(CHENDE.density / P0)) * float(state.box_lengths.mean())
    scene = dict(packing=str(packing), walls=state.wall_pos.tolist(), p0=P0, damping=state.damping, dt=state.dt,
                 steps=steps, warmup_steps=warmup, max_wall_velocity=vmax,
                 law=dict(young=CHENDE.young, stiffness_ratio=CHENDE.stiffness_ratio,
                          friction_deg=CHENDE.friction_deg, rolling_beta=CHENDE.rolling_beta,
                          density=CHENDE.density, wall_young=CHENDE.young))
    scene_file = workdir / "scene.json"
    result_file = workdir / "yade_result.json"
    scene_file.write_text(json.dumps(scene))
    script = Path(__file__).resolve().parent / "yade" / "dem_throughput_yade.py"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    res = subprocess.run([exe, "-j1", "-n", "-x", str(script), str(scene_file), str(result_file)],
                         capture_output=True, text=True, env=env, cwd=workdir)
    if not result_file.exists():
        return dict(error="yade run failed", stderr=res.stderr[-2000:], stdout=res.stdout[-2000:])
    out = json.loads(result_file.read_text())
    out["version"] = next((ln for ln in res.stdout.splitlines() if "Welcome to Yade" in ln), "").strip()
    return out


def main(argv=None) -> int:
    ap = argument_parser(__doc__)
    ap.add_argument("--n", default="2000", help="number(s) of particles, e.g. 2000 or 2000,32000 (cost per "
                    "particle-step compared in one run)")
    ap.add_argument("--steps", type=int, default=20000, help="timed steps")
    ap.add_argument("--particle-steps", type=float, default=None,
                    help="instead of --steps: timed steps = this budget / N (for several N in one run)")
    ap.add_argument("--threads", default="1", help="thread counts, e.g. 1 or 1,2")
    ap.add_argument("--repeats", type=int, default=1, help="repeat each thread count; best kept")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--order", default="cell", help="particle row order(s) timed: cell (the engine's), random, "
                    "or cell,random to show what the locality sort buys")
    ap.add_argument("--tag", default="", help="the result file is dem_throughput_TAG.json (e.g. n2000)")
    ap.add_argument("--vs-yade", action="store_true", help="run the same scene in Yade, single-threaded")
    ap.add_argument("--yade-steps", type=int, default=None, help="timed Yade steps (default --steps / 4)")
    ap.add_argument("--no-compile-probe", action="store_true", help="skip the fresh-process compile timing")
    args = ap.parse_args(argv)
    if args.smoke:
        args.n, args.steps, args.threads, args.vs_yade, args.yade_steps = "100", 200, "1", True, 100
        args.no_compile_probe = True
    sizes = [int(n) for n in str(args.n).split(",")]
    results = [run_one(n, args) for n in sizes]
    if len(results) == 1:
        out = results[0]
    else:
        cost = {r["n"]: r["engine"][0]["s_per_step"] / r["n"] for r in results}
        out = dict(benchmark="dem_throughput", runs=results,
                   cost_per_particle_step_ratio={str(n): cost[n] / cost[sizes[0]] for n in sizes})
        for n in sizes[1:]:
            print(f"cost per particle-step, N = {n} vs N = {sizes[0]} ({results[0]['engine'][0]['threads']} "
                  f"thread(s), same run): {cost[n] / cost[sizes[0]]:.2f}x")
    write_result(args, "dem_throughput" + (f"_{args.tag}" if args.tag else "") + ".json", out)
    return 0


def run_one(n: int, args) -> dict:
    threads = [int(t) for t in str(args.threads).split(",")]
    steps = args.steps if args.particle_steps is None else max(CHUNK, int(args.particle_steps / n))
    t0 = time.perf_counter()
    state, info = sample_for(n, args.seed, log=lambda msg: print("  sample:", msg))
    t_sample = time.perf_counter() - t0
    m = measure(state)
    result = dict(
        benchmark="dem_throughput", commit=git_commit(), n=state.n, steps=steps, chunk=CHUNK,
        energy_interval=ENERGY_INTERVAL,
        dt=state.dt, damping=state.damping, skin=state.skin, p0=P0,
        sample=dict(porosity=m.porosity, coordination=coordination_number(state),
                    coordination_mechanical=coordination_number(state, exclude_rattlers=True),
                    unbalanced=m.unbalanced, build_seconds=info["wall_time"], load_seconds=t_sample,
                    expansion_steps=info["expansion_steps"], consolidation_steps=info["consolidation_steps"]),
        machine=dict(platform=platform.platform(), cpus=os.cpu_count(), python=platform.python_version(),
                     load_average=os.getloadavg(),
                     note="2 cores shared with other engineers' jobs: absolute figures vary; ratios are "
                          "measured in one run"),
    )
    if not args.no_compile_probe:
        result["compile"] = cold_and_cached(ROOT)
        args.no_compile_probe = True  # once per run
    orders = str(args.order).split(",")
    runs = {t: [] for t in threads}
    yade_runs = []
    ysteps = args.yade_steps or max(steps // 4, 500)
    for _ in range(args.repeats):  # ours and Yade alternate: the ratio comes from one stretch of load
        for t in threads:
            runs[t].append(time_engine(state, steps, t, orders[0]))
        if args.vs_yade:
            with tempfile.TemporaryDirectory() as work:
                yade_runs.append(run_yade(state, ysteps, min(1000, ysteps), Path(work)))
    best = {t: max(r, key=lambda x: x["particle_steps_per_s"]) for t, r in runs.items()}
    if len(orders) > 1:
        other = [time_engine(state, steps, threads[0], o) for o in orders[1:]]
        result["order_comparison"] = [best[threads[0]]] + other
        for o in other:
            print(f"  {o['order']} row order: {o['particle_steps_per_s']:.3e} particle-steps/s "
                  f"({o['particle_steps_per_s'] / best[threads[0]]['particle_steps_per_s']:.2f}x of the cell order)")
    for t, r in runs.items():  # best CPU time, which may come from another repeat than the best wall time
        best[t] = dict(best[t], particle_steps_per_cpu_s=max(x["particle_steps_per_cpu_s"] for x in r))
    result["engine"] = [best[t] for t in threads]
    result["engine_all_repeats"] = {str(t): r for t, r in runs.items()}
    if 1 in best and len(best) > 1:
        result["thread_speedup"] = {str(t): best[t]["particle_steps_per_s"] / best[1]["particle_steps_per_s"]
                                    for t in threads if t != 1}
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    result["state_mb"] = sum(v.nbytes for v in vars(state).values() if isinstance(v, np.ndarray)) / 2**20
    result["contacts_per_particle"] = coordination_number(state)

    if args.vs_yade:
        timed = [y for y in yade_runs if "particle_steps_per_s" in y]
        result["yade"] = max(timed, key=lambda y: y["particle_steps_per_s"]) if timed else yade_runs[0]
        if timed and "particle_steps_per_cpu_s" in timed[0]:
            result["yade"]["particle_steps_per_cpu_s"] = max(y["particle_steps_per_cpu_s"] for y in timed)
        result["yade_all_repeats"] = yade_runs
        if "particle_steps_per_s" in result["yade"] and 1 in best:
            result["ratio_vs_yade_1thread"] = best[1]["particle_steps_per_s"] / result["yade"]["particle_steps_per_s"]
            if "particle_steps_per_cpu_s" in result["yade"]:
                result["ratio_vs_yade_1thread_cpu"] = (best[1]["particle_steps_per_cpu_s"]
                                                       / result["yade"]["particle_steps_per_cpu_s"])

    print(f"DEM throughput, N = {state.n}, {steps} steps, dt = {state.dt:.3e} s "
          f"(load average {result['machine']['load_average'][0]:.2f}; machine shared)")
    s = result["sample"]
    print(f"  sample: porosity {s['porosity']:.4f}, contacts/particle {result['contacts_per_particle']:.3f}, "
          f"built in {s['build_seconds']:.1f} s")
    if "compile" in result:
        c = result["compile"]
        print(f"  first call: {c['cold']['first_call_s']:.1f} s with an empty cache (compilation; CPU time "
              f"{c['cold'].get('first_call_cpu_s', float('nan')):.1f} s), {c['cached']['first_call_s']:.2f} s from "
              f"the cache; import {c['cached']['import_s']:.2f} s")
    for r in result["engine"]:
        print(f"  {r['threads']} thread(s): {r['particle_steps_per_s']:.3e} particle-steps/s "
              f"({r['particle_steps_per_cpu_s']:.3e} per CPU second), "
              f"{r['contact_steps_per_s']:.3e} contact-steps/s, {r['s_per_step'] * 1e6:.1f} us/step, "
              f"{r['rebuilds']} rebuilds")
    for t, v in result.get("thread_speedup", {}).items():
        print(f"  speed-up on {t} threads: {v:.2f}x")
    print(f"  peak memory {result['peak_rss_mb']:.0f} MB (process), state {result['state_mb']:.2f} MB")
    if "yade" in result:
        y = result["yade"]
        if "particle_steps_per_s" in y:
            print(f"  Yade ({y.get('version', '')}, {y['threads']} thread): {y['particle_steps_per_s']:.3e} "
                  f"particle-steps/s ({y.get('particle_steps_per_cpu_s', float('nan')):.3e} per CPU second), "
                  f"contacts/particle {y['contacts_per_particle']:.3f}; ratio (ours, 1 thread / Yade) = "
                  f"{result.get('ratio_vs_yade_1thread', float('nan')):.2f} in wall time, "
                  f"{result.get('ratio_vs_yade_1thread_cpu', float('nan')):.2f} in CPU time")
        else:
            print("  Yade:", y.get("error"), y.get("stderr", "")[-500:])
    return result


if __name__ == "__main__":
    raise SystemExit(main())
