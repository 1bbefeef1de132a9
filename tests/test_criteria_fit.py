import numpy as np
import pytest

import criteria as C
from criteria import invariants as inv
from criteria.errors import CriterionParameterError, InsufficientPointsError
from criteria.fit import (FitError, fit_all, fit_criterion, fit_ust_reference, parametrisation,
                          relative_residuals, select_criterion)
from criteria.points import FailurePoints


def points_on(crit, n=24, seed=0, p_range=(1e5, 5e5), corners=(-30.0, 30.0, 0.0), noise=0.0):
    rng = np.random.default_rng(seed)
    p = rng.uniform(*p_range, n)
    theta = rng.uniform(-30, 30, n)
    theta[: len(corners)] = corners
    r = crit.radius(p, theta) * (1 + noise * rng.standard_normal(n))
    s = inv.principal_stresses(p, theta, r=r)
    return FailurePoints.from_principal(rng.permuted(s, axis=1), source="synthetic")


TRUTHS = [
    C.MohrCoulomb(phi_deg=33.0),
    C.MohrCoulomb(phi_deg=28.0, c=20e3),
    C.DruckerPrager(M=1.3),
    C.DruckerPrager.matched(phi_deg=30.0, c=15e3, variant="extension"),
    C.UnifiedStrength(alpha1=4.158, alpha2=5.278, B=0.5),
    C.UnifiedStrength(alpha1=4.5, alpha2=3.2, B=0.6),
    C.UnifiedStrength(alpha1=3.4, alpha2=3.9, B=0.8, c=10e3),
    C.VanEekelen(alpha=0.985, beta=-0.85, n=-0.123),
    C.VanEekelen(alpha=0.9, beta=0.6, n=-0.229),
    C.VanEekelen(alpha=0.95, beta=0.4, n=-0.3, c=10e3),
    C.LadeDuncan(phi_deg=35.0),
    C.LadeDuncan(phi_deg=30.0, c=10e3),
    C.MatsuokaNakai(phi_deg=31.0),
]


@pytest.mark.parametrize("truth", TRUTHS, ids=[f"{t.name}-{i}" for i, t in enumerate(TRUTHS)])
def test_round_trip_recovers_generating_parameters(truth):
    pts = points_on(truth, p_range=(2e5, 6e5))
    res = fit_criterion(truth.name, pts, fit_cohesion=truth.params()["c" if "c" in truth.params() else "k"] > 0)
    got, want = res.criterion.params(), truth.params()
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-6, abs=1e-6 * (1.0 if key not in ("c", "k") else 1e5)), key
    assert res.rms_rel < 1e-9 and res.n_points == pts.n


def test_ust_reference_procedure_recovers_parameters_and_reference_values():
    truth = C.UnifiedStrength(alpha1=4.158, alpha2=5.278, B=0.5)
    res = fit_ust_reference(points_on(truth))
    assert res.method == "reference" and res.n_fitted == 3
    for key in ("alpha1", "alpha2", "B"):
        assert res.criterion.params()[key] == pytest.approx(truth.params()[key], rel=1e-6)
    assert res.criterion.M_compression == pytest.approx(1.54, abs=0.005)
    assert res.criterion.M_extension == pytest.approx(1.11, abs=0.005)
    with_c = C.UnifiedStrength(alpha1=3.4, alpha2=3.9, B=0.8, c=10e3)
    pts = points_on(with_c, n=30, corners=(-30.0, -30.0, -30.0, 30.0, 30.0))
    res = fit_ust_reference(pts, fit_cohesion=True)
    assert res.criterion.c == pytest.approx(10e3, rel=1e-6)
    assert res.criterion.B == pytest.approx(0.8, rel=1e-6)


def test_ust_reference_needs_both_corners():
    pts = points_on(C.UnifiedStrength(alpha1=4.0, alpha2=4.5, B=0.5), corners=(-30.0, 0.0))
    pts = pts.subset(np.abs(pts.lode_angle - 30.0) > 1.0)
    with pytest.raises(InsufficientPointsError, match=r"b = 1 \(theta = \+30 deg\).*found none"):
        fit_ust_reference(pts)


