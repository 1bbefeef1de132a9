"""Return mapping of the rounded smooth cones: the compiled per-point kernel against the vectorised return.

A short own run of a verification case (level 0) records the trial stresses of its stress
updates; the last recorded plastic ones are then returned by both, alternately, in this one
process: :func:`fem.return_map._smooth_closest_point` (the kernel of :mod:`fem.smooth_return`)
and :func:`fem.return_map.smooth_closest_point_vectorised` (its oracle). The stresses must agree
to 1e-11 of the stress level and the tangents to 1e-9; the figure is the CPU-time ratio, which
the load of a shared machine affects little because both halves run interleaved.

    python -m benchmarks.return_map_speed [--cases ve_seed_shape_surcharge,lade_duncan_surcharge]
        [--increments 8] [--calls 30] [--repeat 3] [--out DIR] [--smoke]
"""
from __future__ import annotations

from benchmarks.blas_one_thread import BLAS_THREADS
import math
import os
import time

import numpy as np

import fem.material as material
from benchmarks.harness import argument_parser, write_result
from fem import verify
from fem.limit import run
from fem.mesh import footing_mesh
from fem.return_map import (PLASTIC_THRESHOLD, _smooth_closest_point, _stress_level,
                            smooth_closest_point_vectorised)


def recorded_trials(case_name: str, increments: int):
    """(criterion, trial stresses of each stress update) of a short own run of a verification case."""
    case = next(c for c in verify.CASES if c.name == case_name)
    surface = verify.case_criterion(case)
    extent = max(case.phi_deg, verify._phi_ps(lambda: surface))
    h_edge = footing_mesh(verify.WIDTH, 0, None, phi_deg=extent).h_edge
    trials, criteria = [], []
    original = material.return_map

    def record(trial, criterion, elasticity, dilatancy_deg, geometry):
        trials.append(trial.copy())
        criteria.append(criterion)
        return original(trial, criterion, elasticity, dilatancy_deg, geometry)

    material.return_map = record
    try:
        run("own", surface, verify.ELASTIC, None, h_edge, width=verify.WIDTH, gamma=case.gamma,
            surcharge=case.surcharge, rough=case.rough, K0=1.0 - math.sin(math.radians(case.phi_deg)),
            mesh_level=0, extent_phi_deg=extent, max_settlement=0.5, max_increments=increments)
    finally:
        material.return_map = original
    return criteria[-1], trials


def main(argv=None):
    parser = argument_parser(__doc__)
    parser.add_argument("--cases", default="ve_seed_shape_surcharge,lade_duncan_surcharge")
    parser.add_argument("--increments", type=int, default=8)
    parser.add_argument("--calls", type=int, default=30)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    if args.smoke:
        args.cases, args.increments, args.calls, args.repeat = "ve_seed_shape_surcharge", 1, 2, 1
    load = os.getloadavg()[0]
    rows = {}
    for name in args.cases.split(","):
        criterion, trials = recorded_trials(name, args.increments)
        sample = []
        for trial in trials[-args.calls:]:
            scale = _stress_level(trial, None, criterion)
            plastic = criterion.yield_function(trial) > PLASTIC_THRESHOLD * scale
            sample.append((trial[plastic], scale[plastic]))
        kernel_s = vectorised_s = 0.0
        worst_stress = worst_tangent = 0.0
        _smooth_closest_point(sample[0][0], criterion, verify.ELASTIC, sample[0][1])  # load the compiled code
        for _ in range(args.repeat):
            for t, scale in sample:
                t0 = time.process_time()
                a = _smooth_closest_point(t, criterion, verify.ELASTIC, scale)
                kernel_s += time.process_time() - t0
                t0 = time.process_time()
                b = smooth_closest_point_vectorised(t, criterion, verify.ELASTIC, scale)
                vectorised_s += time.process_time() - t0
                worst_stress = max(worst_stress, float(np.max(np.abs(a[0] - b[0]).max(axis=1) / scale, initial=0.0)))
                worst_tangent = max(worst_tangent, float(np.max(np.abs(a[1] - b[1]), initial=0.0)))
        if not (worst_stress < 1e-11 and worst_tangent < 1e-9):
            raise AssertionError(f"{name}: kernel and vectorised return differ (stress {worst_stress:.3g} of the "
                                 f"stress level, tangent {worst_tangent:.3g})")
        plastic = float(np.mean([t.shape[0] for t, _ in sample]))
        rows[name] = {"criterion": criterion.name, "calls": len(sample), "repeat": args.repeat,
                      "points": int(trials[-1].shape[0]), "plastic_points": plastic,
                      "kernel_cpu_s": kernel_s, "vectorised_cpu_s": vectorised_s,
                      "ratio": kernel_s / vectorised_s, "max_stress_difference": worst_stress,
                      "max_tangent_difference": worst_tangent}
        print(f"{name:<28}{criterion.name:>4}  {len(sample)}×{args.repeat} returns of ~{plastic:.0f} plastic of "
              f"{trials[-1].shape[0]} points: kernel {kernel_s:.3f} s, vectorised {vectorised_s:.2f} s CPU, "
              f"ratio {kernel_s / vectorised_s:.3f}; stresses within {worst_stress:.1e} of the stress level  "
              f"(load {load:.1f})")
    write_result(args, "return_map_speed.json", {"cases": rows, "load_average": load, "blas_threads": BLAS_THREADS})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
