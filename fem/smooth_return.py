r"""Compiled closest-point return onto a rounded smooth cone, one stress point at a time.

Contract
--------
``closest_point(trial, scale, C, parameters, max_iter, line_search) -> (stress, tangent, iterations)``
is :func:`fem.return_map._smooth_newton` and the tangent of :func:`fem.return_map._smooth_closest_point`
for each point on its own: the same Newton iteration on ``C(σ − σ_tr) + Δλ ∇F = 0, F = 0`` with
the same backtracking on the same merit, the same convergence test, the same restart from the
tip for a point that does not converge from its trial, and the consistent tangent
``A = Ξ C − Ξ n nᵀ Ξ C / (nᵀ Ξ n)``, Ξ = (C + Δλ H)⁻¹. A point that converges from neither start
gets NaN. ``trial`` (N, 3) Pa compression positive in any order, ``scale`` (N,) Pa the stress level
of each point, ``C`` (3, 3) 1/Pa the principal compliance, ``parameters`` the surface as the
plain array of :meth:`fem.equivalent.Rounded.kernel_parameters`; returns (N, 3), (N, 3, 3) and the
largest iteration count.

Why per point
-------------
The vectorised return keeps every numpy pass going while one point of thousands still iterates:
in a Lade–Duncan own run a median of 107 passes per update served 14.6 evaluations per point
(fem/README.md, "Where the time goes"). Here each point stops when it converges, and F, ∇F, ∇²F
are one pass through the invariants and the section (Lade–Duncan's cubic root included), kept
with the accepted line-search trial for the next iterate.

The surface
-----------
:class:`fem.equivalent.Rounded` around any number of :class:`~fem.equivalent.Shifted` and
:class:`~fem.equivalent.Scaled` wrappers of a ``criteria.conical`` cone with section
``ρ(ς)``, ς = sin 3θ: with p̃ = p + a (a the shifted attraction), q' = q/f (f the product of the
scale factors), h = ρ_c/ρ,

.. math:: F_b = q' h(\varsigma) - M_c \tilde p, \qquad g = F_b + k \tilde p, \qquad
          F = \sqrt{g^2 + (k\delta)^2} - k \tilde p .

Sections: a constant (Drucker–Prager), Van Eekelen's ``α(1 − βς)^n`` and the cubic of
Lade–Duncan and Matsuoka–Nakai (:func:`criteria.conical.smallest_cubic_root`, the same safeguarded
Newton). Plain arrays in and out; no Python object reaches the compiled code; the Numba options
are those of :mod:`fem.jit`.
"""
from __future__ import annotations

import math

import numpy as np

from fem.jit import jit

#: section kinds of ``parameters[KIND]``
DRUCKER_PRAGER, VAN_EEKELEN, CUBIC = 0, 1, 2
#: layout of the parameter array
KIND, P0, P1, P2, RHO_C, M_C, INV_FACTOR, ATTRACTION, K, DELTA, TIP = range(11)
SIZE = 11
#: the yield condition accepted as met, relative to the stress level (fem.return_map.F_TOLERANCE)
F_TOLERANCE = 1e-13

_K3 = -1.5 * math.sqrt(3.0)


@jit
def _section(par, sig):
    """ρ, dρ/dς, d²ρ/dς² of the section at ς = sin 3θ."""
    kind = int(par[KIND])
    if kind == DRUCKER_PRAGER:
        return par[P0], 0.0, 0.0
    if kind == VAN_EEKELEN:
        alpha, beta, n = par[P0], par[P1], par[P2]
        u = 1.0 - beta * sig
        return (alpha * u**n, -alpha * n * beta * u ** (n - 1.0),
                alpha * n * (n - 1.0) * beta**2 * u ** (n - 2.0))
    A, B, C = par[P0], par[P1], par[P2]
    a = A * sig
    rho0 = math.sqrt(C / B)
    if sig >= 0.0:
        lo, hi = 0.0, rho0
    else:
        lo, hi = rho0, 2.0 * B / (3.0 * A)
    rho = rho0
    for _ in range(60):
        g = (a * rho + B) * rho * rho - C
        if g > 0.0:
            hi = rho
        else:
            lo = rho
        step = rho - g / ((3.0 * a * rho + 2.0 * B) * rho)
        if not (step >= lo and step <= hi):
            step = 0.5 * (lo + hi)
        done = abs(step - rho) <= 1e-15 * rho
        rho = step
        if done:
            break
    D = 3.0 * A * sig * rho**2 + 2.0 * B * rho
    drho = -A * rho**3 / D
    dD = 3.0 * A * rho**2 + (6.0 * A * sig * rho + 2.0 * B) * drho
    d2rho = -(3.0 * A * rho**2 * drho * D - A * rho**3 * dD) / D**2
    return rho, drho, d2rho


