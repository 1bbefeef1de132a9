"""Stress return mapping in principal stresses for any ``criteria`` yield surface.

Contract
--------
``return_map(trial, criterion, elasticity, dilatancy_deg)`` takes elastic trial principal
stresses (N, 3) — **compression positive**, Pa, any order — and returns the stresses on or inside
the yield surface, the derivative of the returned principal stresses with respect to the trial
ones (the consistent tangent in principal space) and what kind of return each point took. It is
vectorised over points: no Python loop runs over stress points, only over iterations.

The criterion object is used only through its interface: ``yield_function``, ``gradient``,
``hessian`` (compression positive, any order) and ``radius(p, theta_deg)``. All the criteria of
the project are convex, isotropic and positively homogeneous of degree one in ``σ + c·cot φ``, so
along every meridian the surface is a straight line, ``r = R0(θ) + R1(θ)·p``; the return uses this
(and checks it on construction of :class:`SurfaceGeometry`).

Flow rules
----------
* Non-associated, Drucker-Prager potential ``G = q − M_ψ·p`` (``dilatancy_deg = ψ``). The flow
  direction keeps the Lode angle of the trial stress, so the return runs along a straight line
  in the meridian half-plane of the trial and the yield condition becomes one scalar equation,
  solved by safeguarded Newton. Corners of the yield surface (MC, UST) do not matter on this path.
  ``M_ψ = 3 sin ψ / √(3 + sin² ψ)`` is the plane-strain match: at a plane-strain limit state
  (no out-of-plane plastic strain) the in-plane dilatancy angle is ψ. When the return line reaches
  the hydrostatic axis before the surface the stress goes to the apex (a tension cut-off).
* Associated (``dilatancy_deg=None``): closest point in the complementary-energy norm, the
  multi-surface way. First the smooth-face closest-point projection (Newton on
  ``C(σ − σ_tr) + Δλ ∇F = 0, F = 0`` with the Hessian). Points where it does not converge or leaves
  the principal-order sector of the trial lie on a corner: they are found by minimising the
  distance over the meridian lines ``σ(p, θ)`` — closed form in p, golden section in θ — which
  handles the meridian edges (σ1 = σ2 or σ2 = σ3), interior kinks such as where the two UST
  branches meet, and the apex alike. Corner points are then projected exactly onto their meridian
  line, so their tangent is the exact derivative of that projection.

* Associated, on a polygonal section with a hyperbolic apex (``criterion.pyramid``:
  :class:`fem.equivalent.RoundedPyramid`, a UST with its kink): a one-dimensional convex problem
  in the shifted mean stress with the section polygon projected in closed form, and its exact
  derivative as the tangent (:func:`_pyramid_closest_point`). The corner search above misses the
  UST kink for trials far beyond the apex (fem/README.md, "Why the Lode-dependent surfaces
  stalled", item 4).

Tolerances are relative to the stress level of each point (``max |σ_tr| + |p_apex|``), never to the
cohesion alone, so cohesionless soil is the ordinary case.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fem.plane_strain import Elasticity

#: Kinds of return, per point.
ELASTIC, FACE, EDGE, APEX = 0, 1, 2, 3
KIND_NAMES = {ELASTIC: "elastic", FACE: "face", EDGE: "edge", APEX: "apex"}

#: Yield condition accepted as satisfied, relative to the point's stress level.
F_TOLERANCE = 1e-13
#: Trial states with F above this (relative) are plastic.
PLASTIC_THRESHOLD = 1e-12

_SQ23 = np.sqrt(2.0 / 3.0)
_E0 = np.array([2.0, -1.0, -1.0]) / np.sqrt(6.0)  # θ = −30°, triaxial compression
_E90 = np.array([0.0, 1.0, -1.0]) / np.sqrt(2.0)  # θ = +60° from _E0 (pure shear is at +30°)


class ReturnMappingError(RuntimeError):
    """The return mapping failed for some stress points (should not happen for convex criteria)."""


def lode_direction(theta_deg: np.ndarray) -> np.ndarray:
    """Unit deviatoric direction of Lode angle θ for principal stresses sorted σ1 ≥ σ2 ≥ σ3.

    θ = −30° is triaxial compression ``(2, −1, −1)/√6`` and +30° triaxial extension
    ``(1, 1, −2)/√6``; returns (..., 3).
    """
    a = np.radians(np.asarray(theta_deg, dtype=float) + 30.0)
    return _SQ23 * np.stack([np.cos(a), np.cos(a - 2.0 * np.pi / 3.0), np.cos(a + 2.0 * np.pi / 3.0)], axis=-1)


def plane_strain_potential_slope(dilatancy_deg: float) -> float:
    """Slope ``M_ψ`` of the Drucker-Prager potential ``q − M_ψ p`` giving dilatancy ψ in plane strain."""
    s = np.sin(np.radians(dilatancy_deg))
    return 3.0 * s / np.sqrt(3.0 + s * s)


def section_corners(surface) -> tuple[float, ...] | None:
    """Lode angles (deg) of the corners of a polygonal deviatoric section (MC, UST and the scaled
    and shifted surfaces of :mod:`fem.equivalent`, which keep the corners), or None."""
    while getattr(surface, "keeps_section_corners", False):
        surface = surface.base
    corners = getattr(surface, "section_corners", None)
    return None if corners is None else tuple(corners())


@dataclass(frozen=True)
class SurfaceGeometry:
    """Meridian description of a criterion: apex and linear meridians ``r = R0(θ) + R1(θ)·p``."""

    criterion: object
    apex: float  #: Pa, mean stress of the apex (−c·cot φ); −inf for a cylinder (φ = 0)
    reference: float  #: Pa, pressure used to read the meridian slopes

    @classmethod
    def of(cls, criterion, reference: float = 1e5) -> "SurfaceGeometry":
        """Read the apex from two hydrostatic evaluations and check that the meridians are straight."""
        ones = np.ones(3)
        f0 = float(criterion.yield_function(0.0 * ones))
        f1 = float(criterion.yield_function(reference * ones))
        if not (np.isfinite(f0) and np.isfinite(f1)):
            raise ValueError(f"criterion {getattr(criterion, 'name', criterion)!r}: yield function not finite on the hydrostatic axis")
        if abs(f1 - f0) <= 1e-12 * (abs(f0) + abs(f1)):
            apex = -np.inf
        else:
            apex = -f0 * reference / (f1 - f0)
            if apex > 1e-9 * reference:
                raise ValueError(f"criterion {getattr(criterion, 'name', criterion)!r}: apex at positive mean stress "
                                 f"{apex:.6g} Pa (negative cohesion?)")
            apex = min(apex, 0.0)
        geometry = cls(criterion=criterion, apex=apex, reference=reference)
        theta = np.array([-30.0, -10.0, 10.0, 30.0])
        r0, r1 = geometry.meridian(theta)
        r_mid = np.asarray(criterion.radius(0.5 * reference * np.ones(4), theta), dtype=float)
        if not np.allclose(r_mid, r0 + 0.5 * reference * r1, rtol=1e-9, atol=1e-9 * reference):
            raise ValueError(f"criterion {getattr(criterion, 'name', criterion)!r}: meridians are not straight lines; "
                             "the return mapping needs a criterion homogeneous in σ + c·cot φ")
        return geometry

    def meridian(self, theta_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Intercept R0 (Pa) and slope R1 (-) of the meridian ``r = R0 + R1·p`` at Lode angle θ."""
        theta_deg = np.asarray(theta_deg, dtype=float)
        zero = np.zeros_like(theta_deg)
        r0 = np.asarray(self.criterion.radius(zero, theta_deg), dtype=float)
        r1 = (np.asarray(self.criterion.radius(zero + self.reference, theta_deg), dtype=float) - r0) / self.reference
        return r0, r1


