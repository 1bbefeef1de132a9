r"""Fitting criteria to failure points, and choosing the one handed to the FEM.

Error measure. For failure point i at mean stress p_i and Lode angle θ_i with deviatoric radius
r_i, the residual is the relative error of the surface radius at the point's own p and θ,

.. math:: e_i = \frac{r_{model}(p_i, \theta_i)}{r_i} - 1,

minimised in the least-squares sense by :func:`scipy.optimize.least_squares` (``dogbox``,
bounded, restarted from its answer until the cost stops falling) over parameters mapped onto the valid region of each criterion (below), from
several starts. Reported: the parameters, ``rms_rel`` = √(mean e²), ``max_rel`` = max |e|,
``n_points``, ``n_fitted`` (k) and the information criteria

.. math:: \mathrm{AIC} = n\ln(\mathrm{RSS}/n) + 2k, \quad
          \mathrm{AICc} = \mathrm{AIC} + \frac{2k(k+1)}{n-k-1}, \quad
          \mathrm{BIC} = n\ln(\mathrm{RSS}/n) + k\ln n,

with RSS/n floored at (1e-12)² so that exact fits stay finite (they then rank by 2k: the simpler
criterion wins a tie). AICc is undefined (None) when n ≤ k + 1; selection then falls back to AIC.

Valid regions, kept by construction of the fitted variables rather than by penalties:

* MC, LD, MN: φ ∈ [0.01°, 89°]; DP: M ∈ [1e-4, 2.999].
* UST: (α2, v, u) ∈ box; α1 = lo + v(hi − lo) with lo = 2α2/(α2+1), hi = 2α2 − 1 (the α1 range
  for which B_min(α1, α2) ≤ 1), and B = B_min + u(1 − B_min)
  (:func:`criteria.unified_strength.ust_B_min`), so α1 and α2 remain the compression and
  extension strength ratios.
* VE: (α, n, t) ∈ box; β = β_lo(n) + t(β_hi(n) − β_lo(n)) with the convexity interval
  (β_lo, β_hi) computed from the curvature of the section for each trial n
  (:func:`criteria.van_eekelen.ve_beta_bounds`), so the fit never leaves the convex region.
* With ``fit_cohesion`` every criterion gets c ≥ 0 as one more variable (scaled by the mean p);
  for DP, which has no c, that variable is its apex shift a = k/M.

Nothing here assumes that extension is stronger or weaker than compression: UST has independent
α1 and α2, VE's β takes either sign, and the starts include both.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from criteria.base import Criterion, mohr_coulomb_sin_phi
from criteria.drucker_prager import DruckerPrager
from criteria.errors import CriterionParameterError, FailurePointsError, InsufficientPointsError
from criteria.lade_duncan import LadeDuncan
from criteria.matsuoka_nakai import MatsuokaNakai
from criteria.mohr_coulomb import MohrCoulomb
from criteria.points import FailurePoints
from criteria.unified_strength import UnifiedStrength, alpha_from_phi, ust_B_min
from criteria.van_eekelen import VanEekelen, ve_beta_bounds

#: Floor of RSS/n in the information criteria (relative error 1e-12: round-off level).
RSS_FLOOR = 1e-24
#: Residual returned for parameters the criterion refuses (never reached at an optimum).
REFUSED_RESIDUAL = 10.0
ERROR_MEASURE = "relative error of the deviatoric radius r at each point's own p and Lode angle"
#: Criteria whose shape needs points at several Lode angles, and how many distinct angles.
SHAPE_ANGLES = {"MC": 1, "DP": 1, "LD": 1, "MN": 1, "UST": 3, "VE": 3}
#: The shape parameter held fixed when the points span too few Lode angles to fit it (two: say
#: triaxial compression and extension only), with its stated value: UST's B = 0.5, as in the seed
#: study; VE's n = -0.229, the exponent van Eekelen (1980, "Isotropic yield surfaces in three
#: dimensions for use in soil mechanics", Int. J. Numer. Anal. Meth. Geomech. 4, 89-101) found
#: optimal as regards convexity. The two remaining parameters (the compression and extension
#: strengths) then need two Lode angles.
FIXED_SHAPE = {"UST": ("B", 0.5), "VE": ("n", -0.229)}
FIXED_SHAPE_ANGLES = 2


class FitError(ValueError):
    """A fit that cannot be carried out with the data given (the message says why)."""


@dataclass(frozen=True)
class FitResult:
    """A fitted criterion with its residual statistics."""

    criterion: Criterion
    method: str  #: "least_squares" or "reference"
    residuals: np.ndarray = field(repr=False)  #: (n,) relative errors e_i
    n_fitted: int  #: number of fitted parameters k
    fixed: dict = field(default_factory=dict)  #: parameter -> value held fixed, not fitted (FIXED_SHAPE)

    @property
    def n_points(self) -> int:
        return int(self.residuals.size)

    @property
    def rms_rel(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))

    @property
    def max_rel(self) -> float:
        return float(np.max(np.abs(self.residuals)))

    def _log_likelihood_term(self) -> float:
        n = self.n_points
        return n * math.log(max(float(np.sum(self.residuals**2)) / n, RSS_FLOOR))

    @property
    def aic(self) -> float:
        return self._log_likelihood_term() + 2 * self.n_fitted

    @property
    def aicc(self) -> float | None:
        n, k = self.n_points, self.n_fitted
        if n - k - 1 <= 0:
            return None
        return self.aic + 2 * k * (k + 1) / (n - k - 1)

    @property
    def bic(self) -> float:
        return self._log_likelihood_term() + self.n_fitted * math.log(self.n_points)

    def information(self, which: str) -> float | None:
        """The information criterion ``which`` ("aic", "aicc", "bic")."""
        return {"aic": self.aic, "aicc": self.aicc, "bic": self.bic}[which]

    def fit_dict(self) -> dict:
        out = {"rms_rel": self.rms_rel, "max_rel": self.max_rel, "aic": self.aic, "aicc": self.aicc,
               "bic": self.bic, "n_points": self.n_points, "n_fitted": self.n_fitted, "method": self.method,
               "error_measure": ERROR_MEASURE}
        if self.fixed:
            out["fixed"] = dict(self.fixed)
        return out

    def to_dict(self) -> dict:
        """``{"criterion", "params", "units", "fit": {...}}`` as in criteria.json."""
        return {**self.criterion.to_dict(), "fit": self.fit_dict()}


def relative_residuals(criterion: Criterion, points: FailurePoints) -> np.ndarray:
    """e_i = r_model(p_i, θ_i)/r_i − 1, shape (n,)."""
    return criterion.radius(points.p, points.lode_angle) / points.r - 1.0


# --- parametrisations -----------------------------------------------------------------------------

@dataclass(frozen=True)
class _Map:
    build: Callable[[np.ndarray, float], Criterion]  # (x, c) -> criterion
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    starts: Callable[[FailurePoints], list[np.ndarray]]


def _mc_angles(points: FailurePoints) -> np.ndarray:
    """Per-point MC friction angle (deg) at the point's own θ (cohesionless)."""
    sp = mohr_coulomb_sin_phi(points.r / points.p, points.lode_angle)
    return np.degrees(np.arcsin(np.clip(sp, 1e-6, 0.9998)))