def _ve_grid_optimum(points, steps=61):
    """Brute-force oracle: the least RMS relative error of VE over a (n, t) grid of its whole
    parameter box, with the scale α solved exactly (r is proportional to α, so the relative
    residual is α·g − 1 and the best α is Σg/Σg²). A grid can only miss the optimum, never beat it."""
    m = parametrisation("VE")
    best = np.inf
    for n in np.linspace(m.lower[1], m.upper[1], steps):
        for t in np.linspace(m.lower[2], m.upper[2], steps):
            try:
                g = relative_residuals(m.build(np.array([1.0, n, t]), 0.0), points) + 1.0
            except (CriterionParameterError, ValueError):
                continue
            alpha = np.clip(g.sum() / (g * g).sum(), m.lower[0], m.upper[0])
            best = min(best, float(np.sqrt(np.mean((alpha * g - 1.0) ** 2))))
    return best


def test_asymmetric_data_both_ways():
    """Extension friction angle below or above compression: UST and VE recover both corner
    angles, UST fits both equally well, and VE reaches its global optimum in both (for 38°/32° that
    optimum lies on VE's convexity limit, so VE's error there is about twice the other's: the
    shape's limit, not the fit's)."""
    theta = np.linspace(-30, 30, 13)
    w = (theta + 30) / 60
    rng = np.random.default_rng(4)
    p = rng.uniform(1e5, 4e5, theta.size)
    noise = 1 + 0.005 * rng.standard_normal(theta.size)
    rms = {}
    for phi_c, phi_e in ((38.0, 32.0), (32.0, 38.0)):
        # smooth data: a blend of two Matsuoka-Nakai sections with the two corner angles
        rho = ((1 - w) * C.MatsuokaNakai(phi_deg=phi_c).radius_ratio(theta)
               + w * C.MatsuokaNakai(phi_deg=phi_e).radius_ratio(theta))
        pts = FailurePoints.from_principal(inv.principal_stresses(p, theta, r=rho * p * noise))
        for name in ("UST", "VE"):
            res = fit_criterion(name, pts)
            rms[name, phi_c > phi_e] = res.rms_rel
            fc, fe = res.criterion.friction_angle(-30.0), res.criterion.friction_angle(30.0)
            assert (fe < fc) == (phi_e < phi_c), name
            assert fc == pytest.approx(phi_c, abs=1.5) and fe == pytest.approx(phi_e, abs=1.5), name
        assert rms["VE", phi_c > phi_e] <= _ve_grid_optimum(pts) * (1 + 1e-9)
    a, b = rms["UST", True], rms["UST", False]
    assert max(a, b) < 0.02 and max(a, b) / min(a, b) < 2.0, (a, b)
    assert max(rms["VE", True], rms["VE", False]) < 0.02


def test_ve_fit_stays_in_convex_region():
    # data wanting a very strong compression/extension contrast: the fit ends on the boundary, convex
    theta = np.linspace(-30, 30, 13)
    rho = C.MohrCoulomb(phi_deg=45).radius_ratio(theta) * np.where(theta > 0, 0.8, 1.0)
    pts = FailurePoints.from_principal(inv.principal_stresses(2e5, theta, r=rho * 2e5))
    res = fit_criterion("VE", pts)
    assert res.criterion.convexity_margin() >= -1e-9


def test_information_criteria_and_selection():
    truth = C.VanEekelen(alpha=0.985, beta=-0.85, n=-0.123)
    pts = points_on(truth, n=20, noise=0.002, seed=3)
    results = fit_all(pts, ["MC", "DP", "UST", "VE", "LD", "MN"])
    r = results["VE"]
    rss = np.sum(r.residuals**2)
    assert r.aic == pytest.approx(20 * np.log(rss / 20) + 2 * 3)
    assert r.aicc == pytest.approx(r.aic + 2 * 3 * 4 / (20 - 3 - 1))
    assert r.bic == pytest.approx(20 * np.log(rss / 20) + 3 * np.log(20))
    np.testing.assert_allclose(r.residuals, relative_residuals(r.criterion, pts))
    assert r.rms_rel == pytest.approx(np.sqrt(np.mean(r.residuals**2)))
    sel = select_criterion(results, candidates=("MC", "DP", "UST", "VE"))
    assert sel.chosen == "VE" and sel.by == "aicc"
    assert sel.reason.startswith("VE has the lowest AICc") and sel.reason.endswith(".")
    assert [n for n, _ in sel.ranking][0] == "VE" and "LD" not in dict(sel.ranking)
    forced = select_criterion(results, candidates=("MC", "DP", "UST", "VE"), override="MC")
    assert forced.chosen == "MC" and forced.by == "user" and "best would be VE" in forced.reason