@dataclass(frozen=True)
class ReturnResult:
    """Result of :func:`return_map`.

    Attributes
    ----------
    stress : (N, 3) ndarray
        Returned principal stresses, Pa, compression positive, same order as the trial.
    tangent : (N, 3, 3) ndarray
        ``∂σ_i/∂σ^trial_j``, dimensionless.
    kind : (N,) ndarray of int8
        ELASTIC, FACE, EDGE or APEX.
    iterations : int
        Largest number of local Newton iterations any point needed.
    """

    stress: np.ndarray
    tangent: np.ndarray
    kind: np.ndarray
    iterations: int


def return_map(trial: np.ndarray, criterion, elasticity: Elasticity, dilatancy_deg: float | None = None,
               geometry: SurfaceGeometry | None = None) -> ReturnResult:
    """Return trial principal stresses onto the yield surface of ``criterion``.

    Parameters
    ----------
    trial : (N, 3) ndarray
        Elastic trial principal stresses, Pa, compression positive, any order.
    criterion : criteria object
        Yield surface (``yield_function``, ``gradient``, ``hessian``, ``radius``).
    elasticity : Elasticity
        Isotropic elastic constants.
    dilatancy_deg : float or None
        ψ of the Drucker-Prager plastic potential (degrees); None for associated flow.
    geometry : SurfaceGeometry, optional
        Precomputed :meth:`SurfaceGeometry.of` (saves a few evaluations per call).

    Returns
    -------
    ReturnResult
    """
    trial = np.asarray(trial, dtype=float)
    if trial.ndim != 2 or trial.shape[1] != 3:
        raise ValueError(f"trial: expected principal stresses of shape (N, 3), got {trial.shape}")
    smooth = getattr(criterion, "smooth", False)
    pyramid = getattr(criterion, "pyramid", False)
    if needs_geometry(criterion):
        geometry = geometry or SurfaceGeometry.of(criterion)
    n = trial.shape[0]
    stress = trial.copy()
    tangent = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    kind = np.zeros(n, dtype=np.int8)
    scale = _stress_level(trial, geometry, criterion)
    plastic = criterion.yield_function(trial) > PLASTIC_THRESHOLD * scale
    iterations = 0
    if np.any(plastic):
        t = trial[plastic]
        if (smooth or pyramid) and dilatancy_deg is not None:
            raise ValueError("dilatancy: a surface with a rounded apex is analysed with associated flow only")
        if smooth:
            s, A, k, iterations = _smooth_closest_point(t, criterion, elasticity, scale[plastic])
        elif pyramid:
            s, A, k, iterations = _pyramid_closest_point(t, criterion, elasticity)
        elif dilatancy_deg is None and (mohr_coulomb := mohr_coulomb_of(criterion)) is not None:
            s, A, k, iterations = _mohr_coulomb_closest_point(t, *mohr_coulomb, elasticity)
        elif dilatancy_deg is None:
            s, A, k, iterations = _closest_point(t, criterion, elasticity, geometry, scale[plastic])
        else:
            s, A, k, iterations = _dp_potential(t, criterion, elasticity, geometry, scale[plastic],
                                                plane_strain_potential_slope(dilatancy_deg))
        stress[plastic], tangent[plastic], kind[plastic] = s, A, k
    return ReturnResult(stress=stress, tangent=tangent, kind=kind, iterations=iterations)


def needs_geometry(criterion) -> bool:
    """The return of ``criterion`` reads its straight meridians (:class:`SurfaceGeometry`): every
    surface but the rounded ones (``smooth`` cones, ``pyramid`` sections with a hyperbolic apex)."""
    return not (getattr(criterion, "smooth", False) or getattr(criterion, "pyramid", False))


