"""Surfaces derived from a criterion for the limit-load analysis: apex shift, Davis's equivalent.

Contract
--------
* :class:`Shifted` — the criterion with its apex moved by ``shift`` Pa along the hydrostatic axis
  (``F(σ + shift·I)``): a tensile strength ``shift`` for the stress-free ground surface.
* :class:`Scaled` — the criterion with its deviatoric section scaled by ``factor`` at every p and
  Lode angle (same shape, same apex), ``F(p·I + s/factor)``; convex for a convex criterion.
* :func:`plane_strain_friction_angle` — the friction angle the criterion has at a plane-strain
  limit state: the Lode angle there is set by the flow rule (no out-of-plane plastic strain).
* :func:`davis_equivalent` — Davis's (1968) associated equivalent of a non-associated material:
  ``tan φ* = β tan φ``, ``β = cos ψ cos φ / (1 − sin ψ sin φ)``, applied to the criterion's
  in-plane friction angle and realised as a :class:`Scaled` criterion whose associated
  plane-strain angle is φ*.

Why
---
*Apex shift.* Beside the footing the ground surface carries no stress: soil there sits at the
apex of a cohesionless cone, where the return mapping has no stiffness (the stress is the apex
whatever the strain) and, a strain of ~1e-5 away, the full elastic stiffness of a face. Newton's
method then cycles at a few points next to the footing edge. A tensile strength ``a`` removes the
zero-stress soil; by Caquot's theorem of corresponding states the shifted soil carries exactly the
bearing pressure of the unshifted soil under a surcharge ``a``, less ``a``:
``q_u^shift = q_u(q0 = a) − a``, so the bias is ``a·(∂q_u/∂q0 − 1) ≈ a·(N_q − 1)``. The shift is
tied to the stress level and the mesh (``κ·γ·h_edge``, see :func:`fem.stage`), vanishes with the
mesh, and two shifts extrapolate it away (:func:`fem.stage.footing`).

*Davis.* A non-associated perfectly plastic material (ψ < φ) has an indefinite tangent from first
yield and no unique collapse mechanism; displacement-controlled Newton stalls on it at a fraction
of the load. Davis showed that on the velocity characteristics of plane strain the non-associated
material acts as an associated one of strength ``c*, φ*`` above; it is the standard way limit
analysis treats non-associated soils (e.g. OptumG2's "Davis" options) and it is exact for the
collapse mechanisms of the plane-strain footing problems used here up to the approximations Davis
states. In plane strain with associated flow an isotropic criterion acts at collapse as
Mohr-Coulomb with its plane-strain angle (the largest σ1/σ3 over σ2, where ∂F/∂σ2 = 0), so a
criterion scaled to that angle φ* carries the Davis limit load while keeping its own shape for the
loading path before collapse.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from criteria.invariants import principal_stresses
from fem.return_map import lode_direction, plane_strain_potential_slope, section_corners


def value_and_gradient(surface, s):
    """(F, ∇F) of ``surface`` at ``s``: its combined evaluation where it has one."""
    combined = getattr(surface, "value_and_gradient", None)
    return combined(s) if combined is not None else (surface.yield_function(s), surface.gradient(s))


def value_gradient_hessian(surface, s):
    """(F, ∇F, ∇²F) of ``surface`` at ``s``: its combined evaluation where it has one."""
    combined = getattr(surface, "value_gradient_hessian", None)
    if combined is not None:
        return combined(s)
    return surface.yield_function(s), surface.gradient(s), surface.hessian(s)


@dataclass(frozen=True)
class Shifted:
    """``base`` with its apex moved by ``shift`` Pa: ``F(σ) = F_base(σ + shift·I)``."""

    #: the deviatoric section is the base's: :func:`fem.return_map.section_corners` looks through
    keeps_section_corners = True

    base: object
    shift: float

    @property
    def name(self) -> str:
        return self.base.name

    @property
    def attraction(self) -> float:
        return self.base.attraction + self.shift

    def yield_function(self, s):
        return self.base.yield_function(np.asarray(s, dtype=float) + self.shift)

    def gradient(self, s):
        return self.base.gradient(np.asarray(s, dtype=float) + self.shift)

    def hessian(self, s):
        return self.base.hessian(np.asarray(s, dtype=float) + self.shift)

    def value_and_gradient(self, s):
        return value_and_gradient(self.base, np.asarray(s, dtype=float) + self.shift)

    def value_gradient_hessian(self, s):
        return value_gradient_hessian(self.base, np.asarray(s, dtype=float) + self.shift)

    def radius(self, p, theta_deg):
        return self.base.radius(np.asarray(p, dtype=float) + self.shift, theta_deg)

    def radius_ratio(self, theta_deg):
        return self.base.radius_ratio(theta_deg)

    def friction_angle(self, theta_deg=-30.0):
        return self.base.friction_angle(theta_deg)


@dataclass(frozen=True)
class Scaled:
    """``base`` with its deviatoric radius multiplied by ``factor`` (0 < factor ≤ 1 for Davis)."""

    #: a scaled polygon keeps its corners: :func:`fem.return_map.section_corners` looks through
    keeps_section_corners = True

    base: object
    factor: float

    def __post_init__(self):
        if not (math.isfinite(self.factor) and self.factor > 0.0):
            raise ValueError(f"factor: must be > 0, got {self.factor!r}")

    @property
    def name(self) -> str:
        return self.base.name

    @property
    def attraction(self) -> float:
        return self.base.attraction

    def _map(self, s):
        s = np.asarray(s, dtype=float)
        p = s.mean(axis=-1, keepdims=True)
        return p + (s - p) / self.factor

    def _matrix(self):
        k = 1.0 / self.factor
        return (1.0 - k) / 3.0 * np.ones((3, 3)) + k * np.eye(3)

    def yield_function(self, s):
        return self.base.yield_function(self._map(s))

    def gradient(self, s):
        return self.base.gradient(self._map(s)) @ self._matrix()

    def hessian(self, s):
        A = self._matrix()
        return A @ self.base.hessian(self._map(s)) @ A

    def value_and_gradient(self, s):
        f, g = value_and_gradient(self.base, self._map(s))
        return f, g @ self._matrix()

    def value_gradient_hessian(self, s):
        A = self._matrix()
        f, g, H = value_gradient_hessian(self.base, self._map(s))
        return f, g @ A, A @ H @ A

    def radius(self, p, theta_deg):
        return self.factor * np.asarray(self.base.radius(p, theta_deg), dtype=float)

    def radius_ratio(self, theta_deg):
        return self.factor * np.asarray(self.base.radius_ratio(theta_deg), dtype=float)

    def friction_angle(self, theta_deg=-30.0):
        from criteria.mohr_coulomb import mohr_coulomb_sin_phi

        return np.degrees(np.arcsin(mohr_coulomb_sin_phi(self.radius_ratio(theta_deg), theta_deg)))


@dataclass(frozen=True)
class _HyperbolicApex:
    """What :class:`Rounded` and :class:`RoundedPyramid` share: ``base`` with its tip δ Pa inside its apex."""

    base: object
    delta: float

    def __post_init__(self):
        if not (math.isfinite(self.delta) and self.delta > 0.0):
            raise ValueError(f"delta: must be a positive stress in Pa, got {self.delta!r}")

    @property
    def name(self) -> str:
        return self.base.name

    @property
    def attraction(self) -> float:
        return self.base.attraction - self.delta

    def radius_ratio(self, theta_deg):
        return self.base.radius_ratio(theta_deg)

    def friction_angle(self, theta_deg=-30.0):
        return self.base.friction_angle(theta_deg)


@dataclass(frozen=True)
class Rounded(_HyperbolicApex):
    """``base`` (a cone with a smooth deviatoric section) with a hyperbolic apex of size ``delta`` Pa.

    Every criterion of the project reads ``F = g(s) − k·p̃`` (p̃ = p + a, g positively homogeneous of
    degree one in the deviator, k the hydrostatic slope). The rounded surface is
    ``F_r = √(g² + (k δ)²) − k p̃`` (Abbo & Sloan 1995): the same cone away from the apex, its tip
    moved inward by δ along the hydrostatic axis, smooth everywhere, so the closest-point return
    is one Newton iteration on one face for every point, apex included, with a tangent that is
    never zero. Between the cones shifted by ``a − δ`` and ``a`` (a the base's attraction; δ > a
    puts the tip on the compression side, for soil a surcharge keeps off the apex anyway).
    """

    def __post_init__(self):
        super().__post_init__()
        reference = 1e5
        f0 = float(self.base.yield_function(np.zeros(3)))
        f1 = float(self.base.yield_function(np.full(3, reference)))
        object.__setattr__(self, "_k", (f0 - f1) / reference)

    #: the return mapping needs no corner or apex treatment for this surface
    smooth = True

    def kernel_parameters(self) -> np.ndarray | None:
        """The surface as the plain array of :mod:`fem.smooth_return` (its compiled return), or None
        when the base is not Shifted/Scaled wrappers around a Drucker–Prager, Van Eekelen,
        Lade–Duncan or Matsuoka–Nakai cone (the vectorised return then serves)."""
        from criteria.drucker_prager import DruckerPrager
        from criteria.lade_duncan import InvariantCone
        from criteria.van_eekelen import VanEekelen
        from fem import smooth_return as kernel

        cone, inverse_factor = self.base, 1.0
        while isinstance(cone, (Shifted, Scaled)):
            inverse_factor /= cone.factor if isinstance(cone, Scaled) else 1.0
            cone = cone.base
        if isinstance(cone, DruckerPrager):
            kind, section = kernel.DRUCKER_PRAGER, (float(cone.section(np.array(0.0))[0]), 0.0, 0.0)
        elif isinstance(cone, VanEekelen):
            kind, section = kernel.VAN_EEKELEN, (cone.alpha, cone.beta, cone.n)
        elif isinstance(cone, InvariantCone):
            kind, section = kernel.CUBIC, tuple(float(v) for v in cone._cubic())
        else:
            return None
        rho_c = cone._rho_c
        par = np.empty(kernel.SIZE)
        par[kernel.KIND] = kind
        par[[kernel.P0, kernel.P1, kernel.P2]] = section
        par[kernel.RHO_C], par[kernel.M_C] = rho_c, np.sqrt(1.5) * rho_c
        par[kernel.INV_FACTOR], par[kernel.ATTRACTION] = inverse_factor, self.base.attraction
        par[kernel.K], par[kernel.DELTA], par[kernel.TIP] = self._k, self.delta, -self.attraction
        return par

    def _root(self, s, f_base):
        p_shift = s.mean(axis=-1) + self.base.attraction
        g = f_base + self._k * p_shift
        return p_shift, g, np.sqrt(g * g + (self._k * self.delta) ** 2)

    def yield_function(self, s):
        s = np.asarray(s, dtype=float)
        p_shift, _, root = self._root(s, self.base.yield_function(s))
        return root - self._k * p_shift

    def gradient(self, s):
        return self.value_and_gradient(s)[1]

    def value_and_gradient(self, s):
        """(F, ∇F) from one evaluation of the base (the return mapping needs both at every iterate)."""
        s = np.asarray(s, dtype=float)
        f_base, g_base = value_and_gradient(self.base, s)
        p_shift, g, root = self._root(s, f_base)
        dg = g_base + self._k / 3.0
        return root - self._k * p_shift, (g / root)[..., None] * dg - self._k / 3.0

    def hessian(self, s):
        s = np.asarray(s, dtype=float)
        f_base, g_base, H_base = value_gradient_hessian(self.base, s)
        _, g, root = self._root(s, f_base)
        dg = g_base + self._k / 3.0
        outer = dg[..., :, None] * dg[..., None, :]
        return ((g / root)[..., None, None] * H_base
                + ((self._k * self.delta) ** 2 / root**3)[..., None, None] * outer)

    def radius(self, p, theta_deg):
        p_shift = np.asarray(p, dtype=float) + self.base.attraction
        p_cone = np.sqrt(np.maximum(p_shift * p_shift - self.delta**2, 0.0))
        r = np.asarray(self.base.radius(p_cone - self.base.attraction, theta_deg), dtype=float)
        return np.where(p_shift >= self.delta, r, np.nan)


@dataclass(frozen=True)
class RoundedPyramid(_HyperbolicApex):
    r"""``base`` (a cone with a polygonal section: UST, MC) with a hyperbolic apex of size ``delta`` Pa.

    In the sorted sector the section is a polygon with corners at the Lode angles of
    :func:`section_corners` (the compression and extension meridians and the UST kink), straight
    between them (checked on construction). Its gauge ``U(s) = max_j w_j·s`` (``w_j = m_j/h_j``:
    outward unit normal and support distance of face j, s the sorted deviator) makes the cone
    ``U(s) = p̃`` (p̃ = p + a), and the rounded surface is

    .. math:: F_r = M_c\left(\sqrt{U(s)^2 + \delta^2} - \tilde p\right)

    (Abbo & Sloan 1995), F_r = q − M_c p̃ on the compression meridian away from the tip. Every face
    becomes a hyperbolic surface whose meridian tends to the cone's; the corners of the section stay
    sharp, so the kink and the meridian edges are curves ``s = ρ(p̃) V_j``, ``ρ = √(p̃² − δ²)``, that
    meet at the tip p̃ = δ, where the surface is smooth (its normal is hydrostatic). The closest point
    is found by :func:`fem.return_map._pyramid_closest_point` (a one-dimensional convex problem in p̃
    with the section projected in closed form). Lies between the cones shifted by ``a − δ`` and a.
    """

    #: the return mapping takes :func:`fem.return_map._pyramid_closest_point`
    pyramid = True

    def __post_init__(self):
        super().__post_init__()
        corners = section_corners(self.base)
        if corners is None:
            raise ValueError(f"criterion {self.base.name!r}: no polygonal section to round (a UST or MC is needed)")
        theta = np.asarray(corners, dtype=float)
        vertices = np.asarray(self.base.radius_ratio(theta), dtype=float)[:, None] * lode_direction(theta)
        edge = np.diff(vertices, axis=0)
        tangent = edge / np.linalg.norm(edge, axis=1)[:, None]
        normal = vertices[:-1] - np.einsum("ji,ji->j", vertices[:-1], tangent)[:, None] * tangent
        support = np.linalg.norm(normal, axis=1)
        normal /= support[:, None]
        mid = 0.5 * (theta[:-1] + theta[1:])
        on_face = np.asarray(self.base.radius_ratio(mid), dtype=float)[:, None] * lode_direction(mid)
        if not np.allclose(np.einsum("ji,ji->j", on_face, normal), support, rtol=1e-9):
            raise ValueError(f"criterion {self.base.name!r}: the section is not straight between its corners")
        for key, value in (("vertices", vertices), ("normals", normal), ("supports", support),
                           ("_k", float(np.sqrt(1.5) * self.base.radius_ratio(-30.0)))):
            object.__setattr__(self, key, value)

    @property
    def cone_attraction(self) -> float:
        """Pa, the attraction of the sharp cone (the tip lies δ inside its apex)."""
        return self.base.attraction

    def _sorted(self, s):
        s = np.asarray(s, dtype=float)
        order = np.argsort(-s, axis=-1, kind="stable")
        ts = np.take_along_axis(s, order, axis=-1)
        p = ts.mean(axis=-1)
        values = np.einsum("...i,ji->...j", ts - p[..., None], self.normals / self.supports[:, None])
        face = np.argmax(values, axis=-1)
        U = np.take_along_axis(values, face[..., None], axis=-1)[..., 0]
        return order, p + self.base.attraction, U, face

    def yield_function(self, s):
        _, p_shift, U, _ = self._sorted(s)
        return self._k * (np.sqrt(U * U + self.delta**2) - p_shift)

    def value_and_gradient(self, s):
        order, p_shift, U, face = self._sorted(s)
        root = np.sqrt(U * U + self.delta**2)
        w = (self.normals / self.supports[:, None])[face]
        g = self._k * ((U / root)[..., None] * w - 1.0 / 3.0)
        out = np.empty_like(g)
        np.put_along_axis(out, order, g, axis=-1)
        return self._k * (root - p_shift), out

    def gradient(self, s):
        return self.value_and_gradient(s)[1]

    def hessian(self, s):
        order, _, U, face = self._sorted(s)
        root = np.sqrt(U * U + self.delta**2)
        w = (self.normals / self.supports[:, None])[face]
        inverse = np.argsort(order, axis=-1)
        w = np.take_along_axis(w, inverse, axis=-1)
        return (self._k * self.delta**2 / root**3)[..., None, None] * w[..., :, None] * w[..., None, :]

    def radius(self, p, theta_deg):
        p_shift = np.asarray(p, dtype=float) + self.base.attraction
        rho = np.sqrt(np.maximum(p_shift * p_shift - self.delta**2, 0.0))
        r = np.asarray(self.base.radius_ratio(theta_deg), dtype=float) * rho
        return np.where(p_shift >= self.delta, r, np.nan)


def _sin_phi_at(criterion, theta_deg):
    """Mohr-Coulomb sin φ = (σ1 − σ3)/(σ1 + σ3 + 2a) of the surface point at Lode angle θ (deg).

    1 (φ = 90°) where that point has σ3 at or beyond the apex (σ3 + a ≤ 0): a wide section, e.g. a
    Drucker-Prager cone matched in compression at φ_c ≳ 37°, reaches tension near extension, and
    σ1/σ3 is unbounded there.
    """
    p = 1e5
    s = principal_stresses(np.full(np.shape(theta_deg), p), theta_deg,
                           r=np.asarray(criterion.radius(p, theta_deg), dtype=float))
    a = criterion.attraction
    beyond = s[..., 2] + a <= 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        value = (s[..., 0] - s[..., 2]) / (s[..., 0] + s[..., 2] + 2.0 * a)
    return np.where(beyond, 1.0, value)


def potential_lode_angle(dilatancy_deg: float) -> float:
    """Lode angle (deg) of a plane-strain limit state under the Drucker-Prager potential of ψ.

    ``∂G/∂σ2 = 0`` for ``G = q − M_ψ p`` gives ``s2 = 2 M_ψ q / 9``, i.e.
    ``cos(θ + 30° − 120°) = M_ψ / 3``: θ = 0 (pure shear) for ψ = 0, towards extension for ψ > 0.
    """
    m = plane_strain_potential_slope(dilatancy_deg)
    return float(90.0 - math.degrees(math.acos(m / 3.0)))


def plane_strain_friction_angle(criterion, dilatancy_deg: float | None = None) -> tuple[float, float]:
    """(φ, θ) in degrees at a plane-strain limit state of ``criterion``.

    Associated flow (``dilatancy_deg=None``): the largest Mohr-Coulomb angle over the Lode angle,
    since σ2 there minimises F (∂F/∂σ2 = 0). Drucker-Prager potential of ψ: the angle at the Lode
    angle the potential fixes (:func:`potential_lode_angle`).
    """
    if dilatancy_deg is not None:
        theta = potential_lode_angle(dilatancy_deg)
        return float(np.degrees(np.arcsin(_sin_phi_at(criterion, theta)))), theta
    grid = np.linspace(-30.0, 30.0, 241)
    values = _sin_phi_at(criterion, grid)
    k = int(np.argmax(values))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    best = minimize_scalar(lambda t: -float(_sin_phi_at(criterion, t)), bounds=(lo, hi), method="bounded",
                           options={"xatol": 1e-6})
    theta, value = (float(best.x), -float(best.fun)) if -best.fun >= values[k] else (float(grid[k]), float(values[k]))
    return float(np.degrees(np.arcsin(value))), theta


def davis_angle(phi_deg: float, dilatancy_deg: float) -> float:
    """Davis's (1968) φ* (deg): ``tan φ* = β tan φ``, ``β = cos ψ cos φ / (1 − sin ψ sin φ)``."""
    phi, psi = math.radians(phi_deg), math.radians(dilatancy_deg)
    beta = math.cos(psi) * math.cos(phi) / (1.0 - math.sin(psi) * math.sin(phi))
    return math.degrees(math.atan(beta * math.tan(phi)))