@jit
def surface(par, x, grad, hess):
    """F of the rounded cone at principal stresses ``x`` (3,); ∇F into ``grad`` (3,), ∇²F into ``hess`` (3, 3)."""
    p = (x[0] + x[1] + x[2]) / 3.0
    k = par[INV_FACTOR]
    d0, d1, d2 = k * (x[0] - p), k * (x[1] - p), k * (x[2] - p)
    jj2 = 0.5 * (d0 * d0 + d1 * d1 + d2 * d2)
    jj3 = d0 * d1 * d2
    p_shift = p + par[ATTRACTION]
    q = math.sqrt(3.0 * jj2)
    axis = q <= 1e-13 * (abs(p_shift) + q + 1e-300)
    if axis:
        jj2 = 1.0
        sig = 0.0
    else:
        sig = min(max(_K3 * jj3 / jj2**1.5, -1.0), 1.0)
    rho_c, M_c, kr = par[RHO_C], par[M_C], par[K]
    rho, drho, d2rho = _section(par, sig)
    h = rho_c / rho
    f_base = q * h - M_c * p_shift
    g = f_base + kr * p_shift
    root = math.sqrt(g * g + (kr * par[DELTA]) ** 2)
    ratio = g / root
    curvature = (kr * par[DELTA]) ** 2 / root**3
    d = (d0, d1, d2)
    if axis:
        # the limit along the axis (as criteria.conical): ∇F_b = −M_c/3, ∇²F_b = 0
        for i in range(3):
            grad[i] = -M_c / 3.0 + kr / 3.0
        for i in range(3):
            for j in range(3):
                hess[i, j] = curvature * grad[i] * grad[j]
        for i in range(3):
            grad[i] = ratio * grad[i] - kr / 3.0
        return root - kr * p_shift
    dh = -rho_c * drho / rho**2
    d2h = -rho_c * (d2rho / rho**2 - 2.0 * drho**2 / rho**3)
    c = (2.0 / 3.0) * jj2
    dJ3 = (d0 * d0 - c, d1 * d1 - c, d2 * d2 - c)
    dq = (1.5 * d0 / q, 1.5 * d1 / q, 1.5 * d2 / q)
    j15, j25, j35 = jj2**1.5, jj2**2.5, jj2**3.5
    dsig = (_K3 * (dJ3[0] / j15 - 1.5 * jj3 * d0 / j25), _K3 * (dJ3[1] / j15 - 1.5 * jj3 * d1 / j25),
            _K3 * (dJ3[2] / j15 - 1.5 * jj3 * d2 / j25))
    # ∇F_b + k/3 of the scaled cone: its deviatoric part times 1/f (sums to zero), then the rounding
    for i in range(3):
        grad[i] = k * (h * dq[i] + q * dh * dsig[i]) - M_c / 3.0 + kr / 3.0
    for i in range(3):
        for j in range(3):
            P = (1.0 if i == j else 0.0) - 1.0 / 3.0
            d2J3 = (2.0 * d[i] if i == j else 0.0) - (2.0 / 3.0) * (d[i] + d[j])
            d2q = 1.5 * P / q - 2.25 * d[i] * d[j] / q**3
            d2sig = _K3 * (d2J3 / j15 - 1.5 * (dJ3[i] * d[j] + d[i] * dJ3[j]) / j25
                           - 1.5 * jj3 * P / j25 + 3.75 * jj3 * d[i] * d[j] / j35)
            H = h * d2q + dh * (dq[i] * dsig[j] + dsig[i] * dq[j]) + q * (d2h * dsig[i] * dsig[j] + dh * d2sig)
            hess[i, j] = ratio * k * k * H + curvature * grad[i] * grad[j]
    for i in range(3):
        grad[i] = ratio * grad[i] - kr / 3.0
    return root - kr * p_shift