def _stress_level(stress: np.ndarray, geometry: SurfaceGeometry | None, criterion) -> np.ndarray:
    if geometry is None:
        apex = abs(criterion.attraction) if np.isfinite(criterion.attraction) else 0.0
    else:
        apex = 0.0 if not np.isfinite(geometry.apex) else abs(geometry.apex)
    return np.abs(stress).max(axis=1) + apex + 1e-300


def _apex_stress(n: int, geometry: SurfaceGeometry) -> np.ndarray:
    return np.full((n, 3), geometry.apex)


# --- non-associated flow: Drucker-Prager potential --------------------------------------------

def _dp_potential(t, criterion, elasticity, geometry, scale, m_psi, max_iter=60):
    G, K = elasticity.shear, elasticity.bulk
    p = t.mean(axis=1)
    s = t - p[:, None]
    r = np.linalg.norm(s, axis=1)
    q = np.sqrt(1.5) * r
    # σ(ξ) = σ_tr + ξ d: the deviator shrinks by the factor (1 − ξ), p grows with dilatancy.
    d = -s + (K * m_psi * q / (3.0 * G))[:, None]
    f_end = criterion.yield_function(t + d)
    to_apex = (f_end > 0.0) & np.isfinite(geometry.apex)
    stress = np.empty_like(t)
    A = np.zeros((t.shape[0], 3, 3))
    kind = np.full(t.shape[0], FACE, dtype=np.int8)
    stress[to_apex] = geometry.apex
    kind[to_apex] = APEX
    idx = np.flatnonzero(~to_apex)
    xi = np.zeros(idx.size)
    lo, hi = np.zeros(idx.size), np.ones(idx.size)
    active = np.ones(idx.size, dtype=bool)
    it = 0
    for it in range(1, max_iter + 1):
        a = np.flatnonzero(active)
        if a.size == 0:
            break
        ia = idx[a]
        x = t[ia] + xi[a, None] * d[ia]
        f = criterion.yield_function(x)
        g = np.einsum("ni,ni->n", criterion.gradient(x), d[ia])
        done = np.abs(f) <= F_TOLERANCE * scale[ia]
        lo[a] = np.where(f > 0.0, xi[a], lo[a])
        hi[a] = np.where(f < 0.0, xi[a], hi[a])
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = xi[a] - f / g
        ok = (g < 0.0) & (newton > lo[a]) & (newton < hi[a])
        step = np.where(ok, newton, 0.5 * (lo[a] + hi[a]))
        xi[a] = np.where(done, xi[a], step)
        active[a[done]] = False
        # Bisection alone has reached rounding: the bracket is the answer.
        tiny = (hi[a] - lo[a]) <= 1e-15
        active[a[tiny]] = False
    else:
        if np.any(active):
            raise ReturnMappingError(f"Drucker-Prager-potential return did not converge for {int(active.sum())} points")
    x = t[idx] + xi[:, None] * d[idx]
    stress[idx] = x
    # Tangent: σ = σ_tr − λ D m(σ_tr) with F(σ) = 0; D ∂m/∂σ_tr λ = ξ (P − ŝŝᵀ).
    s_hat = s[idx] / np.where(r[idx] > 0, r[idx], 1.0)[:, None]
    P = np.eye(3) - 1.0 / 3.0
    B = np.eye(3) - xi[:, None, None] * (P - s_hat[:, :, None] * s_hat[:, None, :])
    nvec = criterion.gradient(x)
    nB = np.einsum("ni,nij->nj", nvec, B)
    nd = np.einsum("ni,ni->n", nvec, d[idx])
    A[idx] = B - d[idx][:, :, None] * nB[:, None, :] / nd[:, None, None]
    return stress, A, kind, it


# --- associated flow: closest point --------------------------------------------------------------

def _closest_point(t, criterion, elasticity, geometry, scale, max_iter=25):
    C = elasticity.principal_compliance()
    order = np.argsort(-t, axis=1, kind="stable")
    ts = np.take_along_axis(t, order, axis=1)
    n = ts.shape[0]
    stress = ts.copy()
    A = np.zeros((n, 3, 3))
    kind = np.full(n, FACE, dtype=np.int8)
    sigma, A_face, converged, iterations = _face_projection(ts, criterion, C, scale, max_iter)
    order_tol = 1e-10 * scale
    in_sector = (sigma[:, 0] - sigma[:, 1] >= -order_tol) & (sigma[:, 1] - sigma[:, 2] >= -order_tol)
    good = converged & in_sector
    stress[good], A[good] = sigma[good], A_face[good]
    corner = np.flatnonzero(~good)
    if corner.size:
        s_c, A_c, k_c, theta = _corner_projection(ts[corner], C, geometry, scale[corner], elasticity)
        stress[corner], A[corner], kind[corner] = s_c, A_c, k_c
        # Newton from the trial can miss a point of a smooth face (it may jump across a kink or a
        # sector boundary on the way, or be stopped there). Started from the distance minimum it
        # settles at once if the point is on a face; at a true corner it cannot satisfy normality
        # (or leaves the sector) and the edge stays.
        interior = k_c == EDGE
        if np.any(interior):
            c = corner[interior]
            x = stress[c]
            g = criterion.gradient(x)
            dlam0 = np.einsum("ni,ni->n", g, np.einsum("ij,nj->ni", C, ts[c] - x)) / np.einsum("ni,ni->n", g, g)
            s_f, A_f, conv, it2 = _face_projection(ts[c], criterion, C, scale[c], max_iter, start=(x, dlam0))
            ok = conv & (s_f[:, 0] - s_f[:, 1] >= -order_tol[c]) & (s_f[:, 1] - s_f[:, 2] >= -order_tol[c])
            stress[c[ok]], A[c[ok]], kind[c[ok]] = s_f[ok], A_f[ok], FACE
            iterations = max(iterations, it2)
    # Back to the caller's order of principal stresses.
    inverse = np.argsort(order, axis=1)
    stress = np.take_along_axis(stress, inverse, axis=1)
    A = A[np.arange(n)[:, None, None], inverse[:, :, None], inverse[:, None, :]]
    return stress, A, kind, iterations