def _phi_starts(points):
    phis = _mc_angles(points)
    return [np.array([float(np.clip(np.median(phis), 1.0, 85.0))]), np.array([30.0])]


def _dp_starts(points):
    return [np.array([float(np.clip(np.median(points.q / points.p), 0.05, 2.9))])]


def _ust_alpha1_range(alpha2, B=1.0):
    """The α1 for which B >= B_min(α1, α2): ((1+B)α2/(1+Bα2), (1+B)α2 − B)."""
    return (1.0 + B) * alpha2 / (1.0 + B * alpha2), (1.0 + B) * alpha2 - B


def _ust_build(x, c):
    alpha2, v, u = x
    lo, hi = _ust_alpha1_range(alpha2)
    alpha1 = lo + v * (hi - lo)
    b_min = ust_B_min(alpha1, alpha2)
    return UnifiedStrength(alpha1=alpha1, alpha2=alpha2, B=b_min + u * (1.0 - b_min), c=c)


def _ust_fixed_build(B):
    def build(x, c):
        alpha2, v = x
        lo, hi = _ust_alpha1_range(alpha2, B)
        return UnifiedStrength(alpha1=lo + v * (hi - lo), alpha2=alpha2, B=B, c=c)
    return build


def _ust_starts_for(B=None):
    """Starts (α2, v, u), or (α2, v) with B fixed, from the compression and extension MC angles."""
    def starts(points):
        phis = _mc_angles(points)
        theta = points.lode_angle
        a_c = float(alpha_from_phi(np.median(phis[theta <= np.min(theta) + 1.0])))
        a_e = float(alpha_from_phi(np.median(phis[theta >= np.max(theta) - 1.0])))
        out = []
        for a1, a2 in ((a_c, a_e), (a_c, a_c), (a_e, a_e)):
            a2 = max(a2, 1.0001)
            lo, hi = _ust_alpha1_range(a2, 1.0 if B is None else B)
            v = float(np.clip((a1 - lo) / (hi - lo), 0.0, 1.0))
            out += [np.array([a2, v, u]) for u in (0.2, 0.6)] if B is None else [np.array([a2, v])]
        return out
    return starts


