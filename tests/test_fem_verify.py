"""Verification cases at the coarse level: Prandtl, Prandtl–Reissner, N_q, N_γ (Martin 2005)."""
import math

import numpy as np
import pytest

from fem.verify import CASES, prandtl_nc, prandtl_nq, run_cases

KEYS = {"name", "computed", "closed_form", "rel_error", "elements", "dofs", "newton_iterations", "seconds"}


def test_closed_forms():
    assert prandtl_nc(0.0) == pytest.approx(2 + math.pi)
    assert prandtl_nq(30.0) == pytest.approx(18.401, rel=1e-4)
    assert prandtl_nc(30.0) == pytest.approx(30.140, rel=1e-4)
    assert prandtl_nc(20.0) == pytest.approx(14.835, rel=1e-4)
    assert prandtl_nc(1e-6) == pytest.approx(2 + math.pi, rel=1e-5)


#: P2 displacement elements over-predict N_γ of the rough footing most (its mechanism reaches far
#: beside the footing, and the apex shift at the stress-free ground changes N_γ itself, fem/README.md):
#: its 5 % check runs at the default level 2 and the level-0 result checks the convergence.
NGAMMA = "self_weight_phi30_rough"
NGAMMA_LEVEL = 2


@pytest.fixture(scope="module")
def results():
    return {r["name"]: r for r in run_cases(level=0)}


@pytest.fixture(scope="module")
def ngamma_fine():
    return run_cases(level=NGAMMA_LEVEL, names=(NGAMMA,))[0]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case_within_tolerance(results, ngamma_fine, case):
    r = ngamma_fine if case.name == NGAMMA else results[case.name]
    assert KEYS <= set(r)
    assert r["limit_reached"]
    assert abs(r["rel_error"]) <= case.tolerance, r
    # displacement FE overestimates collapse loads
    assert r["rel_error"] > -0.005


def test_ngamma_error_falls_with_the_mesh(results, ngamma_fine):
    coarse = results[NGAMMA]
    assert coarse["apex_shift"] > ngamma_fine["apex_shift"] > 0.0  # 2γ·h_edge: vanishes with the mesh
    assert 0.0 < ngamma_fine["rel_error"] < coarse["rel_error"]


def test_unknown_case_is_rejected():
    with pytest.raises(ValueError, match="unknown"):
        run_cases(0, names=("nope",))


def _largest_ratio_over_b(criterion, sigma3=1e5, points=2001):
    """φ (deg) from the largest σ1/σ3 at failure over b = (σ2 − σ3)/(σ1 − σ3), by bisection on σ1
    (all b at once)."""
    b = np.linspace(0.0, 1.0, points)
    lo, hi = np.full(points, sigma3), np.full(points, 100.0 * sigma3)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        s = np.stack([mid, sigma3 + b * (mid - sigma3), np.full(points, sigma3)], axis=1)
        inside = criterion.yield_function(s) < 0.0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    best = lo.max() / sigma3
    return math.degrees(math.asin((best - 1.0) / (best + 1.0)))


#: The Lode-dependent cases, each analysed with its own return mapping and cross-checked by the
#: plane-strain Mohr-Coulomb equivalent (associated flow: the same collapse load in plane strain).
LODE_DEPENDENT = ["ve_seed_shape_surcharge", "ust_general_surcharge", "lade_duncan_surcharge",
                  "matsuoka_nakai_surcharge"]


@pytest.mark.parametrize("name", LODE_DEPENDENT)
def test_own_run_and_plane_strain_equivalent_agree(results, name):
    r = results[name]
    assert r["limit_reached"] and np.isfinite(r["equivalent_capacity"])
    assert abs(r["computed"] / r["equivalent_capacity"] - 1.0) <= 0.02, r


@pytest.mark.parametrize("name", LODE_DEPENDENT)
def test_plane_strain_closed_form_uses_the_largest_stress_ratio_over_b(name):
    # The closed form q0·N_q(φ_ps) of a Lode-dependent case, with φ_ps recomputed here by brute
    # force: at a plane-strain collapse σ2 takes the value that maximises σ1/σ3.
    case = next(c for c in CASES if c.name == name)
    phi = _largest_ratio_over_b(case.make())
    assert case.closed_form == pytest.approx(case.surcharge * prandtl_nq(phi), rel=2e-4)