def mohr_coulomb_of(criterion) -> tuple[float, float] | None:
    """(sin φ, attraction in Pa) of a ``criteria.MohrCoulomb`` surface, its apex shifted or not; else None."""
    from criteria.mohr_coulomb import MohrCoulomb

    surface = criterion
    while hasattr(surface, "shift") and hasattr(surface, "base"):  # fem.equivalent.Shifted (it imports this module)
        surface = surface.base
    if type(surface) is not MohrCoulomb:
        return None
    return surface.sin_phi, float(criterion.attraction)


def _mohr_coulomb_closest_point(t, sin_phi, attraction, elasticity):
    r"""Associated Mohr–Coulomb return in closed form (de Souza Neto, Perić & Owen 2008, Boxes 8.4–8.5).

    The surface in the sorted sector (compression positive) is the plane ``n₁·σ̃ = 0``,
    ``n₁ = (1 − s, 0, −(1 + s))``, s = sin φ, σ̃ = σ + a·1; its edges are where it meets
    ``n₂ = (0, 1 − s, −(1 + s))`` (σ1 = σ2, the compression meridian) or ``n₃ = (1 − s, −(1 + s), 0)``
    (σ2 = σ3, extension). With D the principal elastic stiffness: one plane,
    ``σ = σ_tr − Δγ D n₁``, Δγ = n₁·σ̃_tr/(n₁·D n₁), kept if it stays sorted; else the edge the
    return path reaches first (``(1 + s)σ1 − 2σ2 + (1 − s)σ3 < 0`` of the trial: the compression
    edge), two planes, ``σ = σ_tr − D N Δγ``, ``(NᵀDN) Δγ = Nᵀσ̃_tr``, kept if Δγ ≥ 0 and σ1 ≥ σ3;
    else the apex σ = −a·1. Tangents ``I − D n nᵀ/(nᵀDn)``, ``I − D N (NᵀDN)⁻¹ Nᵀ`` and 0: the exact
    derivatives, piecewise. The general multi-surface return (:func:`_closest_point`) is its
    oracle in the tests.
    """
    D = elasticity.principal_stiffness()
    s = sin_phi
    planes = np.array([[1.0 - s, 0.0, -(1.0 + s)], [0.0, 1.0 - s, -(1.0 + s)], [1.0 - s, -(1.0 + s), 0.0]])
    Dn = planes @ D  # D symmetric: row k is D n_k
    n = t.shape[0]
    order = np.argsort(-t, axis=1, kind="stable")
    ts = np.take_along_axis(t, order, axis=1)
    # einsum, not matmul: no BLAS, whose threads could change the last bits between processes
    f = np.einsum("ni,ki->nk", ts + attraction, planes)  # n_k·σ̃_tr, (n, 3)
    dgamma = f[:, 0] / (planes[0] @ Dn[0])
    stress = ts - dgamma[:, None] * Dn[0]
    A = np.broadcast_to(np.eye(3) - np.outer(Dn[0], planes[0]) / (planes[0] @ Dn[0]), (n, 3, 3)).copy()
    kind = np.full(n, FACE, dtype=np.int8)
    corner = ~((stress[:, 0] >= stress[:, 1]) & (stress[:, 1] >= stress[:, 2]))
    compression = (1.0 + s) * ts[:, 0] - 2.0 * ts[:, 1] + (1.0 - s) * ts[:, 2] < 0.0
    apex = np.zeros(n, dtype=bool)
    for second, on in ((1, corner & compression), (2, corner & ~compression)):
        if not np.any(on):
            continue
        N = planes[[0, second]]  # (2, 3)
        DN = Dn[[0, second]]
        G_inv = np.linalg.inv(N @ DN.T)
        gammas = np.einsum("nk,jk->nj", f[on][:, [0, second]], G_inv)
        edge = ts[on] - np.einsum("nk,ki->ni", gammas, DN)
        ok = np.all(gammas >= 0.0, axis=1) & (edge[:, 0] >= edge[:, 2])
        rows = np.flatnonzero(on)
        stress[rows[ok]] = edge[ok]
        A[rows[ok]] = np.eye(3) - DN.T @ G_inv @ N
        kind[rows[ok]] = EDGE
        apex[rows[~ok]] = True
    stress[apex], A[apex], kind[apex] = -attraction, 0.0, APEX
    inverse = np.argsort(order, axis=1)
    stress = np.take_along_axis(stress, inverse, axis=1)
    A = A[np.arange(n)[:, None, None], inverse[:, :, None], inverse[:, None, :]]
    return stress, A, kind, 1


def _smooth_closest_point(t, criterion, elasticity, scale, max_iter=60):
    """Closest point on a surface smooth everywhere (``criterion.smooth``): one face, no corner.

    The compiled per-point return of :mod:`fem.smooth_return` where the surface describes itself
    as a plain array (``kernel_parameters``: every rounded cone of the project), else
    :func:`smooth_closest_point_vectorised`, which is also its oracle in the tests.
    """
    describe = getattr(criterion, "kernel_parameters", None)
    par = describe() if describe is not None else None
    if par is None:
        return smooth_closest_point_vectorised(t, criterion, elasticity, scale, max_iter)
    from fem.smooth_return import closest_point

    sigma, A, iterations = closest_point(np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(scale, dtype=float),
                                         elasticity.principal_compliance(), par, max_iter, 30)
    return sigma, A, np.full(t.shape[0], FACE, dtype=np.int8), iterations