def _ve_beta(n, t):
    lo, hi = ve_beta_bounds(float(n))
    lo, hi = max(lo, -0.999999), min(hi, 0.999999)
    return lo + t * (hi - lo)


def _ve_build(x, c):
    alpha, n, t = x
    return VanEekelen(alpha=alpha, beta=_ve_beta(n, t), n=n, c=c)


def _ve_fixed_build(n):
    def build(x, c):
        alpha, t = x
        return VanEekelen(alpha=alpha, beta=_ve_beta(n, t), n=n, c=c)
    return build


def _ve_starts_for(n_bounds, fixed_n=None):
    """Starts (α, n, t) over a few exponents within ``n_bounds``, or (α, t) at ``fixed_n``."""
    def starts(points):
        theta = points.lode_angle
        rho = points.r / points.p
        rc = float(np.median(rho[theta <= np.min(theta) + 1.0]))
        re = float(np.median(rho[theta >= np.max(theta) - 1.0]))
        out = []
        for n in (-0.5, -0.2, 0.2) if fixed_n is None else (fixed_n,):
            if fixed_n is None and not n_bounds[0] <= n <= n_bounds[1]:
                continue
            lo, hi = ve_beta_bounds(n)
            # (1+β)/(1−β) = (ρc/ρe)^(1/n), the extreme angles taken as the corners
            beta = float(np.clip(math.tanh(math.log(max(rc, 1e-6) / max(re, 1e-6)) / (2.0 * n)), lo * 0.98, hi * 0.98))
            alpha = rc / (1.0 + beta) ** n
            t = float(np.clip((beta - lo) / (hi - lo), 0.0, 1.0))
            alpha = float(np.clip(alpha, 1e-3, 2.4))
            out.append(np.array([alpha, n, t]) if fixed_n is None else np.array([alpha, t]))
        return out
    return starts


def parametrisation(name: str, ve_n_bounds=(-1.0, 1.0), *, fixed_shape: bool = False) -> _Map:
    """The fitted variables of criterion ``name`` (see the module docstring); with ``fixed_shape``
    those of UST or VE with the shape parameter of :data:`FIXED_SHAPE` held at its value."""
    if fixed_shape:
        if name not in FIXED_SHAPE:
            raise ValueError(f"{name} has no shape parameter to hold fixed")
        value = FIXED_SHAPE[name][1]
        if name == "UST":
            return _Map(_ust_fixed_build(value), (1.0001, 0.0), (50.0, 1.0), _ust_starts_for(value))
        return _Map(_ve_fixed_build(value), (1e-3, 0.0), (2.449, 1.0), _ve_starts_for(ve_n_bounds, value))
    if name == "MC":
        return _Map(lambda x, c: MohrCoulomb(phi_deg=x[0], c=c), (0.01,), (89.0,), _phi_starts)
    if name == "DP":
        return _Map(lambda x, c: DruckerPrager(M=x[0], k=x[0] * c), (1e-4,), (2.999,), _dp_starts)
    if name == "LD":
        return _Map(lambda x, c: LadeDuncan(phi_deg=x[0], c=c), (0.01,), (89.0,), _phi_starts)
    if name == "MN":
        return _Map(lambda x, c: MatsuokaNakai(phi_deg=x[0], c=c), (0.01,), (89.0,), _phi_starts)
    if name == "UST":
        return _Map(_ust_build, (1.0001, 0.0, 0.0), (50.0, 1.0, 1.0), _ust_starts_for())
    if name == "VE":
        return _Map(_ve_build, (1e-3, ve_n_bounds[0], 0.0), (2.449, ve_n_bounds[1], 1.0), _ve_starts_for(ve_n_bounds))
    raise ValueError(f"unknown criterion {name!r}")