def test_exact_ties_go_to_fewer_parameters():
    # MC data: MC, UST (B = 0, α1 = α2) both fit exactly; MC has fewer parameters
    pts = points_on(C.MohrCoulomb(phi_deg=33.0))
    results = fit_all(pts, ["MC", "UST"])
    assert results["UST"].rms_rel < 1e-6
    assert select_criterion(results, candidates=("MC", "UST")).chosen == "MC"


def test_too_few_points_are_refused_with_the_source():
    pts = points_on(C.MohrCoulomb(phi_deg=33.0), n=3)
    two = pts.subset([True, True, False])
    with pytest.raises(InsufficientPointsError, match="synthetic: 2 failure point.*3 parameters of VE"):
        fit_criterion("VE", two)
    same_angle = FailurePoints.from_principal([[3e5, 1e5, 1e5], [6e5, 2e5, 2e5], [4e5, 1.5e5, 1.5e5]], source="f.csv")
    with pytest.raises(InsufficientPointsError, match="f.csv: failure points at 1 distinct Lode angle"):
        fit_criterion("UST", same_angle)
    with pytest.raises(InsufficientPointsError, match="one mean stress"):
        fit_criterion("MC", FailurePoints.from_principal([[3e5, 1e5, 1e5], [3e5, 1.5e5, 0.5e5]]), fit_cohesion=True)
    fit_criterion("MC", same_angle.subset([True, False, False]))  # one point fixes one angle


def test_selection_needs_a_fem_criterion():
    pts = points_on(C.MohrCoulomb(phi_deg=33.0))
    with pytest.raises(FitError, match="none of the criteria the FEM supports"):
        select_criterion(fit_all(pts, ["LD"]), candidates=("MC", "DP", "UST", "VE"))


def test_fit_is_no_worse_than_a_brute_force_grid():
    """Oracle: the bounded least-squares optimum beats the best point of a dense parameter grid."""
    pts = points_on(C.VanEekelen(alpha=0.985, beta=-0.85, n=-0.123), n=15, noise=0.02, seed=7)
    cost = lambda c: float(np.sum(relative_residuals(c, pts) ** 2))  # noqa: E731
    mc = fit_criterion("MC", pts)
    grid = min(cost(C.MohrCoulomb(phi_deg=phi)) for phi in np.linspace(20, 50, 3001))
    assert cost(mc.criterion) <= grid * (1 + 1e-9)
    ust = fit_criterion("UST", pts)
    best = np.inf
    for a1 in np.linspace(3.0, 6.0, 21):
        for a2 in np.linspace(3.0, 7.0, 21):
            for B in np.linspace(0.0, 1.0, 11):
                try:
                    best = min(best, cost(C.UnifiedStrength(alpha1=a1, alpha2=a2, B=B)))
                except ValueError:
                    continue
    assert cost(ust.criterion) <= best * (1 + 1e-9)


def test_aicc_undefined_falls_back_to_aic_and_says_so():
    pts = points_on(C.VanEekelen(alpha=0.985, beta=-0.85, n=-0.123), n=4, noise=0.01, corners=(-30.0, 30.0, 0.0, 10.0))
    results = fit_all(pts, ["MC", "VE"])
    assert results["VE"].aicc is None and results["MC"].aicc is not None
    sel = select_criterion(results, candidates=("MC", "VE"))
    assert sel.by == "aic" and "AICc undefined" in sel.reason