def smooth_closest_point_vectorised(t, criterion, elasticity, scale, max_iter=60):
    """:func:`_smooth_closest_point` vectorised over the points, through the criterion's interface.

    Newton on ``C(σ − σ_tr) + Δλ ∇F = 0, F = 0`` (:func:`_smooth_newton`) from the trial, and for
    the points it does not bring there from the tip of the surface (trials far beyond a sharply
    rounded tip). F is symmetric in the principal stresses, so an iterate that leaves the
    principal-order sector is the same face with two stresses swapped: no sector test.
    """
    C = elasticity.principal_compliance()
    n = t.shape[0]
    sigma, dlam, converged, iterations, g = _smooth_newton(t, criterion, C, scale, t.copy(), np.zeros(n), max_iter)
    retry = np.flatnonzero(~converged)
    if retry.size:
        tip = np.full((retry.size, 3), -criterion.attraction)
        g_tip = criterion.gradient(tip)
        dlam0 = np.maximum(np.einsum("ni,ni->n", g_tip, np.einsum("ij,nj->ni", C, t[retry] - tip))
                           / np.einsum("ni,ni->n", g_tip, g_tip), 0.0)
        s_r, l_r, c_r, it_r, g_r = _smooth_newton(t[retry], criterion, C, scale[retry], tip, dlam0, max_iter)
        sigma[retry], dlam[retry], converged[retry], g[retry] = s_r, l_r, c_r, g_r
        iterations = max(iterations, it_r)
    # A point that converges from neither start (measured only for trials of 1e12 Pa from a global
    # Newton iterate far off) gets NaN: the caller's line search then shortens that iterate.
    sigma[~converged] = np.nan
    g[~converged] = np.nan
    # Consistent tangent: A = Ξ C − Ξ n nᵀ Ξ C / (nᵀ Ξ n), Ξ = (C + Δλ H)⁻¹; n is the gradient at
    # which the convergence test was passed.
    Xi = _xi(C, dlam, criterion.hessian(sigma))
    Xin = np.einsum("nij,nj->ni", Xi, g)
    XiC = np.einsum("nij,jk->nik", Xi, C)
    nXiC = np.einsum("ni,nij->nj", g, XiC)
    A = XiC - Xin[:, :, None] * nXiC[:, None, :] / np.einsum("ni,ni->n", g, Xin)[:, None, None]
    A[~converged] = np.nan
    return sigma, A, np.full(n, FACE, dtype=np.int8), iterations


