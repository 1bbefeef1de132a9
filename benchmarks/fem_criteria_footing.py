"""Every FEM criterion (MC, DP, UST, VE, LD, MN) in the same footing, each with its own return mapping.

Reports per criterion: the bearing capacity from its own plateau (NaN and the reason if none), the
plane-strain Mohr-Coulomb cross-check, own/check − 1, increments, cuts, Newton iterations and
wall seconds of the own run, the CPU seconds of the own run and of its cross-check (each analysis
timed alone, one after the other in this process, BLAS on one thread), and the load average when
it started. The criteria are representative
of a dense sand (φ_c = 35°, cohesionless); flow rule, weight, surcharge and roughness are chosen
on the command line.

    python -m benchmarks.fem_criteria_footing [--level 2] [--dilatancy associated|DEG]
        [--gamma 18e3] [--surcharge 0] [--smooth] [--criteria MC,VE] [--tag TAG] [--out DIR] [--smoke]

Goals: each own run ≤ 10 s of CPU on one core at the default level (``own_run_goal_met``); own and
check within 2 % in the associated cases. Writes fem_criteria_footing[_TAG].json in DIR (benchmarks/results). Shared
machine: wall times of this run, with the load average beside them.
"""
from __future__ import annotations

from benchmarks.blas_one_thread import BLAS_THREADS
import math
import os
import time

import criteria as cr
from benchmarks.harness import argument_parser, write_result
from criteria.unified_strength import alpha_from_phi
from fem.settings import FootingSettings
from fem.stage import footing

CRITERIA = {
    "MC": cr.MohrCoulomb(phi_deg=35.0),
    "DP": cr.DruckerPrager.matched(phi_deg=35.0, variant="plane_strain"),
    "UST": cr.UnifiedStrength(alpha1=alpha_from_phi(35.0), alpha2=alpha_from_phi(40.0), B=0.5),
    "VE": cr.VanEekelen(alpha=0.9399, beta=-0.6, n=-0.229),
    "LD": cr.LadeDuncan(phi_deg=35.0),
    "MN": cr.MatsuokaNakai(phi_deg=35.0),
}
GOALS = {"own_run_seconds": 10.0, "associated_own_vs_check": 0.02}


def _timed(fn, task, cpu: dict):
    """``fn(task)``, adding its CPU seconds to ``cpu[kind]`` (task = (name, kind, ...))."""
    start = time.process_time()
    out = fn(task)
    cpu[task[1]] = cpu.get(task[1], 0.0) + time.process_time() - start
    return out


def main(argv=None):
    parser = argument_parser(__doc__)
    parser.add_argument("--level", type=int, default=2)
    parser.add_argument("--dilatancy", default="associated")
    parser.add_argument("--gamma", type=float, default=18e3)
    parser.add_argument("--surcharge", type=float, default=0.0)
    parser.add_argument("--smooth", action="store_true", help="a smooth footing (default rough)")
    parser.add_argument("--criteria", default=",".join(CRITERIA), help="which of the criteria to run")
    parser.add_argument("--tag", default="", help="the result file is fem_criteria_footing_TAG.json (e.g. psi8_level0)")
    args = parser.parse_args(argv)
    max_settlement = 0.5
    if args.smoke:
        args.level, args.criteria, args.tag, max_settlement = 0, "MC,VE", "smoke", 0.005
    dil = args.dilatancy if args.dilatancy == "associated" else float(args.dilatancy)
    rows = []
    print(f"{'criterion':<10}{'q_u kPa':>10}{'check kPa':>11}{'own/check-1':>13}{'s/B %':>8}{'incr.':>7}{'cuts':>6}"
          f"{'Newton':>8}{'seconds':>9}{'own cpu':>8}{'check':>7}{'load':>6}  end")
    for name in args.criteria.split(","):
        crit = CRITERIA[name]
        d = {"chosen": name, **crit.to_dict(), "elastic": {"E": 50e6, "nu": 0.25}}
        settings = FootingSettings(mesh_level=args.level, dilatancy=dil, compare=(), gamma=args.gamma,
                                   surcharge=args.surcharge, rough=not args.smooth, max_settlement=max_settlement,
                                   dilatancy_sensitivity=())
        load, cpu = os.getloadavg()[0], time.process_time()
        task_cpu = {}
        ds, _ = footing(settings, d, map_tasks=lambda fn, tasks: [_timed(fn, task, task_cpu) for task in tasks])
        cpu = time.process_time() - cpu
        one = ds.isel(criterion=0)
        own, check = float(one.bearing_capacity), float(one.equivalent_capacity)
        ratio = own / check - 1.0 if math.isfinite(own) and math.isfinite(check) else None
        row = {"criterion": name, "params": crit.to_dict()["params"], "bearing_capacity": own,
               "equivalent_capacity": check, "own_over_equivalent_minus_1": ratio,
               "limit_reached": bool(one.limit_reached), "termination": str(one.termination_reason.values),
               "plane_strain_friction_angle": float(one.plane_strain_friction_angle),
               "apex_rounding": float(one.apex_rounding),
               "final_settlement_over_B": float(one.final_settlement) / settings.width,
               "increments": int(one.newton_iterations.count()) - 1, "step_cuts": int(one.step_cuts),
               "newton_iterations": int(one.total_newton_iterations), "seconds": float(one.wall_time),
               "own_cpu_seconds": task_cpu["own"], "check_cpu_seconds": task_cpu.get("equivalent"),
               "own_run_goal_met": task_cpu["own"] <= GOALS["own_run_seconds"], "cpu_seconds_with_check": cpu,
               "load_average": load, "elements": int(ds.elements), "dofs": int(ds.dofs)}
        rows.append(row)
        check_cpu = "" if row["check_cpu_seconds"] is None else f"{row['check_cpu_seconds']:.1f}"
        print(f"{name:<10}{own / 1e3:>10.1f}{check / 1e3:>11.1f}{'' if ratio is None else f'{100 * ratio:+.2f} %':>13}"
              f"{100 * row['final_settlement_over_B']:>8.2f}{row['increments']:>7}{row['step_cuts']:>6}"
              f"{row['newton_iterations']:>8}{row['seconds']:>9.1f}{row['own_cpu_seconds']:>8.1f}{check_cpu:>7}"
              f"{load:>6.1f}  {row['termination']}", flush=True)
    met = [r["criterion"] for r in rows if r["own_run_goal_met"]]
    print(f"own run <= {GOALS['own_run_seconds']:g} s CPU: {', '.join(met) or 'none'} of {len(rows)}")
    out = {"benchmark": "fem_criteria_footing", "level": args.level, "dilatancy": args.dilatancy, "gamma": args.gamma,
           "surcharge": args.surcharge, "rough": not args.smooth, "goals": GOALS,
           "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "blas_threads": BLAS_THREADS,
           "note": "shared machine; load_average is the 1-minute load when each run started", "rows": rows}
    write_result(args, "fem_criteria_footing" + (f"_{args.tag}" if args.tag else "") + ".json", out)


if __name__ == "__main__":
    main()
