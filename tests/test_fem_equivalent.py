"""Derived surfaces of the limit-load analysis: apex shift, Davis's equivalent, plane-strain angle."""
import math

import numpy as np
import pytest

import criteria as cr
from criteria.unified_strength import alpha_from_phi
from fem.equivalent import (Rounded, RoundedPyramid, Scaled, Shifted, davis_angle, davis_equivalent,
                            plane_strain_friction_angle, potential_lode_angle)
from fem.footing import analyse_footing
from fem.material import SoilModel
from fem.plane_strain import Elasticity
from fem.limit import apex_shift, limit_load, prandtl_nq

VE = cr.VanEekelen(alpha=1.016849, beta=-0.559219, n=-0.259743)  # the Chende fit of a default run
UST = cr.UnifiedStrength(alpha1=alpha_from_phi(35.0), alpha2=alpha_from_phi(40.0), B=0.5)
RNG = np.random.default_rng(7)
STATES = RNG.uniform(50e3, 400e3, size=(40, 3))


def test_davis_angle_limits():
    assert davis_angle(35.0, 35.0) == pytest.approx(35.0)  # associated: no reduction
    assert davis_angle(35.0, 0.0) == pytest.approx(math.degrees(math.atan(math.sin(math.radians(35.0)))))
    assert davis_angle(40.0, 5.0) < davis_angle(40.0, 10.0) < 40.0


def test_potential_lode_angle():
    assert potential_lode_angle(0.0) == pytest.approx(0.0, abs=1e-12)  # ψ = 0: pure shear, b = 1/2
    theta = potential_lode_angle(20.0)
    # at that Lode angle the DP potential has ∂G/∂σ2 = 0: s2 = 2 M q / 9
    from criteria.invariants import principal_stresses
    from fem.return_map import plane_strain_potential_slope
    s = principal_stresses(np.array(100e3), theta, r=np.array(50e3))
    dev = s - s.mean()
    q = math.sqrt(1.5) * np.linalg.norm(dev)
    assert dev[1] == pytest.approx(2.0 * plane_strain_potential_slope(20.0) * q / 9.0, rel=1e-9)


@pytest.mark.parametrize("phi", [20.0, 35.0, 45.0])
def test_mohr_coulomb_plane_strain_angle_is_its_angle(phi):
    mc = cr.MohrCoulomb(phi_deg=phi)
    assert plane_strain_friction_angle(mc)[0] == pytest.approx(phi, abs=1e-9)
    assert plane_strain_friction_angle(mc, 5.0)[0] == pytest.approx(phi, abs=1e-9)
    dp = cr.DruckerPrager.matched(phi_deg=phi, variant="plane_strain")
    assert plane_strain_friction_angle(dp)[0] == pytest.approx(phi, abs=1e-6)


def test_associated_plane_strain_angle_is_where_the_normal_has_no_sigma2_part():
    for crit in (VE, UST, cr.LadeDuncan(phi_deg=38.0), cr.MatsuokaNakai(phi_deg=38.0)):
        phi, theta = plane_strain_friction_angle(crit)
        from criteria.invariants import principal_stresses
        s = principal_stresses(np.array(1e5), theta, r=np.asarray(crit.radius(1e5, theta)))
        if crit is UST:
            # the kink between UST's branches: ∂F/∂σ2 changes sign across it
            g = [crit.gradient(principal_stresses(np.array(1e5), t, r=np.asarray(crit.radius(1e5, t))))[1]
                 for t in (theta - 0.5, theta + 0.5)]
            assert g[0] * g[1] < 0.0
        else:
            g = crit.gradient(s)
            assert abs(g[1]) < 2e-3 * np.abs(g).max()
        assert phi >= float(crit.friction_angle(-30.0)) - 1e-9