def _pyramid_closest_point(t, surface, elasticity, max_iter=80):
    r"""Closest point on a polygonal cone with a hyperbolic apex (:class:`fem.equivalent.RoundedPyramid`).

    The complementary-energy distance of isotropic elasticity splits into a volumetric and a
    deviatoric part, ``(p − p_tr)²/K + |s − s_tr|²/(2G)``, and the surface at p̃ is the section
    polygon scaled by ``ρ(p̃) = √(p̃² − δ²)``. So the return is a convex problem in p̃ alone,

    .. math:: \min_{\tilde p \ge \delta}\ \frac{(\tilde p - \tilde p_{tr})^2}{K}
              + \frac{\operatorname{dist}^2(s_{tr},\ \rho(\tilde p)\,P)}{2G},

    the distance to the scaled polygon taken in closed form: projection onto a face (a FACE
    return, one surface) or onto a corner (an EDGE return: the kink of the UST, where both
    branches are active — Koiter's two-surface return — or a meridian edge). With ``c = h m``
    (face: outward normal m, support h) or ``c = V`` (corner) and ``x = p̃ = √(ρ² + δ²)``, its
    stationarity times ρ/x > 0 is, in ρ,

    .. math:: \psi(\rho) = \frac{(x - \tilde p_{tr})\,\rho}{K x} - \frac{c\cdot s_{tr}}{2G}
              + \frac{|c|^2 \rho}{2G} = 0,

    finite down to the tip (ρ = 0) and linear in ρ for δ = 0; it changes sign once on
    ``[0, max(U_tr, √(p̃_tr² − δ²))]`` (U_tr the gauge of the trial deviator) and is solved by
    Newton safeguarded by bisection. The tangent is the exact derivative of that solution,

    .. math:: \frac{d\sigma}{d\sigma_{tr}} = P_{face} + \Big(\frac{\rho}{x}\mathbf 1 + c\Big)
              \otimes \frac{d\rho}{d\sigma_{tr}}, \qquad
              \frac{d\rho}{d\sigma_{tr}} = \frac{\rho\,\mathbf 1/(3Kx) + c/(2G)}{\psi'},

    ``P_face = P_dev − m mᵀ`` on a face and 0 at a corner: at the kink it carries the curvature of
    the hyperbolic meridian, and near the tip no point gets a zero tangent (the tip is smooth).
    """
    K, G = elasticity.bulk, elasticity.shear
    delta = surface.delta
    n = t.shape[0]
    order = np.argsort(-t, axis=1, kind="stable")
    ts = np.take_along_axis(t, order, axis=1)
    p_tr = ts.mean(axis=1)
    s_tr = ts - p_tr[:, None]
    pt = p_tr + surface.cone_attraction
    V = surface.vertices
    edge = np.diff(V, axis=0)
    length2 = np.einsum("ji,ji->j", edge, edge)
    c_face = surface.supports[:, None] * surface.normals

    def piece(rows, rho):
        """Projection of s_tr onto ρ·P: c, face index, on-face flag, foot, ψ, ψ', x = p̃."""
        s_r, m = s_tr[rows], rho.size
        x = np.sqrt(rho * rho + delta * delta)
        # segment parameter of the foot on each face, clamped to the face
        u = np.einsum("nji,ji->nj", s_r[:, None, :] - rho[:, None, None] * V[None, :-1], edge)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.nan_to_num(np.clip(u / (rho[:, None] * length2[None, :]), 0.0, 1.0))
        feet = rho[:, None, None] * (V[None, :-1] + u[:, :, None] * edge[None])
        d2 = np.einsum("nji,nji->nj", s_r[:, None, :] - feet, s_r[:, None, :] - feet)
        j = np.argmin(d2, axis=1)
        uj = u[np.arange(m), j]
        interior = (uj > 0.0) & (uj < 1.0)
        c = np.where(interior[:, None], c_face[j], V[np.where(uj >= 1.0, j + 1, j)])
        cs = np.einsum("ni,ni->n", c, s_r)
        cc = np.einsum("ni,ni->n", c, c)
        psi = (x - pt[rows]) * rho / (K * x) - cs / (2.0 * G) + cc * rho / (2.0 * G)
        dpsi = (1.0 - pt[rows] * delta * delta / x**3) / K + cc / (2.0 * G)
        return c, j, interior, feet[np.arange(m), j], psi, dpsi, x

    U = np.einsum("ni,ji->nj", s_tr, surface.normals / surface.supports[:, None]).max(axis=1)
    lo = np.zeros(n)
    hi = np.sqrt(np.maximum(U * U, pt * pt - delta * delta))
    rho = hi.copy()
    active = np.ones(n, dtype=bool)
    tol = 1e-14 * (hi + delta + np.abs(pt))
    it = 0
    for it in range(1, max_iter + 1):
        a = np.flatnonzero(active)
        if a.size == 0:
            break
        *_, psi, dpsi, _ = piece(a, rho[a])
        lo[a] = np.where(psi < 0.0, rho[a], lo[a])
        hi[a] = np.where(psi > 0.0, rho[a], hi[a])
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = rho[a] - psi / dpsi
        inside = (newton >= lo[a]) & (newton <= hi[a]) & np.isfinite(newton)
        new = np.where(inside, newton, 0.5 * (lo[a] + hi[a]))
        done = (np.abs(new - rho[a]) <= tol[a]) | (hi[a] - lo[a] <= tol[a]) | (psi == 0.0)
        rho[a] = new
        active[a[done]] = False
    else:
        if np.any(active):
            raise ReturnMappingError(f"rounded-pyramid return did not converge for {int(active.sum())} points")
    c, j, interior, foot, psi, dpsi, x = piece(np.arange(n), rho)
    stress = (x - surface.cone_attraction)[:, None] + foot
    # dρ/dσ_tr, then the tangent of the sorted returned stresses: σ = (x − a)·1 + foot(ρ), dx = (ρ/x) dρ
    drho = ((rho / (3.0 * K * x))[:, None] + c / (2.0 * G)) / dpsi[:, None]
    A = ((rho / x)[:, None] + c)[:, :, None] * drho[:, None, :]
    m = surface.normals[j]
    P_face = (np.eye(3) - 1.0 / 3.0)[None] - m[:, :, None] * m[:, None, :]
    A += np.where(interior[:, None, None], P_face, 0.0)
    kind = np.where(interior, FACE, EDGE).astype(np.int8)
    inverse = np.argsort(order, axis=1)
    stress = np.take_along_axis(stress, inverse, axis=1)
    A = A[np.arange(n)[:, None, None], inverse[:, :, None], inverse[:, None, :]]
    return stress, A, kind, it


def _value_and_gradient(criterion):
    """``x → (F, ∇F)``: the criterion's own combined evaluation where it has one (one pass through
    the invariants for both), else its two functions."""
    combined = getattr(criterion, "value_and_gradient", None)
    if combined is not None:
        return combined
    return lambda x: (criterion.yield_function(x), criterion.gradient(x))


def _smooth_newton(t, criterion, C, scale, sigma, dlam, max_iter, line_search=30):
    """Closest-point Newton from (σ, Δλ) with backtracking on the norm of its residual.

    Near a rounded apex or corner the surface bends over a short length, and a full step from a
    trial far beyond it overshoots; the step is halved until the residual falls.
    Returns σ, Δλ, converged flags, iterations and ∇F at the returned σ.

    F, ∇F and the residual of each point are evaluated once per iterate: those of the accepted
    line-search trial are kept for the next iteration, which starts from that trial.
    """
    n = t.shape[0]
    strain_scale = np.abs(np.einsum("ij,nj->ni", C, t)).max(axis=1) + 1e-300
    sigma, dlam = sigma.copy(), dlam.copy()
    value_and_gradient = _value_and_gradient(criterion)

    def residual(rows, x, lam):
        f, g = value_and_gradient(x)
        r1 = np.einsum("ij,nj->ni", C, x - t[rows]) + lam[:, None] * g
        return r1, f, g, np.sqrt((np.abs(r1) / strain_scale[rows, None]).max(axis=1) ** 2 + (f / scale[rows]) ** 2)

    r1_at, f_at, g_at, merit_at = np.empty((n, 3)), np.empty(n), np.empty((n, 3)), np.empty(n)
    stale = np.ones(n, dtype=bool)  # the kept values are not those of the current iterate
    alive = np.ones(n, dtype=bool)
    converged = np.zeros(n, dtype=bool)
    it = 0
    for it in range(1, max_iter + 1):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        renew = idx[stale[idx]]
        if renew.size:
            r1_at[renew], f_at[renew], g_at[renew], merit_at[renew] = residual(renew, sigma[renew], dlam[renew])
            stale[renew] = False
        r1, f, g, merit = r1_at[idx], f_at[idx], g_at[idx], merit_at[idx]
        ok = (np.abs(f) <= F_TOLERANCE * scale[idx]) & (np.abs(r1).max(axis=1) <= 1e-12 * strain_scale[idx])
        ok &= it > 1
        converged[idx[ok]] = True
        alive[idx[ok]] = False
        idx, r1, f, g, merit = idx[~ok], r1[~ok], f[~ok], g[~ok], merit[~ok]
        if idx.size == 0:
            break
        x = sigma[idx]
        Xi = _xi(C, dlam[idx], criterion.hessian(x))
        Xr = np.einsum("nij,nj->ni", Xi, r1)
        Xn = np.einsum("nij,nj->ni", Xi, g)
        with np.errstate(divide="ignore", invalid="ignore"):
            ddl = (f - np.einsum("ni,ni->n", g, Xr)) / np.einsum("ni,ni->n", g, Xn)
        dsig = -(Xr + ddl[:, None] * Xn)
        solvable = np.all(np.isfinite(dsig), axis=1) & np.isfinite(ddl)
        alive[idx[~solvable]] = False
        keep = np.flatnonzero(solvable)
        idx, x, dsig, ddl, merit = idx[keep], x[keep], dsig[keep], ddl[keep], merit[keep]
        alpha = np.ones(idx.size)
        pending = np.ones(idx.size, dtype=bool)
        for _ in range(line_search):
            j = np.flatnonzero(pending)
            if j.size == 0:
                break
            r1_j, f_j, g_j, m = residual(idx[j], x[j] + alpha[j, None] * dsig[j],
                                         np.maximum(dlam[idx[j]] + alpha[j] * ddl[j], 0.0))
            better = m < merit[j]
            b = idx[j[better]]
            r1_at[b], f_at[b], g_at[b], merit_at[b] = r1_j[better], f_j[better], g_j[better], m[better]
            pending[j[better]] = False
            alpha[j[~better]] *= 0.5
        stale[idx[pending]] = True
        sigma[idx] = x + alpha[:, None] * dsig
        dlam[idx] = np.maximum(dlam[idx] + alpha * ddl, 0.0)
    return sigma, dlam, converged, it, g_at