@jit
def _inverse(M, out):
    """``out`` = M⁻¹ of a 3×3 matrix by its adjugate; False if M is singular or not finite."""
    c00 = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    c01 = M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]
    c02 = M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]
    det = M[0, 0] * c00 + M[0, 1] * c01 + M[0, 2] * c02
    if not (math.isfinite(det) and det != 0.0):
        return False
    out[0, 0], out[1, 0], out[2, 0] = c00 / det, c01 / det, c02 / det
    out[0, 1] = (M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]) / det
    out[1, 1] = (M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]) / det
    out[2, 1] = (M[0, 1] * M[2, 0] - M[0, 0] * M[2, 1]) / det
    out[0, 2] = (M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]) / det
    out[1, 2] = (M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]) / det
    out[2, 2] = (M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]) / det
    return True


@jit
def _xi(C, C_inv, dlam, H, out, work):
    """Ξ = (C + Δλ H)⁻¹ into ``out`` (C⁻¹ where H = 0; ``work`` (3, 3) is overwritten); False where
    it does not exist."""
    planar = True
    for i in range(3):
        for j in range(3):
            if H[i, j] != 0.0:
                planar = False
    if planar:
        out[:, :] = C_inv
        return True
    for i in range(3):
        for j in range(3):
            work[i, j] = C[i, j] + dlam * H[i, j]
    return _inverse(work, out)


@jit
def _residual(par, C, t, x, lam, strain_scale, scale, r1, g, H):
    """F, and r1 = C(x − t) + Δλ ∇F into ``r1``, ∇F, ∇²F; returns (F, merit)."""
    f = surface(par, x, g, H)
    worst = 0.0
    for i in range(3):
        r1[i] = C[i, 0] * (x[0] - t[0]) + C[i, 1] * (x[1] - t[1]) + C[i, 2] * (x[2] - t[2]) + lam * g[i]
        worst = max(worst, abs(r1[i]) / strain_scale)
    if not math.isfinite(worst) or not math.isfinite(f):
        return f, math.nan
    return f, math.sqrt(worst * worst + (f / scale) ** 2)


@jit
def _newton(par, C, C_inv, t, scale, sigma, dlam, max_iter, line_search, g, H, vectors, Xi, H_y):
    """Closest-point Newton from (σ, Δλ) for one point: σ in place; returns (Δλ, converged, iterations).

    ∇F and ∇²F at the returned σ are left in ``g`` and ``H``; ``vectors`` (7, 3), ``Xi`` and
    ``H_y`` (3, 3) are work space (allocated once per call of :func:`closest_point`, not per point).
    """
    strain_scale = 1e-300
    for i in range(3):
        strain_scale = max(strain_scale, abs(C[i, 0] * t[0] + C[i, 1] * t[1] + C[i, 2] * t[2]) + 1e-300)
    r1, Xr, Xn, dsig, y, r1_y, g_y = vectors[0], vectors[1], vectors[2], vectors[3], vectors[4], vectors[5], vectors[6]
    f, merit = _residual(par, C, t, sigma, dlam, strain_scale, scale, r1, g, H)
    for it in range(1, max_iter + 1):
        if it > 1 and abs(f) <= F_TOLERANCE * scale:
            worst = 0.0
            for i in range(3):
                worst = max(worst, abs(r1[i]))
            if worst <= 1e-12 * strain_scale:
                return dlam, True, it
        if not _xi(C, C_inv, dlam, H, Xi, H_y):  # H_y is free until the line search
            return dlam, False, it
        gXr = gXn = 0.0
        for i in range(3):
            Xr[i] = Xi[i, 0] * r1[0] + Xi[i, 1] * r1[1] + Xi[i, 2] * r1[2]
            Xn[i] = Xi[i, 0] * g[0] + Xi[i, 1] * g[1] + Xi[i, 2] * g[2]
            gXr += g[i] * Xr[i]
            gXn += g[i] * Xn[i]
        ddl = (f - gXr) / gXn
        if not math.isfinite(ddl):
            return dlam, False, it
        for i in range(3):
            dsig[i] = -(Xr[i] + ddl * Xn[i])
            if not math.isfinite(dsig[i]):
                return dlam, False, it
        alpha = 1.0
        accepted = False
        for _ in range(line_search):
            for i in range(3):
                y[i] = sigma[i] + alpha * dsig[i]
            f_y, m = _residual(par, C, t, y, max(dlam + alpha * ddl, 0.0), strain_scale, scale, r1_y, g_y, H_y)
            if m < merit:
                f, merit = f_y, m
                r1[:] = r1_y
                g[:] = g_y
                H[:, :] = H_y
                accepted = True
                break
            alpha *= 0.5
        for i in range(3):
            sigma[i] = sigma[i] + alpha * dsig[i]
        dlam = max(dlam + alpha * ddl, 0.0)
        if not accepted:
            f, merit = _residual(par, C, t, sigma, dlam, strain_scale, scale, r1, g, H)
    return dlam, False, max_iter