@pytest.mark.parametrize("crit", [VE, UST, cr.MohrCoulomb(phi_deg=30.0, c=5e3)], ids=["VE", "UST", "MC"])
def test_shifted_and_scaled_surfaces(crit):
    shifted = Shifted(crit, 2e3)
    np.testing.assert_allclose(shifted.yield_function(STATES - 2e3), crit.yield_function(STATES), rtol=1e-12)
    assert shifted.attraction == pytest.approx(crit.attraction + 2e3)
    scaled = Scaled(crit, 0.8)
    theta = np.linspace(-30.0, 30.0, 7)
    from criteria.invariants import principal_stresses
    on = principal_stresses(np.full(7, 2e5), theta, r=0.8 * np.asarray(crit.radius(2e5, theta)))
    assert np.abs(scaled.yield_function(on)).max() < 1e-9 * 2e5
    # gradient and Hessian against central differences
    h = 1e-3
    for s in STATES[:5]:
        fd = np.array([(scaled.yield_function(s + h * e) - scaled.yield_function(s - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(scaled.gradient(s), fd, rtol=1e-6, atol=1e-9)
        fd2 = np.array([(scaled.gradient(s + h * e) - scaled.gradient(s - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(scaled.hessian(s), fd2, rtol=1e-5, atol=1e-12)


#: a Drucker-Prager cone matched in compression at 37.8° (the comparison cone the stage derives for
#: the Chende UST, α1 = 4.171) reaches tension near extension: its associated plane-strain angle is 90°
WIDE_DP = cr.DruckerPrager.matched(phi_deg=37.8, variant="compression")


@pytest.mark.parametrize("crit", [VE, UST, cr.MohrCoulomb(phi_deg=40.0), WIDE_DP], ids=["VE", "UST", "MC", "wide_DP"])
def test_davis_equivalent_has_the_davis_angle_in_plane_strain(crit):
    eq = davis_equivalent(crit, 5.0)
    assert 0.0 < eq.factor < 1.0
    assert eq.phi_davis_deg == pytest.approx(davis_angle(eq.phi_in_plane_deg, 5.0))
    assert plane_strain_friction_angle(eq.criterion)[0] == pytest.approx(eq.phi_davis_deg, abs=1e-6)
    if crit is WIDE_DP:
        assert plane_strain_friction_angle(crit)[0] == 90.0
    else:
        same = davis_equivalent(crit, eq.phi_in_plane_deg + 1.0)  # ψ ≥ φ: nothing to reduce
        assert same.factor == 1.0 and same.criterion is crit


def test_apex_shift_rule():
    assert apex_shift(18e3, 0.02, 0.0, 0.0) == pytest.approx(720.0)  # two edge elements' weight
    assert apex_shift(18e3, 0.02, 10e3, 0.0) == 0.0  # a surcharge already keeps the surface off the apex
    assert apex_shift(18e3, 0.02, 0.0, 100.0) == pytest.approx(620.0)
    assert apex_shift(0.0, 0.02, 0.0, 0.0) == 0.0  # weightless: nothing to resolve


ELASTIC = Elasticity(young=50e6, poisson=0.3)


def test_corresponding_states_of_the_apex_shift():
    # Caquot: the soil with tensile strength a and no surcharge carries the pressure of the plain
    # soil under a surcharge a, less a — exactly, on the same mesh.
    a = 5e3
    mc = cr.MohrCoulomb(phi_deg=30.0)
    kw = dict(width=2.0, gamma=0.0, rough=False, K0=0.7, mesh_level=0, extent_phi_deg=30.0, max_settlement=0.3)
    shifted = analyse_footing(SoilModel(criterion=Shifted(mc, a), elasticity=ELASTIC), surcharge=0.0, **kw)
    plain = analyse_footing(SoilModel(criterion=mc, elasticity=ELASTIC), surcharge=a, **kw)
    assert shifted.limit_reached and plain.limit_reached
    assert shifted.bearing_capacity + a == pytest.approx(plain.bearing_capacity, rel=2e-3)


def test_a_lode_dependent_surface_carries_its_plane_strain_mohr_coulomb_load():
    # The claim the stage falls back on: at a plane-strain limit state an isotropic criterion acts
    # as Mohr-Coulomb with its plane-strain angle. VE (Davis-reduced, associated) against that MC,
    # both to their plateau, surcharge only; and both against Prandtl's q0·N_q. VE as the own runs
    # analyse it: its tip rounded by δ = 1e-3·q0 (10 Pa; q_u moves by at most δ(N_q − 1), 0.1 %).
    from fem.limit import analysed_surface, apex_rounding

    surface = davis_equivalent(VE, 4.77).criterion
    phi = plane_strain_friction_angle(surface)[0]
    kw = dict(width=2.0, gamma=0.0, surcharge=10e3, rough=False, K0=0.7, mesh_level=0, extent_phi_deg=phi,
              max_settlement=0.5)
    rounded = analysed_surface(surface, 0.0, apex_rounding(surface, 0.0, 10e3, None))
    assert rounded.delta == pytest.approx(10.0)
    own = analyse_footing(SoilModel(criterion=rounded, elasticity=ELASTIC), **kw)
    mc = analyse_footing(SoilModel(criterion=cr.MohrCoulomb(phi_deg=phi), elasticity=ELASTIC), **kw)
    assert own.limit_reached and mc.limit_reached
    assert own.bearing_capacity == pytest.approx(mc.bearing_capacity, rel=5e-3)
    assert mc.bearing_capacity / (10e3 * prandtl_nq(phi)) - 1.0 == pytest.approx(0.0, abs=0.04)


@pytest.mark.parametrize("crit", [cr.MohrCoulomb(phi_deg=38.0), VE], ids=["MC", "VE"])
def test_cohesionless_self_weight_footing_reaches_its_own_limit(crit):
    # The product's main case (c = 0, γ = 18 kN/m³, q0 = 0, rough, low ψ): each surface reaches
    # the plateau of its own curve; VE's plane-strain Mohr-Coulomb equivalent is the cross-check.
    kw = dict(width=2.0, gamma=18e3, surcharge=0.0, rough=True, K0=0.4, mesh_level=0, extent_phi_deg=40.0,
              max_settlement=0.5)
    surface = davis_equivalent(crit, 5.0).criterion
    own, limit = limit_load(surface, ELASTIC, None, 0.03, **kw)
    assert own.limit_reached and limit.reason == "plateau"
    assert limit.apex_shift == pytest.approx(2 * 18e3 * 0.03)
    # Caquot to first order: a·(dq_u/dq0 − 1), dq_u/dq0 the heave of the own collapse mechanism,
    # which with self-weight exceeds the weightless N_q
    assert limit.shift_correction == pytest.approx(limit.apex_shift * (own.surcharge_sensitivity - 1))
    assert own.surcharge_sensitivity > prandtl_nq(limit.plane_strain_friction_angle)
    assert limit.bearing_capacity == pytest.approx(own.pressure.max() - limit.shift_correction)
    if crit is VE:
        assert limit.rounding == pytest.approx(0.5 * limit.apex_shift)
        assert limit.bearing_capacity == pytest.approx(limit.equivalent_capacity, rel=0.05)
    else:
        assert limit.rounding == 0.0 and limit.equivalent is None and math.isnan(limit.equivalent_capacity)


def _check_derivatives(surface, x, h=1.0):
    """∇F and ∇²F of ``surface`` at ``x`` against central differences of F and ∇F."""
    g = np.stack([(surface.yield_function(x + h * e) - surface.yield_function(x - h * e)) / (2 * h) for e in np.eye(3)], -1)
    H = np.stack([(surface.gradient(x + h * e) - surface.gradient(x - h * e)) / (2 * h) for e in np.eye(3)], -1)
    np.testing.assert_allclose(surface.gradient(x), g, atol=1e-7)
    np.testing.assert_allclose(surface.hessian(x), H, atol=1e-7 * np.abs(H).max())


@pytest.mark.parametrize("kind", [Rounded, RoundedPyramid], ids=lambda k: k.__name__)
def test_rounded_apex_surface(kind):
    # √(g² + (kδ)²) − k p̃: its derivatives are those of F (central differences), its radius is on
    # F = 0, it lies inside the cone, meets it far from the apex, and its tip is δ inside the apex.
    # A smooth cone (VE) and a polygonal section (UST, its kink included).
    base = Shifted(davis_equivalent(VE if kind is Rounded else UST, 4.77).criterion, 300.0)
    surface = kind(base, 150.0)
    from criteria.invariants import principal_stresses

    _check_derivatives(surface, STATES)
    p = np.array([-140.0, 0.0, 1e3, 1e5, 1e5])
    theta = np.array([-30.0, -5.0, 12.0, 30.0, UST.section_corners()[1]])
    s = principal_stresses(p, theta, r=surface.radius(p, theta))
    np.testing.assert_allclose(surface.yield_function(s), 0.0, atol=1e-9 * 1e5)
    assert np.all(surface.radius(p, theta) < base.radius(p, theta))
    assert surface.radius(1e5, 0.0) == pytest.approx(float(base.radius(1e5, 0.0)), rel=1e-5)
    assert surface.yield_function(np.full(3, -150.0)) == pytest.approx(0.0, abs=1e-9)  # tip at p̃ = δ
    assert surface.attraction == pytest.approx(150.0)


@pytest.mark.parametrize("crit", [cr.VanEekelen(alpha=1.13, beta=-0.45, n=-0.358), cr.LadeDuncan(phi_deg=35.0),
                                  cr.MatsuokaNakai(phi_deg=35.0), cr.DruckerPrager.matched(phi_deg=30.0, variant="plane_strain")],
                         ids=lambda c: c.name)
def test_combined_evaluations_are_the_separate_ones_exactly(crit):
    # The return mapping takes F, ∇F (and ∇²F) from one pass through the invariants; they must be
    # the very numbers the separate functions give, down to the last bit.
    from fem.equivalent import value_and_gradient, value_gradient_hessian

    x = STATES
    for surface in (crit, Shifted(Scaled(crit, 0.8), 300.0), Rounded(Shifted(Scaled(crit, 0.8), 300.0), 150.0)):
        f, g = value_and_gradient(surface, x)
        assert np.array_equal(f, surface.yield_function(x)) and np.array_equal(g, surface.gradient(x))
        f, g, H = value_gradient_hessian(surface, x)
        assert np.array_equal(f, surface.yield_function(x)) and np.array_equal(g, surface.gradient(x))
        assert np.array_equal(H, surface.hessian(x))


def test_ust_section_corners_are_its_meridians_and_its_kink():
    # The kink is where the two branches are equal on the surface (∂F/∂σ2 changes sign there).
    from criteria.invariants import principal_stresses

    theta = UST.section_corners()
    assert theta[0] == -30.0 and theta[-1] == 30.0 and len(theta) == 3
    s = principal_stresses(1e5, theta[1], r=UST.radius(1e5, theta[1]))
    f1, f2 = UST.branches(s)
    assert f1 == pytest.approx(f2, abs=1e-9 * 1e5) and abs(f1) < 1e-9 * 1e5
    g_minus = UST.gradient(principal_stresses(1e5, theta[1] - 0.1, r=UST.radius(1e5, theta[1] - 0.1)))
    g_plus = UST.gradient(principal_stresses(1e5, theta[1] + 0.1, r=UST.radius(1e5, theta[1] + 0.1)))
    assert g_minus[1] < 0.0 < g_plus[1]
    assert cr.UnifiedStrength(alpha1=3.0, alpha2=3.0, B=0.0).section_corners() == (-30.0, 30.0)
    assert cr.MohrCoulomb(phi_deg=30.0).section_corners() == (-30.0, 30.0)


def test_rounded_pyramid_surface():
    # F = q − M_c p̃ of the UST on its compression meridian as δ → 0; only polygonal sections.
    from criteria.invariants import principal_stresses

    # on the compression meridian F = q − M_c p̃ of the cone as δ → 0
    c = principal_stresses(np.full(3, 2e5), -30.0, r=np.array([1e4, 5e4, 3e5]))
    np.testing.assert_allclose(RoundedPyramid(Shifted(UST, 300.0), 1e-9).yield_function(c),
                               Shifted(UST, 300.0).yield_function(c), rtol=1e-9)
    with pytest.raises(ValueError, match="polygonal"):
        RoundedPyramid(VE, 100.0)
    with pytest.raises(ValueError, match="delta"):
        RoundedPyramid(UST, 0.0)


@pytest.mark.parametrize("case", ["self_weight_associated", "chende_davis"])
def test_ust_with_its_kink_reaches_its_own_plateau(case):
    # A UST with B > 0 on its own return (hyperbolic apex, sharp kink): cohesionless, self-weight,
    # rough, to the plateau of its own curve, within 2 % of its plane-strain Mohr-Coulomb check.
    # "chende_davis" is the UST fitted to the Chende failure points of a default run with Davis's
    # equivalent of the DEM's ψ = 4.77° (the product's default case).
    from fem.mesh import footing_mesh

    if case == "self_weight_associated":
        surface, elasticity = cr.UnifiedStrength(alpha1=3.0, alpha2=3.54, B=0.5), Elasticity(young=50e6, poisson=0.25)
    else:
        ust = cr.UnifiedStrength(alpha1=4.171, alpha2=5.227, B=0.54)
        surface, elasticity = davis_equivalent(ust, 4.77).criterion, Elasticity(young=77.7e6, poisson=0.25)
    phi = plane_strain_friction_angle(surface)[0]
    jaky = 1.0 - math.sin(math.radians(float(surface.friction_angle(-30.0))))
    kw = dict(width=2.0, gamma=18e3, surcharge=0.0, rough=True, K0=jaky, mesh_level=0, extent_phi_deg=phi,
              max_settlement=0.5)
    own, limit = limit_load(surface, elasticity, None, footing_mesh(2.0, 0, None, phi_deg=phi).h_edge, **kw)
    assert own.limit_reached and limit.reason == "plateau"
    assert limit.rounding == pytest.approx(0.5 * limit.apex_shift) and limit.apex_shift > 0.0
    assert limit.bearing_capacity == pytest.approx(limit.equivalent_capacity, rel=0.02)