def _face_projection(ts, criterion, C, scale, max_iter, start=None, sector=True):
    """Closest-point Newton on a smooth face; returns σ, tangent, converged flags, iterations.

    ``start`` optionally gives the initial (σ, Δλ); by default Newton starts from the trial.
    ``sector``: stop an iterate that leaves the principal-order sector (a piecewise surface).
    """
    n = ts.shape[0]
    sigma = ts.copy() if start is None else start[0].copy()
    dlam = np.zeros(n) if start is None else start[1].copy()
    converged = np.zeros(n, dtype=bool)
    alive = np.ones(n, dtype=bool)
    strain_scale = np.abs(np.einsum("ij,nj->ni", C, ts)).max(axis=1) + 1e-300
    it = 0
    for it in range(1, max_iter + 1):
        a = np.flatnonzero(alive)
        if a.size == 0:
            break
        x = sigma[a]
        f = criterion.yield_function(x)
        g = criterion.gradient(x)
        H = criterion.hessian(x)
        r1 = np.einsum("ij,nj->ni", C, x - ts[a]) + dlam[a, None] * g
        ok = (np.abs(f) <= F_TOLERANCE * scale[a]) & (np.abs(r1).max(axis=1) <= 1e-12 * strain_scale[a])
        if it > 1:
            converged[a[ok]] = True
            alive[a[ok]] = False
        step = ~ok | (it == 1)
        b = a[step]
        if b.size == 0:
            continue
        # Eliminate σ: dΔλ = (F − nᵀΞ r1)/(nᵀΞ n), dσ = −Ξ (r1 + dΔλ n), Ξ = (C + Δλ H)⁻¹.
        Xi = _xi(C, dlam[b], H[step])
        Xr = np.einsum("nij,nj->ni", Xi, r1[step])
        Xn = np.einsum("nij,nj->ni", Xi, g[step])
        with np.errstate(divide="ignore", invalid="ignore"):
            ddl = (f[step] - np.einsum("ni,ni->n", g[step], Xr)) / np.einsum("ni,ni->n", g[step], Xn)
        delta = np.concatenate([-(Xr + ddl[:, None] * Xn), ddl[:, None]], axis=1)
        solvable = np.all(np.isfinite(delta), axis=1)
        delta[~solvable] = 0.0
        sigma[b] += delta[:, :3]
        dlam[b] += delta[:, 3]
        alive[b[~solvable]] = False
        # An iterate that has left the principal-order sector is heading for a corner (or is
        # oscillating between two faces): leave it to the corner search, which is exact there.
        out = (sigma[b, 0] - sigma[b, 1] < -1e-10 * scale[b]) | (sigma[b, 1] - sigma[b, 2] < -1e-10 * scale[b])
        if sector and it > 1:
            alive[b[out]] = False
    converged &= dlam >= 0.0
    # Consistent tangent on the face: A = Ξ C − Ξ n nᵀ Ξ C / (nᵀ Ξ n), Ξ = (C + Δλ H)⁻¹.
    A = np.zeros((n, 3, 3))
    c = np.flatnonzero(converged)
    if c.size:
        g = criterion.gradient(sigma[c])
        H = criterion.hessian(sigma[c])
        Xi = _xi(C, dlam[c], H)
        Xin = np.einsum("nij,nj->ni", Xi, g)
        XiC = np.einsum("nij,jk->nik", Xi, C)
        nXiC = np.einsum("ni,nij->nj", g, XiC)
        A[c] = XiC - Xin[:, :, None] * nXiC[:, None, :] / np.einsum("ni,ni->n", g, Xin)[:, None, None]
    return sigma, A, converged, it