def lode_angle_count(points: FailurePoints) -> int:
    """Distinct Lode angles among ``points`` (to 0.01°)."""
    return int(np.unique(np.round(points.lode_angle, 2)).size)


def can_fit_shape(name: str, points: FailurePoints) -> bool:
    """True when ``points`` span enough Lode angles to fit the shape of criterion ``name``."""
    return lode_angle_count(points) >= SHAPE_ANGLES[name]


def check_enough_points(name: str, points: FailurePoints, n_fitted: int, fit_cohesion: bool,
                        fixed_shape: bool = False) -> None:
    """Raise :class:`InsufficientPointsError` when ``points`` cannot determine criterion ``name``."""
    if points.n < n_fitted:
        raise InsufficientPointsError(
            f"{points.source}: {points.n} failure point(s), fewer than the {n_fitted} parameters of {name}")
    angles = lode_angle_count(points)
    needed = FIXED_SHAPE_ANGLES if fixed_shape else SHAPE_ANGLES[name]
    if angles < needed:
        held = f" with {FIXED_SHAPE[name][0]} held fixed" if fixed_shape else ""
        raise InsufficientPointsError(
            f"{points.source}: failure points at {angles} distinct Lode angle(s); {name}{held} needs at least "
            f"{needed} to fix its deviatoric shape")
    if fit_cohesion and np.unique(np.round(points.p / points.p.max(), 6)).size < 2:
        raise InsufficientPointsError(
            f"{points.source}: all failure points at one mean stress; fitting the cohesion of {name} "
            f"needs at least 2")


def fit_criterion(name: str, points: FailurePoints, *, fit_cohesion: bool = False,
                  ve_n_bounds=(-1.0, 1.0), fixed_shape: bool = False) -> FitResult:
    """Bounded least-squares fit of criterion ``name`` to ``points`` (relative error of r).

    Parameters
    ----------
    name : {"MC", "DP", "UST", "VE", "LD", "MN"}
    points : FailurePoints
    fit_cohesion : bool
        Also fit c ≥ 0 (needs two mean stresses); otherwise c = 0.
    ve_n_bounds : (float, float)
        Range of the VE exponent n.
    fixed_shape : bool
        UST and VE only: hold the shape parameter at its :data:`FIXED_SHAPE` value (B or n) and
        fit the other two (needs two Lode angles instead of three).
    """
    from scipy.optimize import least_squares

    m = parametrisation(name, ve_n_bounds, fixed_shape=fixed_shape)
    k = len(m.lower) + (1 if fit_cohesion else 0)
    check_enough_points(name, points, k, fit_cohesion, fixed_shape)
    p_scale = float(np.mean(points.p))
    lower = np.array(m.lower + ((0.0,) if fit_cohesion else ()))
    upper = np.array(m.upper + ((10.0,) if fit_cohesion else ()))

    def build(x):
        c = x[-1] * p_scale if fit_cohesion else 0.0
        return m.build(x[: len(m.lower)], c)

    def fun(x):
        try:
            return relative_residuals(build(x), points)
        except (CriterionParameterError, ValueError):
            return np.full(points.n, REFUSED_RESIDUAL)

    def solve(x0, method="dogbox"):
        return least_squares(fun, x0, bounds=(lower, upper), method=method, jac="2-point", x_scale="jac",
                             ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=1000)

    best = None
    for x0 in m.starts(points):
        if fit_cohesion:
            x0 = np.append(x0, 0.01)
        sol = solve(np.clip(x0, lower, upper))
        if best is None or sol.cost < best.cost:
            best = sol
        if best.cost <= 0.5 * points.n * RSS_FLOOR:  # exact to round-off: no other start can beat it
            break
    # dogbox can stop early against an active bound; restarting from its answer resumes the descent
    for _ in range(10):
        again = solve(best.x)
        if again.cost >= best.cost * (1.0 - 1e-9):
            break
        best = again
    # and where the optimum lies on a bound (VE at its convexity limit), dogbox's active-set steps
    # can stall short of it while the interior-reflective method reaches it
    polished = solve(best.x, "trf")
    if polished.cost < best.cost:
        best = polished
    crit = build(best.x)
    fixed = dict([FIXED_SHAPE[name]]) if fixed_shape else {}
    return FitResult(criterion=crit, method="least_squares", residuals=relative_residuals(crit, points), n_fitted=k,
                     fixed=fixed)