@jit
def closest_point(trial, scale, C, par, max_iter, line_search):
    """Return every point of ``trial`` (N, 3) onto the rounded cone ``par``; see the module contract."""
    n = trial.shape[0]
    stress = np.empty((n, 3))
    tangent = np.empty((n, 3, 3))
    C_inv = np.empty((3, 3))
    _inverse(C, C_inv)
    g = np.empty(3)
    H = np.empty((3, 3))
    Xi = np.empty((3, 3))
    Xin = np.empty(3)
    nXiC = np.empty(3)
    XiC = np.empty((3, 3))
    sigma = np.empty(3)
    g_tip = np.empty(3)
    H_tip = np.empty((3, 3))
    tip = np.full(3, par[TIP])
    vectors = np.empty((7, 3))
    Xi_work = np.empty((3, 3))
    H_y = np.empty((3, 3))
    iterations = 0
    for m in range(n):
        t = trial[m]
        sigma[:] = t
        dlam, converged, it = _newton(par, C, C_inv, t, scale[m], sigma, 0.0, max_iter, line_search, g, H,
                                      vectors, Xi_work, H_y)
        iterations = max(iterations, it)
        if not converged:
            surface(par, tip, g_tip, H_tip)
            num = den = 0.0
            for i in range(3):
                num += g_tip[i] * (C[i, 0] * (t[0] - tip[0]) + C[i, 1] * (t[1] - tip[1]) + C[i, 2] * (t[2] - tip[2]))
                den += g_tip[i] * g_tip[i]
            sigma[:] = tip
            dlam, converged, it = _newton(par, C, C_inv, t, scale[m], sigma, max(num / den, 0.0), max_iter,
                                          line_search, g, H, vectors, Xi_work, H_y)
            iterations = max(iterations, it)
        if not converged or not _xi(C, C_inv, dlam, H, Xi, H_tip):
            stress[m, :] = math.nan
            tangent[m, :, :] = math.nan
            continue
        stress[m, :] = sigma
        gXin = 0.0
        for i in range(3):
            Xin[i] = Xi[i, 0] * g[0] + Xi[i, 1] * g[1] + Xi[i, 2] * g[2]
            gXin += g[i] * Xin[i]
            for j in range(3):
                XiC[i, j] = Xi[i, 0] * C[0, j] + Xi[i, 1] * C[1, j] + Xi[i, 2] * C[2, j]
        for j in range(3):
            nXiC[j] = g[0] * XiC[0, j] + g[1] * XiC[1, j] + g[2] * XiC[2, j]
        for i in range(3):
            for j in range(3):
                tangent[m, i, j] = XiC[i, j] - Xin[i] * nXiC[j] / gXin
    return stress, tangent, iterations