def _xi(C, dlam, H):
    """Ξ = (C + Δλ H)⁻¹ per point, (n, 3, 3); the elastic stiffness where the surface is planar."""
    n = dlam.shape[0]
    planar = ~np.any(H != 0.0, axis=(1, 2))
    Xi = np.empty((n, 3, 3))
    Xi[planar] = np.linalg.inv(C)
    curved = ~planar
    if np.any(curved):
        M = C + dlam[curved, None, None] * H[curved]
        ok = np.all(np.isfinite(M), axis=(1, 2)) & (np.abs(np.linalg.det(np.where(
            np.all(np.isfinite(M), axis=(1, 2))[:, None, None], M, np.eye(3)))) > 0)
        Xc = np.full(M.shape, np.nan)
        Xc[ok] = np.linalg.inv(M[ok])
        Xi[curved] = Xc
    return Xi


def _meridian_point(ts, C, geometry, theta, scale, clamp=True):
    """Closest point (C-norm) on the straight meridian at Lode angle θ; (point, p, line data);
    ``clamp=False``: on the whole line, beyond the apex too."""
    r0, r1 = geometry.meridian(theta)
    e = lode_direction(theta)
    x0 = r0[:, None] * e
    tdir = 1.0 + r1[:, None] * e
    Ct = np.einsum("ij,nj->ni", C, tdir)
    p = np.einsum("ni,ni->n", Ct, ts - x0) / np.einsum("ni,ni->n", Ct, tdir)
    if clamp and np.isfinite(geometry.apex):
        p = np.maximum(p, geometry.apex)
    x = x0 + p[:, None] * tdir
    return x, p, tdir, Ct


def _apex_for_every_meridian(ts, C, geometry, scale):
    """(N,) bool: sorted trials whose closest point on every meridian line is the apex, for a
    polygonal section (all False for any other, or a cylinder)."""
    corners = section_corners(geometry.criterion) if np.isfinite(geometry.apex) else None
    if not corners:
        return np.zeros(ts.shape[0], dtype=bool)
    below = np.ones(ts.shape[0], dtype=bool)
    for theta in corners:
        _, p, _, _ = _meridian_point(ts, C, geometry, np.full(ts.shape[0], float(theta)), scale, clamp=False)
        below &= p <= geometry.apex
    return below


def _corner_projection(ts, C, geometry, scale, elasticity, iterations=60, apex_test=True):
    """Minimise the C-distance over meridian lines (golden section in θ), for corner points;
    ``apex_test=False`` searches the apex points too (the oracle of the test)."""
    def distance(theta):
        x, *_ = _meridian_point(ts, C, geometry, theta, scale)
        dx = x - ts
        return np.einsum("ni,ij,nj->n", dx, C, dx)

    n = ts.shape[0]
    theta = np.full(n, np.nan)
    # A polygonal section (MC, UST) is straight between its corners, so each face's meridian rays
    # are positive combinations of the two corner rays beside it: a trial whose projection onto
    # every corner's meridian falls below the apex projects onto the apex from every θ. Those
    # points (384 of the 442 searched in MC's own footing run at level 0: the ground beside the
    # footing) need no search.
    at_apex = _apex_for_every_meridian(ts, C, geometry, scale) if apex_test else np.zeros(n, dtype=bool)
    theta[at_apex] = -30.0
    # Most other corner points of MC-like surfaces sit on a meridian edge: the distance grows from
    # the edge into the sector. Test both edges first; search only the rest.
    h = 1e-5
    f_c, f_c_in = distance(np.full(n, -30.0)), distance(np.full(n, -30.0 + h))
    f_e, f_e_in = distance(np.full(n, 30.0)), distance(np.full(n, 30.0 - h))
    at_c = (f_c < f_c_in) & (f_c <= f_e) & ~at_apex
    at_e = (f_e < f_e_in) & (f_e < f_c) & ~at_c & ~at_apex
    theta[at_c], theta[at_e] = -30.0, 30.0
    search = np.flatnonzero(~(at_c | at_e | at_apex))
    if search.size:
        theta[search] = _golden_theta(ts[search], C, geometry, scale[search], iterations)
    x, p, tdir, Ct = _meridian_point(ts, C, geometry, theta, scale)
    at_apex = np.isfinite(geometry.apex) & (p <= geometry.apex)
    kind = np.where(at_apex, APEX, EDGE).astype(np.int8)
    A = tdir[:, :, None] * Ct[:, None, :] / np.einsum("ni,ni->n", Ct, tdir)[:, None, None]
    A[at_apex] = 0.0
    x[at_apex] = geometry.apex
    return x, A, kind, theta


def _golden_theta(ts, C, geometry, scale, iterations):
    """Lode angle (deg) of the closest meridian line, golden-section search on [−30°, 30°]."""
    def distance(theta):
        x, *_ = _meridian_point(ts, C, geometry, theta, scale)
        dx = x - ts
        return np.einsum("ni,ij,nj->n", dx, C, dx)

    lo = np.full(ts.shape[0], -30.0)
    hi = np.full(ts.shape[0], 30.0)
    golden = 0.5 * (np.sqrt(5.0) - 1.0)
    a = hi - golden * (hi - lo)
    b = lo + golden * (hi - lo)
    fa, fb = distance(a), distance(b)
    for _ in range(iterations):
        left = fa <= fb
        hi = np.where(left, b, hi)
        lo = np.where(left, lo, a)
        new = np.where(left, hi - golden * (hi - lo), lo + golden * (hi - lo))
        fnew = distance(new)
        a, b, fa, fb = (np.where(left, new, b), np.where(left, a, new),
                        np.where(left, fnew, fb), np.where(left, fa, fnew))
    theta = 0.5 * (lo + hi)
    # The search ends within rounding of a meridian edge: put it on the edge exactly.
    return np.where(theta < -30.0 + 1e-7, -30.0, np.where(theta > 30.0 - 1e-7, 30.0, theta))