@dataclass(frozen=True)
class DavisEquivalent:
    """Result of :func:`davis_equivalent`: the surface to analyse with associated flow."""

    criterion: object  #: Scaled criterion (or the criterion itself when ψ ≥ φ)
    phi_in_plane_deg: float  #: the criterion's plane-strain angle under the ψ potential
    theta_deg: float  #: Lode angle of that plane-strain state
    phi_davis_deg: float  #: φ*
    factor: float  #: deviatoric scale of the equivalent surface (for Mohr-Coulomb: β = tan φ*/tan φ)


def davis_equivalent(criterion, dilatancy_deg: float) -> DavisEquivalent:
    """The associated surface of Davis's strength for ``criterion`` with a DP potential of ψ (deg)."""
    phi_ip, theta = plane_strain_friction_angle(criterion, dilatancy_deg)
    if dilatancy_deg >= phi_ip:
        return DavisEquivalent(criterion, phi_ip, theta, phi_ip, 1.0)
    phi_star = davis_angle(phi_ip, dilatancy_deg)
    from criteria import MohrCoulomb

    if isinstance(criterion, MohrCoulomb):  # Davis's own statement: MC(φ*, c* = β c)
        beta = math.tan(math.radians(phi_star)) / math.tan(math.radians(phi_ip))
        return DavisEquivalent(MohrCoulomb(phi_deg=phi_star, c=beta * criterion.c), phi_ip, theta, phi_star, beta)
    target = math.sin(math.radians(phi_star))

    def excess(factor):
        return math.sin(math.radians(plane_strain_friction_angle(Scaled(criterion, factor))[0])) - target

    factor = brentq(excess, 1e-3, 1.0, xtol=1e-12)
    return DavisEquivalent(Scaled(criterion, factor), phi_ip, theta, phi_star, factor)
