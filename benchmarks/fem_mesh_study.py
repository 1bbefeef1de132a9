"""Speed against error of the footing model: mesh level → elements, DOFs, seconds, error; and
every verification case at the default level.

Cases: Prandtl (Tresca, smooth, weightless; (2 + π) c), Prandtl–Reissner (MC φ = 30°, c, smooth,
weightless; c N_c) and the rough self-weight case (MC φ = 30°; ½γB N_γ), from :mod:`fem.verify`;
then all of :data:`fem.verify.CASES` at ``--verify-level`` (the default mesh level). One thread for
the BLAS (the goal is stated for one core); SuperLU is single-threaded anyway. The machine may be
shared: the wall times are those of this run, with the load average beside them.

    python -m benchmarks.fem_mesh_study [--levels 0 1 2 3 4] [--cases tresca mohr_coulomb_phi30 ...]
        [--verify-level 2] [--out DIR] [--smoke]

Prints the tables and writes fem_mesh_study.json in DIR (benchmarks/results): ``rows`` (the study)
and ``verification`` (the cases at the default level).
"""
from __future__ import annotations

from benchmarks.blas_one_thread import BLAS_THREADS
import os
import platform
import time

from benchmarks.harness import argument_parser, write_result
from fem.settings import FootingSettings
from fem.verify import CASES, run_case

#: Verification cases whose own run does not reach a plateau yet (fem/README.md, "Known
#: limitations"), skipped by default with the reason: a stall costs more than the rest of the study.
OPEN: dict[str, str] = {}


def main(argv=None):
    parser = argument_parser(__doc__)
    parser.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--cases", nargs="+", default=["tresca", "mohr_coulomb_phi30", "self_weight_phi30_rough"])
    parser.add_argument("--verify-level", type=int, default=FootingSettings().mesh_level,
                        help="level of the verification table (default: the default mesh level)")
    parser.add_argument("--skip", nargs="*", default=list(OPEN),
                        help="verification cases not run (default: those whose own run is known to stall)")
    args = parser.parse_args(argv)
    verify_names = [c.name for c in CASES if c.name not in args.skip]
    if args.smoke:
        args.levels, args.cases, verify_names = [0], ["tresca"], ["tresca"]
        args.verify_level = 0
    cases = {c.name: c for c in CASES}

    def measured(name, level):
        load, cpu = os.getloadavg()[0], time.process_time()
        r = run_case(cases[name], level)
        return {**r, "cpu_seconds": time.process_time() - cpu, "load_average": load}

    verification = []
    print(f"verification at level {args.verify_level}")
    for name in verify_names:
        r = measured(name, args.verify_level)
        verification.append(r)
        print(f"{name:<28}{r['computed'] / 1e3:>10.2f}{r['closed_form'] / 1e3:>10.2f}{100 * r['rel_error']:>+9.2f} %"
              f"  tol {100 * r['tolerance']:.0f} %  {r['termination']}  {r['seconds']:.1f} s (cpu {r['cpu_seconds']:.1f})"
              f"  load {r['load_average']:.1f}", flush=True)
    done = {(r["name"], r["mesh_level"]): r for r in verification}
    rows = []
    print(f"{'case':<22}{'level':>6}{'elements':>10}{'dofs':>8}{'incr.':>7}{'Newton':>8}{'seconds':>9}{'cpu s':>7}{'error %':>9}")
    for name in args.cases:
        for level in args.levels:
            r = done.get((name, level)) or measured(name, level)
            rows.append(r)
            print(f"{name:<22}{level:>6}{r['elements']:>10}{r['dofs']:>8}{r['increments']:>7}"
                  f"{r['newton_iterations']:>8}{r['seconds']:>9.2f}{r['cpu_seconds']:>7.1f}{100 * r['rel_error']:>+9.3f}", flush=True)
    out = {"benchmark": "fem_mesh_study", "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "machine": {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
                       "blas_threads": BLAS_THREADS, "note": "shared machine"},
           "rows": rows, "verification": verification,
           "skipped": {name: OPEN.get(name, "skipped on the command line") for name in args.skip}}
    write_result(args, "fem_mesh_study.json", out)


if __name__ == "__main__":
    main()