def _slope_through_origin(x, y):
    return float(np.dot(x, y) / np.dot(x, x))


def fit_ust_reference(points: FailurePoints, *, lode_tolerance_deg: float = 1.0,
                      fit_cohesion: bool = False, fixed_shape: bool = False) -> FitResult:
    """The reference's UST procedure: α1 from the b = 0 points, α2 from b = 1, B fitted.

    α1 is the least-squares slope of σ1 against σ3 of the compression points (|θ + 30°| ≤ tol);
    with ``fit_cohesion`` the line has an intercept d = a(α1 − 1), giving the attraction a and
    c = d/(2√α1). α2 is the slope of σ1 + a against σ3 + a of the extension points
    (|θ − 30°| ≤ tol). B minimises the same relative-radius error as :func:`fit_criterion` over
    all points, bounded to [B_min(α1, α2), 1]; with ``fixed_shape`` it is held at
    :data:`FIXED_SHAPE`'s value (points at the two corners alone do not determine it).
    """
    from scipy.optimize import minimize_scalar

    theta = points.lode_angle
    comp = np.abs(theta + 30.0) <= lode_tolerance_deg
    ext = np.abs(theta - 30.0) <= lode_tolerance_deg
    for mask, what in ((comp, "b = 0 (theta = -30 deg)"), (ext, "b = 1 (theta = +30 deg)")):
        if not np.any(mask):
            raise InsufficientPointsError(
                f"{points.source}: the UST reference procedure needs failure points at {what} "
                f"(within {lode_tolerance_deg:g} deg); found none")
    s = points.sigma
    if fit_cohesion:
        if np.unique(np.round(s[comp, 2] / s[:, 2].max(), 6)).size < 2:
            raise InsufficientPointsError(
                f"{points.source}: fitting the UST cohesion by the reference procedure needs b = 0 points "
                f"at two confining stresses at least")
        alpha1, d = np.polyfit(s[comp, 2], s[comp, 0], 1)
        a = max(float(d), 0.0) / (alpha1 - 1.0)
    else:
        alpha1, a = _slope_through_origin(s[comp, 2], s[comp, 0]), 0.0
    alpha2 = _slope_through_origin(s[ext, 2] + a, s[ext, 0] + a)
    if not (alpha1 > 1.0 and alpha2 > 1.0):
        raise FitError(f"{points.source}: UST reference procedure gives alpha1 = {alpha1:.4g}, "
                       f"alpha2 = {alpha2:.4g}; both must exceed 1")
    c = a * (alpha1 - 1.0) / (2.0 * math.sqrt(alpha1))
    b_min = ust_B_min(alpha1, alpha2)
    if b_min > 1.0:
        raise FitError(f"{points.source}: UST reference procedure: alpha1 = {alpha1:.4g} and alpha2 = "
                       f"{alpha2:.4g} admit no B in [0, 1] with both corners on their branches")
    build = lambda B: UnifiedStrength(alpha1=alpha1, alpha2=alpha2, B=B, c=c)  # noqa: E731
    B_fixed = FIXED_SHAPE["UST"][1]
    if fixed_shape and b_min > B_fixed:
        raise FitError(f"{points.source}: UST reference procedure: alpha1 = {alpha1:.4g} and alpha2 = "
                       f"{alpha2:.4g} need B >= {b_min:.4g}, above the fixed B = {B_fixed:g}")
    if fixed_shape:
        B = B_fixed
    elif b_min >= 1.0 - 1e-12:
        B = 1.0
    else:
        sol = minimize_scalar(lambda B: float(np.sum(relative_residuals(build(B), points) ** 2)),
                              bounds=(b_min, 1.0), method="bounded", options={"xatol": 1e-12})
        B = float(sol.x)
    crit = build(B)
    k = (2 if fixed_shape else 3) + (1 if fit_cohesion else 0)
    return FitResult(criterion=crit, method="reference", residuals=relative_residuals(crit, points), n_fitted=k,
                     fixed={"B": B_fixed} if fixed_shape else {})


