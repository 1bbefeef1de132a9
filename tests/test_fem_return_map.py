"""Return mapping alone: on the surface, closest point, consistent tangent, corners and apex."""
import numpy as np
import pytest

import criteria as cr
from criteria.unified_strength import alpha_from_phi
from fem.equivalent import Rounded, RoundedPyramid, Scaled, Shifted
from fem.plane_strain import Elasticity
from fem.return_map import (APEX, EDGE, ELASTIC, FACE, SurfaceGeometry, lode_direction,
                            plane_strain_potential_slope, return_map)
from fem.verify import Tresca

ELASTIC_SOIL = Elasticity(young=50e6, poisson=0.3)

CRITERIA = {
    "MC": cr.MohrCoulomb(phi_deg=30.0),
    "MC_c": cr.MohrCoulomb(phi_deg=20.0, c=10e3),
    "Tresca": Tresca(c=50e3),
    "DP": cr.DruckerPrager.matched(phi_deg=30.0, c=5e3, variant="plane_strain"),
    "UST": cr.UnifiedStrength(alpha1=alpha_from_phi(35.0), alpha2=alpha_from_phi(40.0), B=0.5),
    "VE": cr.VanEekelen(alpha=0.75, beta=0.6, n=-0.229),
    "LD": cr.LadeDuncan(phi_deg=35.0),
    "MN": cr.MatsuokaNakai(phi_deg=35.0, c=10e3),
}
FLOWS = [None, 10.0]


