"""The compiled per-point return onto a rounded cone against the vectorised one and closed forms."""
import numpy as np
import pytest

import criteria as cr
from fem import smooth_return
from fem.equivalent import Rounded, Scaled, Shifted, value_gradient_hessian
from fem.plane_strain import Elasticity
from fem.return_map import (PLASTIC_THRESHOLD, _smooth_closest_point, _stress_level, lode_direction,
                            smooth_closest_point_vectorised)

ELASTIC_SOIL = Elasticity(young=50e6, poisson=0.3)

#: every section kind, shifted, scaled (Davis) and with cohesion
SURFACES = {
    "VE": Rounded(Shifted(cr.VanEekelen(alpha=0.75, beta=0.6, n=-0.229), 1e3), 500.0),
    "VE_davis": Rounded(Shifted(Scaled(cr.VanEekelen(alpha=0.9399, beta=-0.6, n=-0.229), 0.8), 300.0), 150.0),
    "LD": Rounded(Shifted(cr.LadeDuncan(phi_deg=35.0), 1e3), 500.0),
    "MN_c": Rounded(cr.MatsuokaNakai(phi_deg=35.0, c=10e3), 2e3),
    "DP_compressive_tip": Rounded(cr.DruckerPrager.matched(phi_deg=30.0, variant="plane_strain"), 1e3),
    "DP_davis": Rounded(Shifted(Scaled(cr.DruckerPrager(M=1.2), 0.85), 300.0), 150.0),
}


def plastic_trials(surface, n=1500, seed=0):
    """Plastic trial stresses all around the surface (every sector, tension past the tip) and their stress levels."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-0.5, 2.0, n) * 1e5
    t = p[:, None] + rng.uniform(0.0, 3.0, n)[:, None] * 1e5 * lode_direction(rng.uniform(-180.0, 180.0, n))
    scale = _stress_level(t, None, surface)
    plastic = surface.yield_function(t) > PLASTIC_THRESHOLD * scale
    return t[plastic], scale[plastic]


@pytest.mark.parametrize("name", list(SURFACES))
def test_surface_evaluation_equals_the_criterion(name):
    surface = SURFACES[name]
    par = surface.kernel_parameters()
    t, _ = plastic_trials(surface, 300, seed=1)
    t = np.concatenate([t, np.full((1, 3), 2e4)])  # on the hydrostatic axis
    F, g, H = value_gradient_hessian(surface, t)
    grad, hess = np.empty(3), np.empty((3, 3))
    for x, f_ref, g_ref, H_ref in zip(t, F, g, H):
        f = smooth_return.surface(par, x, grad, hess)
        level = np.abs(x).max()
        assert abs(f - f_ref) <= 1e-12 * level
        np.testing.assert_allclose(grad, g_ref, rtol=0, atol=1e-12 * np.abs(g_ref).max())
        np.testing.assert_allclose(hess, H_ref, rtol=0, atol=1e-9 * np.abs(H_ref).max() + 1e-15 / level)


@pytest.mark.parametrize("name", list(SURFACES))
def test_kernel_equals_the_vectorised_return(name):
    # The same iteration point by point: the same converged stresses and tangents (round-off apart)
    # on trials in every sector, beyond the tip in tension and far outside.
    surface = SURFACES[name]
    t, scale = plastic_trials(surface, seed=5)
    s_ref, A_ref, _, it_ref = smooth_closest_point_vectorised(t, surface, ELASTIC_SOIL, scale)
    s, A, kind, it = _smooth_closest_point(t, surface, ELASTIC_SOIL, scale)
    assert t.shape[0] > 400 and np.all(np.isfinite(s)) and np.all(np.isfinite(A))
    assert np.max(np.abs(s - s_ref).max(axis=1) / scale) < 1e-11
    assert np.max(np.abs(A - A_ref).max(axis=(1, 2))) < 1e-9
    assert it == it_ref
    assert np.max(np.abs(surface.yield_function(s)) / scale) < 1e-12


def test_drucker_prager_closed_form():
    # A cone rounded by 1 mPa returns a trial away from the apex radially in the p–q plane:
    # Δλ = (q_tr − M p_tr)/(3G + K M²), q = q_tr − 3G Δλ, p = p_tr + K M Δλ.
    M = 1.2
    surface = Rounded(cr.DruckerPrager(M=M), 1e-3)
    rng = np.random.default_rng(2)
    p_tr = rng.uniform(2e4, 2e5, 400)
    q_tr = M * p_tr * rng.uniform(1.1, 4.0, 400)
    t = p_tr[:, None] + np.sqrt(2.0 / 3.0) * q_tr[:, None] * lode_direction(rng.uniform(-30.0, 30.0, 400))
    scale = _stress_level(t, None, surface)
    K, G = ELASTIC_SOIL.bulk, ELASTIC_SOIL.shear
    dlam = (q_tr - M * p_tr) / (3.0 * G + K * M * M)
    q, p = q_tr - 3.0 * G * dlam, p_tr + K * M * dlam
    assert np.all(q > 0.0)
    expected = p[:, None] + (q / q_tr)[:, None] * (t - p_tr[:, None])
    s, *_ = _smooth_closest_point(t, surface, ELASTIC_SOIL, scale)
    assert np.max(np.abs(s - expected).max(axis=1) / scale) < 1e-8


def test_a_surface_it_does_not_describe_takes_the_vectorised_return():
    class Proxy:
        smooth = True

        def __init__(self, surface):
            self.attraction = surface.attraction
            self.yield_function, self.gradient, self.hessian = surface.yield_function, surface.gradient, surface.hessian

    surface = SURFACES["LD"]
    t, scale = plastic_trials(surface, 300, seed=7)
    s, *_ = _smooth_closest_point(t, Proxy(surface), ELASTIC_SOIL, scale)
    s_ref, *_ = smooth_closest_point_vectorised(t, surface, ELASTIC_SOIL, scale)
    np.testing.assert_array_equal(s, s_ref)