# --- selection ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Selection:
    """The criterion handed to the FEM and why."""

    chosen: str
    by: str  #: "aicc", "aic", "bic" or "user"
    reason: str  #: one sentence
    ranking: tuple[tuple[str, float], ...]  #: (name, information criterion) of the candidates, best first
    information_criterion: str


def select_criterion(results: dict[str, FitResult], *, candidates, information_criterion: str = "aicc",
                     override: str | None = None) -> Selection:
    """Best of ``candidates`` by the information criterion (lower is better), or ``override``.

    Ties (within 1e-9) go to the criterion with fewer fitted parameters. When AICc is undefined for
    some candidate (n ≤ k + 1) the ranking uses AIC for all, and the reason says so.
    """
    names = [n for n in candidates if n in results]
    if not names:
        raise FitError(f"none of the criteria the FEM supports ({', '.join(candidates)}) was fitted")
    used = information_criterion
    if used == "aicc" and any(results[n].aicc is None for n in names):
        used = "aic"
    label = used.upper().replace("AICC", "AICc")
    ranking = sorted(((n, float(results[n].information(used))) for n in names),
                     key=lambda t: (round(t[1], 9), results[t[0]].n_fitted))
    best = ranking[0][0]
    others = ", ".join(f"{n} {v:.4g}" for n, v in ranking[1:])
    fallback = " (AICc undefined with so few points, so AIC)" if used != information_criterion else ""
    stats = (f"rms relative error of r {100 * results[best].rms_rel:.3g} %, "
             f"max {100 * results[best].max_rel:.3g} %, {results[best].n_fitted} fitted parameter(s)")
    if override is not None:
        if override not in results:
            raise FitError(f"criterion {override!r} was asked for but not fitted (fitted: {', '.join(results)})")
        if override == best:
            reason = (f"{override} was asked for by name and is also the best by {label}{fallback} "
                      f"({ranking[0][1]:.4g}; others {others or 'none'}).")
        else:
            reason = (f"{override} was asked for by name ({label} {results[override].information(used):.4g}, "
                      f"rms relative error {100 * results[override].rms_rel:.3g} %); by {label}{fallback} the best "
                      f"would be {best} ({ranking[0][1]:.4g}).")
        return Selection(override, "user", reason, tuple(ranking), used)
    reason = (f"{best} has the lowest {label}{fallback} ({ranking[0][1]:.4g}) among the criteria the FEM supports"
              f"{' (others: ' + others + ')' if others else ''}; {stats}.")
    return Selection(best, used, reason, tuple(ranking), used)


def fit_all(points: FailurePoints, names, *, fit_cohesion=False, ve_n_bounds=(-1.0, 1.0)) -> dict[str, FitResult]:
    """:func:`fit_criterion` for each name, in order."""
    if not isinstance(points, FailurePoints):
        raise FailurePointsError(f"expected FailurePoints, got {type(points).__name__}")
    return {n: fit_criterion(n, points, fit_cohesion=fit_cohesion, ve_n_bounds=ve_n_bounds) for n in names}