def trial_states(n=1500, p0=1e5, seed=0):
    """Trial stresses all around the surface, in every sector, including tension past the apex."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-0.5, 2.0, n) * p0
    theta = rng.uniform(-180.0, 180.0, n)
    r = rng.uniform(0.0, 3.0, n) * p0
    return p[:, None] + r[:, None] * lode_direction(theta)


@pytest.fixture(scope="module", params=list(CRITERIA))
def criterion(request):
    return CRITERIA[request.param]


@pytest.mark.parametrize("psi", FLOWS)
def test_returned_points_lie_on_the_surface(criterion, psi):
    trial = trial_states()
    res = return_map(trial, criterion, ELASTIC_SOIL, psi)
    scale = np.abs(trial).max(axis=1) + abs(min(SurfaceGeometry.of(criterion).apex, 0.0) if np.isfinite(
        SurfaceGeometry.of(criterion).apex) else 0.0)
    F = criterion.yield_function(res.stress)
    plastic = res.kind != ELASTIC
    assert plastic.sum() > 300 and (~plastic).sum() > 100
    assert np.max(np.abs(F[plastic]) / scale[plastic]) < 1e-10
    assert np.max(F / scale) < 1e-10  # nothing left outside
    np.testing.assert_array_equal(res.stress[~plastic], trial[~plastic])


@pytest.mark.parametrize("psi", FLOWS)
def test_consistent_tangent_matches_finite_differences(criterion, psi):
    trial = trial_states(600, seed=1)
    res = return_map(trial, criterion, ELASTIC_SOIL, psi)
    idx = np.flatnonzero(res.kind != ELASTIC)
    h = 1e-6 * np.abs(trial[idx]).max(axis=1)
    fd = np.zeros((idx.size, 3, 3))
    same_kind = np.ones(idx.size, dtype=bool)
    for j in range(3):
        plus, minus = trial[idx].copy(), trial[idx].copy()
        plus[:, j] += h
        minus[:, j] -= h
        rp, rm = return_map(plus, criterion, ELASTIC_SOIL, psi), return_map(minus, criterion, ELASTIC_SOIL, psi)
        fd[:, :, j] = (rp.stress - rm.stress) / (2.0 * h[:, None])
        same_kind &= (rp.kind == res.kind[idx]) & (rm.kind == res.kind[idx])
    # A central difference straddling a boundary between return regions is not a derivative.
    assert same_kind.mean() > 0.95
    err = np.abs(fd - res.tangent[idx]).max(axis=(1, 2)) / np.maximum(np.abs(fd).max(axis=(1, 2)), 1e-300)
    apex = res.kind[idx] == APEX
    assert np.all(err[same_kind & ~apex] < 1e-6)
    assert np.all(res.tangent[idx][apex] == 0.0) and np.all(np.abs(fd[same_kind & apex]) < 1e-6)


@pytest.mark.parametrize("name", ["MC", "MC_c", "Tresca", "UST", "VE", "MN"])
def test_associated_return_is_the_closest_point(name):
    """No sampled point of the surface is closer (complementary-energy norm) than the return."""
    criterion = CRITERIA[name]
    C = ELASTIC_SOIL.principal_compliance()
    trial = trial_states(25, seed=2)
    res = return_map(trial, criterion, ELASTIC_SOIL, None)
    geometry = SurfaceGeometry.of(criterion)

    def sample(t, p, theta):
        P, TH = np.meshgrid(p, theta)
        X = P[..., None] + np.asarray(criterion.radius(P, TH))[..., None] * lode_direction(TH)
        dX = X - t
        d = np.einsum("...i,ij,...j->...", dX, C, dX)
        i, j = np.unravel_index(np.argmin(d), d.shape)
        return d[i, j], p[j], theta[i]

    for t, s, k in zip(trial, res.stress, res.kind):
        if k == ELASTIC:
            continue
        p_lo = geometry.apex if np.isfinite(geometry.apex) else t.mean() - 5e5
        p = np.linspace(p_lo, max(t.mean(), 0.0) + 4e5, 401)
        theta = np.linspace(-180.0, 180.0, 361)
        _, p0, th0 = sample(t, p, theta)
        dp, dth = p[1] - p[0], theta[1] - theta[0]
        sampled, _, _ = sample(t, np.linspace(max(p0 - 2 * dp, p_lo), p0 + 2 * dp, 201),
                               np.linspace(th0 - 2 * dth, th0 + 2 * dth, 201))
        ours = (s - t) @ C @ (s - t)
        assert ours <= sampled * (1 + 1e-9)


def test_corners_and_apex_are_reached():
    mc = CRITERIA["MC"]
    res = return_map(trial_states(), mc, ELASTIC_SOIL, None)
    counts = np.bincount(res.kind, minlength=4)
    assert counts[FACE] > 0 and counts[EDGE] > 0 and counts[APEX] > 0
    # Past the apex of a cohesionless cone everything goes to zero stress.
    tension = np.array([[-1e4, -2e4, -3e4], [-1e3, -1e3, -1e3]])
    for psi in FLOWS:
        out = return_map(tension, mc, ELASTIC_SOIL, psi)
        assert np.all(out.kind == APEX)
        np.testing.assert_allclose(out.stress, 0.0, atol=1e-9)
    # With cohesion the apex sits at p = −c·cot φ.
    mcc = CRITERIA["MC_c"]
    out = return_map(np.array([[-1e6, -1e6, -1e6]]), mcc, ELASTIC_SOIL, None)
    np.testing.assert_allclose(out.stress, -mcc.attraction, rtol=1e-12)


@pytest.mark.parametrize("name", ["MC", "MC_c", "UST", "UST_shifted"])
def test_apex_points_skip_the_corner_search_with_the_same_result(name):
    """The apex test of a polygonal section marks only points the full search also sends to the
    apex: stresses, tangents and kinds equal to the search over every point, bit for bit."""
    from fem.return_map import _corner_projection, _meridian_point

    surface = Shifted(CRITERIA["UST"], 500.0) if name == "UST_shifted" else CRITERIA[name]
    geometry = SurfaceGeometry.of(surface)
    C = ELASTIC_SOIL.principal_compliance()
    # trials all around the apex, half of them past it in tension
    ts = -np.sort(-(trial_states(n=600, p0=2e4, seed=4) - 1.2e4 + geometry.apex), axis=1)
    scale = np.abs(ts).max(axis=1) + abs(geometry.apex)
    fast = _corner_projection(ts, C, geometry, scale, ELASTIC_SOIL)
    full = _corner_projection(ts, C, geometry, scale, ELASTIC_SOIL, apex_test=False)
    for a, b in zip(fast[:3], full[:3]):
        np.testing.assert_array_equal(a, b)
    assert np.count_nonzero(fast[2] == APEX) > 30  # the sample reaches the apex region
    # and the test is not vacuous: points just inside a face's apex cone are not taken for apex
    _, p, _, _ = _meridian_point(ts, C, geometry, np.zeros(len(ts)), scale, clamp=False)
    assert np.any((p > geometry.apex) & (full[2] == EDGE))


def test_edge_points_have_two_equal_principal_stresses():
    res = return_map(trial_states(), CRITERIA["MC"], ELASTIC_SOIL, None)
    s = -np.sort(-res.stress[res.kind == EDGE], axis=1)
    gaps = np.minimum(s[:, 0] - s[:, 1], s[:, 1] - s[:, 2])
    assert np.all(gaps <= 1e-9 * np.abs(s).max(axis=1))


@pytest.mark.parametrize("surface", [CRITERIA["MC"], CRITERIA["MC_c"], Shifted(cr.MohrCoulomb(phi_deg=41.0), 300.0)],
                         ids=["MC", "MC_c", "MC_shifted"])
def test_mohr_coulomb_closed_form_equals_the_multi_surface_return(surface):
    # Mohr–Coulomb takes the closed-form return; the general one (face Newton, corner search)
    # must give the same stresses, tangents and kinds on trials in every sector and past the apex.
    from fem.return_map import _closest_point, _stress_level, mohr_coulomb_of

    assert mohr_coulomb_of(surface) is not None
    geometry = SurfaceGeometry.of(surface)
    t = trial_states(4000, seed=4)
    scale = _stress_level(t, geometry, surface)
    t, scale = t[surface.yield_function(t) > 1e-12 * scale], scale[surface.yield_function(t) > 1e-12 * scale]
    general = _closest_point(t, surface, ELASTIC_SOIL, geometry, scale)
    closed = return_map(t, surface, ELASTIC_SOIL, None)
    assert set(np.unique(closed.kind)) == {FACE, EDGE, APEX}
    np.testing.assert_array_equal(closed.kind, general[2])
    assert np.max(np.abs(closed.stress - general[0]).max(axis=1) / scale) < 1e-12
    assert np.max(np.abs(closed.tangent - general[1])) < 1e-9


@pytest.mark.parametrize("psi", FLOWS)
def test_return_commutes_with_permutations(psi):
    trial = trial_states(300, seed=3)
    for name in ("MC", "UST", "VE"):
        a = return_map(trial, CRITERIA[name], ELASTIC_SOIL, psi).stress
        b = return_map(trial[:, [2, 0, 1]], CRITERIA[name], ELASTIC_SOIL, psi).stress
        np.testing.assert_allclose(b, a[:, [2, 0, 1]], rtol=1e-9, atol=1e-6)


def test_drucker_prager_potential_keeps_lode_angle_and_dilates():
    trial = trial_states(500, seed=4)
    psi = 10.0
    res = return_map(trial, CRITERIA["UST"], ELASTIC_SOIL, psi)
    face = res.kind == FACE
    s_tr = trial[face] - trial[face].mean(axis=1, keepdims=True)
    s = res.stress[face] - res.stress[face].mean(axis=1, keepdims=True)
    cos = np.einsum("ni,ni->n", s, s_tr) / (np.linalg.norm(s, axis=1) * np.linalg.norm(s_tr, axis=1))
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)
    # Plastic strain C(σ_tr − σ) has the volumetric/deviatoric ratio of the potential q − M_ψ p.
    C = ELASTIC_SOIL.principal_compliance()
    deps = (trial[face] - res.stress[face]) @ C.T
    vol = deps.sum(axis=1)
    dev = np.linalg.norm(deps - vol[:, None] / 3.0, axis=1)
    m_psi = plane_strain_potential_slope(psi)
    # m = 3/(2q) s − (M_ψ/3) 1: tr m = −M_ψ, |dev m| = √(3/2)
    np.testing.assert_allclose(-vol / dev, m_psi / np.sqrt(1.5), rtol=1e-8)


def test_plane_strain_potential_slope_matches_dilatancy():
    """With no out-of-plane plastic strain, the in-plane dilatancy angle of q − M_ψ p is ψ."""
    for psi in (0.0, 5.0, 20.0, 40.0):
        m = plane_strain_potential_slope(psi)
        # flow m = 3/(2q) s − M/3 1 with m_zz = 0 → s_zz = 2 q M/9; in-plane sin ψ = −ε_v/(ε1 − ε3)
        q = 1.0
        sz = 2.0 * q * m / 9.0
        d = np.sqrt((q * q - 2.25 * sz * sz) / 3.0)
        s1, s3 = -sz / 2 + d, -sz / 2 - d
        e1, e3 = 1.5 * s1 / q - m / 3, 1.5 * s3 / q - m / 3
        assert np.isclose(-(e1 + e3) / (e1 - e3), np.sin(np.radians(psi)), atol=1e-12)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="trial"):
        return_map(np.zeros((4, 2)), CRITERIA["MC"], ELASTIC_SOIL)


ROUNDED = {
    "VE": Rounded(Shifted(CRITERIA["VE"], 1e3), 500.0),
    "LD": Rounded(Shifted(CRITERIA["LD"], 1e3), 500.0),
    "MN_c": Rounded(CRITERIA["MN"], 2e3),
    "DP_compressive_tip": Rounded(cr.DruckerPrager.matched(phi_deg=30.0, variant="plane_strain"), 1e3),
}


@pytest.mark.parametrize("name", list(ROUNDED))
def test_smooth_return_on_a_rounded_cone(name):
    # One face everywhere: every plastic point, including those beyond the tip in tension, is
    # returned onto the surface by the face Newton, its tangent is the derivative of the return,
    # and no sampled surface point is closer.
    surface = ROUNDED[name]
    trial = trial_states(600, seed=3)
    res = return_map(trial, surface, ELASTIC_SOIL, None)
    plastic = res.kind != ELASTIC
    assert plastic.sum() > 200 and set(np.unique(res.kind[plastic])) == {FACE}
    scale = np.abs(trial).max(axis=1) + 1e3
    F = surface.yield_function(res.stress)
    assert np.max(np.abs(F[plastic]) / scale[plastic]) < 1e-10 and np.max(F / scale) < 1e-10
    idx = np.flatnonzero(plastic)
    h = 1e-6 * np.abs(trial[idx]).max(axis=1)
    fd = np.zeros((idx.size, 3, 3))
    for j in range(3):
        plus, minus = trial[idx].copy(), trial[idx].copy()
        plus[:, j] += h
        minus[:, j] -= h
        fd[:, :, j] = (return_map(plus, surface, ELASTIC_SOIL).stress
                       - return_map(minus, surface, ELASTIC_SOIL).stress) / (2.0 * h[:, None])
    err = np.abs(fd - res.tangent[idx]).max(axis=(1, 2)) / np.abs(fd).max(axis=(1, 2))
    assert np.quantile(err, 0.99) < 1e-5 and np.all(np.abs(res.tangent[idx]).max(axis=(1, 2)) > 1e-6)
    C = ELASTIC_SOIL.principal_compliance()
    tip = -surface.attraction
    for t, s in zip(trial[idx][:25], res.stress[idx][:25]):
        P, TH = np.meshgrid(np.linspace(tip, max(t.mean(), 0.0) + 4e5, 801), np.linspace(-180.0, 180.0, 721))
        X = P[..., None] + np.nan_to_num(np.asarray(surface.radius(P, TH)))[..., None] * lode_direction(TH)
        d = np.einsum("...i,ij,...j->...", X - t, C, X - t)
        assert (s - t) @ C @ (s - t) <= d.min() * (1 + 1e-6)


#: UST with its kink inside the sector: sharp apex shifted by 1 kPa and rounded by δ = 500 Pa, and
#: its Davis equivalent (a scaled section) rounded likewise.
PYRAMIDS = {
    "UST": RoundedPyramid(Shifted(CRITERIA["UST"], 1e3), 500.0),
    "UST_davis": RoundedPyramid(Shifted(Scaled(cr.UnifiedStrength(alpha1=4.171, alpha2=5.227, B=0.54), 0.8), 1e3), 500.0),
}


def near_tip_states(surface, n=300, seed=5):
    """Trials a few δ from the tip of a rounded surface, in every sector: the points next to a footing edge."""
    rng = np.random.default_rng(seed)
    tip = -surface.attraction
    p = tip + rng.uniform(-2.0, 6.0, n) * surface.delta
    r = rng.uniform(0.0, 12.0, n) * surface.delta
    return p[:, None] + r[:, None] * lode_direction(rng.uniform(-180.0, 180.0, n))


def _central_differences(trial, surface, h):
    fd = np.zeros((trial.shape[0], 3, 3))
    for j in range(3):
        plus, minus = trial.copy(), trial.copy()
        plus[:, j] += h
        minus[:, j] -= h
        fd[:, :, j] = (return_map(plus, surface, ELASTIC_SOIL).stress
                       - return_map(minus, surface, ELASTIC_SOIL).stress) / (2.0 * h[:, None])
    return fd


@pytest.mark.parametrize("name", list(PYRAMIDS))
def test_rounded_pyramid_return(name):
    # On the surface after return; faces and the kink both reached; the tangent is the derivative of
    # the return at face, kink and near-tip states, and nowhere zero; no sampled surface point is closer.
    surface = PYRAMIDS[name]
    trial = np.concatenate([trial_states(600, seed=3), near_tip_states(surface)])
    res = return_map(trial, surface, ELASTIC_SOIL, None)
    plastic = res.kind != ELASTIC
    scale = np.abs(trial).max(axis=1) + 1e3
    F = surface.yield_function(res.stress)
    assert np.max(np.abs(F[plastic]) / scale[plastic]) < 1e-12 and np.max(F / scale) < 1e-12
    assert set(np.unique(res.kind[plastic])) == {FACE, EDGE}
    near_tip = np.zeros(trial.shape[0], dtype=bool)
    near_tip[600:] = True
    idx = np.flatnonzero(plastic)
    fd = _central_differences(trial[idx], surface, 1e-7 * np.abs(trial[idx]).max(axis=1))
    err = np.abs(fd - res.tangent[idx]).max(axis=(1, 2)) / np.abs(fd).max(axis=(1, 2))
    for kind in (FACE, EDGE):
        for where in (near_tip[idx], ~near_tip[idx]):
            sel = (res.kind[idx] == kind) & where
            assert sel.sum() >= 20, (kind, sel.sum())
            # a difference straddling a face/corner boundary is no derivative: 98 % within 1e-6
            assert np.quantile(err[sel], 0.98) < 1e-6, (kind, np.sort(err[sel])[-5:])
    assert np.all(np.abs(res.tangent[idx]).max(axis=(1, 2)) > 1e-3)
    C = ELASTIC_SOIL.principal_compliance()
    tip = -surface.attraction
    for t, s in zip(trial[idx][::60], res.stress[idx][::60]):
        P, TH = np.meshgrid(tip + np.geomspace(1e-3, max(t.mean() - tip, 0.0) + 4e5, 600) - 1e-3,
                            np.linspace(-180.0, 180.0, 721))
        X = P[..., None] + np.nan_to_num(np.asarray(surface.radius(P, TH)))[..., None] * lode_direction(TH)
        d = np.einsum("...i,ij,...j->...", X - t, C, X - t)
        assert (s - t) @ C @ (s - t) <= d.min() * (1 + 1e-6)


@pytest.mark.parametrize("name", list(PYRAMIDS))
def test_rounded_pyramid_commutes_with_permutations(name):
    surface = PYRAMIDS[name]
    trial = np.concatenate([trial_states(300, seed=4), near_tip_states(surface, 100, seed=6)])
    a = return_map(trial, surface, ELASTIC_SOIL)
    for perm in ([2, 0, 1], [1, 0, 2], [0, 2, 1]):
        b = return_map(trial[:, perm], surface, ELASTIC_SOIL)
        np.testing.assert_allclose(b.stress, a.stress[:, perm], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(b.tangent, a.tangent[:, perm][:, :, perm], rtol=1e-9, atol=1e-9)


def test_rounded_pyramid_tends_to_the_sharp_multi_surface_return():
    # Two independent algorithms: the one-dimensional problem in p̃ with δ → 0 against the face
    # Newton + meridian-line corner search of the sharp UST (faces, kink and meridian edges).
    sharp = Shifted(CRITERIA["UST"], 1e3)
    trial = trial_states(1500, seed=7)
    a = return_map(trial, sharp, ELASTIC_SOIL)
    b = return_map(trial, RoundedPyramid(sharp, 1e-6), ELASTIC_SOIL)
    away = a.kind != APEX
    assert np.sum(a.kind == EDGE) > 100 and np.sum(a.kind == FACE) > 100
    np.testing.assert_allclose(b.stress[away], a.stress[away], rtol=0, atol=1e-9 * np.abs(trial).max())
    np.testing.assert_array_equal(b.kind[away], a.kind[away])
    # Where the sharp return took the apex, the rounded one is at it or on the surface just beside
    # it and never farther from the trial (the meridian-line search clamps at the apex).
    C = ELASTIC_SOIL.principal_compliance()
    da = np.einsum("ni,ij,nj->n", a.stress - trial, C, a.stress - trial)
    db = np.einsum("ni,ij,nj->n", b.stress - trial, C, b.stress - trial)
    assert np.all(db[~away] <= da[~away] * (1 + 1e-9)) and np.sum(~away) > 20
    assert np.all(np.abs(b.stress[~away] + 1e3) < 200.0)
