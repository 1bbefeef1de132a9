"""The numerics of a calibration, apart from the DEM: parameter box, design, misfit, surrogate
search, posterior. Plain numpy/scipy; nothing here runs a simulation.

Contract. A calibration estimates the parameters named in :data:`PARAMETERS` from laboratory
drained triaxial compression curves. :class:`ParameterBox` maps them to the unit cube (log scale
where the prior says so); :func:`strain_grid` and :func:`curve_features` put a simulated or
laboratory curve on a common axial-strain grid, normalised per curve; :func:`misfit` compares
two feature vectors. :func:`propose` is one step of the search: given every evaluation so far it
returns the next batch of points of the cube, deterministically (a seeded generator and the
evaluations alone decide it, so that a killed calibration that reruns its stored evaluations
proposes exactly the same points again). :func:`posterior` turns the evaluations into the
calibrated point, each parameter's spread and their correlations.

Method, and why not GrainLearning. GrainLearning (PyPI ``grainlearning`` 2.0.5, the field's own
Bayesian calibration library) was evaluated first: its iterative Bayesian filter weights an
ensemble by a Gaussian likelihood whose width is tuned to a target effective sample size and
resamples the parameter space from a Bayesian Gaussian mixture (scikit-learn). It does not serve
here: (1) it pins ``numpy < 2`` — adding it would downgrade the numpy every result of this project
was computed with; (2) it is GPL-2.0, this project MIT; (3) the width of its posterior is set by
the effective-sample-size target, not by the data's noise, so its "uncertainty" is a setting,
while a DEM curve has a measurable noise floor (the seed-to-seed scatter); (4) at the budget a
1000-sphere DEM affords on two cores (~60 evaluations of two curves) a trial on a cheap analytic
stand-in of two CD curves (4 parameters, 5 iterations × 12 samples) ended 5° off in the friction
angle and 65 % off in the modulus (``docs/calibration.md``). So: scipy with a cheap surrogate.

The search. A scrambled Sobol design of the box (:func:`design`), then iterations of:
fit a radial-basis surrogate (:class:`Surrogate`, scipy's thin-plate spline with a linear tail,
smoothing chosen by leave-one-out) of the *features* — the whole normalised curves, not the scalar
misfit, so that the misfit of the surrogate is a sum of squares of smooth functions (a
Gauss-Newton-like model); minimise the surrogate misfit (multi-start L-BFGS-B); propose its
minimiser plus points drawn from the tempered surrogate posterior (exploration that narrows as
the fit improves, like an iterative Bayesian filter's resampling), kept apart by a minimum
distance.

The posterior. Residuals of one curve are not independent point noise: a DEM sample's
seed-to-seed scatter shifts a whole curve. Each curve's q and ε_v count as one observation each,
n_obs = 2 × curves, and the likelihood is
:math:`\\exp(-n_{obs}\\,m(\\theta)/(2 s^2))` with m the misfit (a mean of squared normalised
residuals) and s² the misfit two equally good realisations leave between them: the larger of the
best misfit reached and the replicate misfit (the same parameters on other sample seeds). The
prior is uniform on the box (log-uniform where ``log_scale`` says). Moments are taken by
importance sampling of the surrogate on a Sobol cloud.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize
from scipy.interpolate import RBFInterpolator
from scipy.stats import qmc

from pipeline.calibration_settings import CalibrateSettings

#: Quantities of one curve in a feature vector, in order.
CURVE_QUANTITIES = ("q", "eps_v")
#: Smallest ε_v normalisation: a curve whose ε_v barely moves is compared in units of 0.1 %.
MIN_EPS_V_SCALE = 1e-3
#: Correlations above this in magnitude name a pair the data cannot tell apart.
CORRELATED = 0.7


# --- the parameter box ------------------------------------------------------------------------

@dataclass(frozen=True)
class ParameterBox:
    """The free parameters' prior box and its map to and from the unit cube."""

    names: tuple[str, ...]
    low: np.ndarray  #: (d,) lower bounds, physical units
    high: np.ndarray  #: (d,) upper bounds
    log: np.ndarray  #: (d,) bool, log-uniform

    @classmethod
    def from_settings(cls, settings: CalibrateSettings) -> "ParameterBox":
        names = settings.free()
        return cls(names, np.array([getattr(settings, n)[0] for n in names], float),
                   np.array([getattr(settings, n)[1] for n in names], float),
                   np.array([n in settings.log_scale for n in names], bool))

    @property
    def dim(self) -> int:
        return len(self.names)

    def to_physical(self, u) -> np.ndarray:
        """(..., d) unit-cube points -> physical values."""
        u = np.clip(np.asarray(u, float), 0.0, 1.0)
        lo, hi = self._scaled(self.low), self._scaled(self.high)
        s = lo + u * (hi - lo)
        return np.where(self.log, np.exp(np.where(self.log, s, 0.0)), s)

    def to_unit(self, x) -> np.ndarray:
        """(..., d) physical values -> unit-cube points (outside [0, 1] when outside the box)."""
        lo, hi, x = self._scaled(self.low), self._scaled(self.high), self._scaled(np.asarray(x, float))
        return (x - lo) / (hi - lo)

    def _scaled(self, x) -> np.ndarray:
        """Values on the prior's own axis: log where the prior is log-uniform."""
        return np.where(self.log, np.log(np.where(self.log, np.maximum(x, 1e-300), 1.0)), x)

    def as_dict(self, u) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.to_physical(u))}


def sobol(dim: int, n: int, rng) -> np.ndarray:
    """(n, dim) scrambled Sobol points: the first n of the next power of two (a prefix of the
    sequence keeps its low discrepancy; scipy warns on a draw that is not a power of two)."""
    return qmc.Sobol(dim, scramble=True, rng=rng).random_base2(max(0, math.ceil(math.log2(n))))[:n]


def design(dim: int, n: int, seed: int) -> np.ndarray:
    """(n, dim) scrambled Sobol points of the unit cube (the designed start)."""
    return sobol(dim, n, np.random.default_rng([seed, 0]))


# --- curves and misfit ------------------------------------------------------------------------

def strain_grid(eps_max: float, points: int) -> np.ndarray:
    """(points,) axial strains (eps_max/points)² … eps_max, uniform in √ε_a.

    Uniform in √ε_a puts as many points on the stiff initial branch (where E50 is read) as on
    the plateau; a grid uniform in ε_a would give the first 0.5 % of strain one point in twenty.
    """
    return eps_max * (np.arange(1, points + 1) / points) ** 2


@dataclass(frozen=True)
class LabTarget:
    """A laboratory curve on its grid, with the scales that normalise it."""

    p0: float  #: Pa
    grid: np.ndarray  #: (G,) axial strain
    q: np.ndarray  #: (G,) Pa
    eps_v: np.ndarray  #: (G,) -
    q_scale: float  #: Pa, peak q of the lab curve on its grid
    eps_v_scale: float  #: -, range of the lab ε_v on its grid (at least MIN_EPS_V_SCALE)


def lab_target(p0: float, eps_a, q, eps_v, points: int) -> LabTarget:
    """Resample a lab curve (sorted by ε_a, duplicates averaged away by interpolation) on its grid.

    Raises ValueError naming what is unusable: a curve that does not reach 0.1 % axial strain, or
    whose q never rises above zero.
    """
    eps_a, q, eps_v = (np.asarray(a, float) for a in (eps_a, q, eps_v))
    order = np.argsort(eps_a, kind="stable")
    eps_a, q, eps_v = eps_a[order], q[order], eps_v[order]
    eps_max = float(eps_a[-1])
    if eps_max < 1e-3:
        raise ValueError(f"the curve at p0 = {p0:g} Pa reaches only eps_a = {eps_max:.3g}; a calibration needs "
                         "the curve past 0.1 % axial strain")
    grid = strain_grid(eps_max, points)
    qg, evg = np.interp(grid, eps_a, q), np.interp(grid, eps_a, eps_v)
    q_scale = float(qg.max())
    if not q_scale > 0:
        raise ValueError(f"the curve at p0 = {p0:g} Pa has q <= 0 throughout; nothing to calibrate against")
    return LabTarget(p0=float(p0), grid=grid, q=qg, eps_v=evg, q_scale=q_scale,
                     eps_v_scale=max(float(evg.max() - evg.min()), MIN_EPS_V_SCALE))


def curve_features(target: LabTarget, eps_a, q, eps_v) -> np.ndarray:
    """(2G,) normalised q then ε_v of a curve on the target's grid.

    A simulated curve that ended before the grid's end (a failed or tension-ended path) is held
    at its last value; that is what the lab curve is compared with there.
    """
    eps_a, q, eps_v = (np.asarray(a, float) for a in (eps_a, q, eps_v))
    ok = np.isfinite(eps_a) & np.isfinite(q) & np.isfinite(eps_v)
    eps_a, q, eps_v = eps_a[ok], q[ok], eps_v[ok]
    order = np.argsort(eps_a, kind="stable")
    qg = np.interp(target.grid, eps_a[order], q[order])
    evg = np.interp(target.grid, eps_a[order], eps_v[order])
    return np.concatenate([qg / target.q_scale, evg / target.eps_v_scale])


def lab_features(target: LabTarget) -> np.ndarray:
    return curve_features(target, target.grid, target.q, target.eps_v)


def curve_misfits(features, lab, n_curves: int) -> np.ndarray:
    """(..., n_curves) misfit of each curve: mean squared normalised residual of q plus that of ε_v."""
    features = np.asarray(features, float)
    r = features[..., : lab.size] - lab
    g = lab.size // (2 * n_curves)
    r = r.reshape(r.shape[:-1] + (n_curves, 2, g))
    return (r ** 2).mean(axis=-1).sum(axis=-1)


def misfit(per_curve) -> np.ndarray:
    """The calibration misfit: the mean of the per-curve misfits (a curve's q and ε_v weigh alike,
    every curve alike)."""
    return np.asarray(per_curve, float).mean(axis=-1)


# --- surrogate --------------------------------------------------------------------------------

SMOOTHING_CHOICES = (0.0, 1e-4, 1e-3, 1e-2, 1e-1)


class Surrogate:
    """Radial-basis model of the features as a function of the unit-cube point.

    Thin-plate spline with a linear tail (exact for linear dependence, scale-free); the smoothing
    is the value of :data:`SMOOTHING_CHOICES` with the smallest leave-one-out error, so that
    seed noise is smoothed rather than interpolated.
    """

    def __init__(self, u: np.ndarray, features: np.ndarray):
        self.u = np.asarray(u, float)
        self.features = np.asarray(features, float)
        self.smoothing = self._choose_smoothing()
        self._model = RBFInterpolator(self.u, self.features, kernel="thin_plate_spline", degree=1,
                                      smoothing=self.smoothing)

    def _choose_smoothing(self) -> float:
        n = len(self.u)
        if n < self.u.shape[1] + 3:
            return SMOOTHING_CHOICES[-1]
        errors = []
        for s in SMOOTHING_CHOICES:
            err = 0.0
            for i in range(n):
                keep = np.arange(n) != i
                try:
                    model = RBFInterpolator(self.u[keep], self.features[keep], kernel="thin_plate_spline",
                                            degree=1, smoothing=s)
                except np.linalg.LinAlgError:
                    err = math.inf
                    break
                err += float(((model(self.u[i:i + 1])[0] - self.features[i]) ** 2).mean())
            errors.append(err)
        return SMOOTHING_CHOICES[int(np.argmin(errors))]

    def __call__(self, u) -> np.ndarray:
        u = np.atleast_2d(np.asarray(u, float))
        return self._model(u)


@dataclass(frozen=True)
class Problem:
    """What the search compares against: the lab features and how the misfit is formed."""

    lab: np.ndarray  #: (2·G·curves,) lab features
    n_curves: int

    @property
    def n_obs(self) -> int:
        return 2 * self.n_curves

    def per_curve(self, features) -> np.ndarray:
        """Misfits per curve of feature vectors."""
        return curve_misfits(np.asarray(features, float), self.lab, self.n_curves)

    def misfit(self, features) -> np.ndarray:
        return misfit(self.per_curve(features))


def _minimise(surrogate: Surrogate, problem: Problem, starts: np.ndarray) -> np.ndarray:
    """The unit-cube minimiser of the surrogate misfit from several starts (L-BFGS-B)."""
    def f(u):
        return float(problem.misfit(surrogate(u))[0])

    best_u, best_f = None, math.inf
    dim = starts.shape[1]
    for u0 in starts:
        res = optimize.minimize(f, u0, method="L-BFGS-B", bounds=[(0.0, 1.0)] * dim,
                                options={"maxiter": 200})
        if res.fun < best_f:
            best_u, best_f = np.clip(res.x, 0.0, 1.0), float(res.fun)
    return best_u


def temperature(problem: Problem, best_misfit: float, replicate_misfit: float | None = None) -> float:
    """s²/n_obs·2: the misfit scale of the likelihood exp(-n_obs·m/(2 s²)), returned as
    2 s²/n_obs so that the weight is exp(-m/T)."""
    s2 = max(best_misfit, replicate_misfit or 0.0, 1e-12)
    return 2.0 * s2 / problem.n_obs


def _posterior_cloud(surrogate: Surrogate, problem: Problem, t: float, dim: int, n: int, seed: int,
                     rounds: int = 0):
    """(u, m, w): points of the cube, their surrogate misfits and normalised posterior weights.

    Round 0 is a Sobol cloud of the prior (uniform on the cube). A posterior much narrower than
    the box leaves few points with weight there, so each further round draws from a normal
    proposal fitted to the weighted points so far (covariance doubled, so the tails are covered)
    and weighs them by posterior / proposal density.
    """
    rng = np.random.default_rng([seed, 1])
    u = sobol(dim, n, rng)
    m = problem.misfit(surrogate(u))
    logw = -m / t
    for _ in range(rounds):
        w = np.exp(logw - logw.max())
        w /= w.sum()
        mu = w @ u
        cov = 2.0 * ((u - mu).T @ ((u - mu) * w[:, None])) + 1e-8 * np.eye(dim)
        z = rng.standard_normal((n, dim))
        chol = np.linalg.cholesky(cov)
        v = mu + z @ chol.T
        v = v[np.all((v >= 0.0) & (v <= 1.0), axis=1)]  # the prior is zero outside the box
        if len(v) == 0:
            break
        log_q = -0.5 * np.sum(np.linalg.solve(chol, (v - mu).T) ** 2, axis=0)  # up to a constant
        mv = problem.misfit(surrogate(v))
        u, m, logw = v, mv, -mv / t - log_q
    w = np.exp(logw - logw.max())
    return u, m, w / w.sum()


def propose(u_done: np.ndarray, features_done: np.ndarray, problem: Problem, batch: int, *, seed: int,
            iteration: int, min_distance: float = 0.03, cloud: int = 4096) -> np.ndarray:
    """The next ``batch`` unit-cube points: the surrogate minimiser, then draws from the tempered
    surrogate posterior, each at least ``min_distance`` from every evaluated and chosen point.

    Deterministic in its arguments (``seed`` and ``iteration`` seed the draws).
    """
    u_done = np.asarray(u_done, float)
    surrogate = Surrogate(u_done, features_done)
    measured = problem.misfit(features_done)
    order = np.argsort(measured, kind="stable")
    dim = u_done.shape[1]
    rng = np.random.default_rng([seed, 2, iteration])
    starts = np.vstack([u_done[order[: min(4, len(order))]], rng.random((4, dim))])
    chosen = [_minimise(surrogate, problem, starts)]
    t = temperature(problem, float(problem.misfit(surrogate(chosen[0]))[0]))
    u, _, w = _posterior_cloud(surrogate, problem, t, dim, cloud, seed + 1000 * (iteration + 1))
    draws = rng.choice(len(u), size=min(len(u), 20 * batch), replace=True, p=w)
    for k in draws:
        if len(chosen) >= batch:
            break
        cand = u[k]
        taken = np.vstack([u_done] + [np.atleast_2d(c) for c in chosen])
        if np.min(np.linalg.norm(taken - cand, axis=1)) >= min_distance:
            chosen.append(cand)
    while len(chosen) < batch:  # a posterior too narrow to give distinct draws: fill by maximin
        taken = np.vstack([u_done] + [np.atleast_2d(c) for c in chosen])
        cands = rng.random((256, dim))
        dist = np.min(np.linalg.norm(cands[:, None, :] - taken[None, :, :], axis=2), axis=1)
        chosen.append(cands[int(np.argmax(dist))])
    return np.vstack(chosen)


def optimum(u_done: np.ndarray, features_done: np.ndarray, problem: Problem) -> np.ndarray:
    """The unit-cube minimiser of the surrogate fitted to every evaluation (the calibrated point)."""
    surrogate = Surrogate(u_done, features_done)
    measured = problem.misfit(features_done)
    order = np.argsort(measured, kind="stable")
    starts = np.asarray(u_done, float)[order[: min(8, len(order))]]
    return _minimise(surrogate, problem, starts)


@dataclass(frozen=True)
class Posterior:
    """The calibrated point and the spread of each parameter (physical units)."""

    names: tuple[str, ...]
    best: dict[str, float]  #: the calibrated point
    mean: dict[str, float]
    std: dict[str, float]
    q05: dict[str, float]
    q95: dict[str, float]
    correlation: np.ndarray  #: (d, d) posterior correlation (of the unit-cube coordinates)
    temperature: float  #: misfit scale T of the weights exp(-(m - m_min)/T)
    effective_samples: float  #: of the importance-sampling cloud

    def correlated_pairs(self) -> list[tuple[str, str, float]]:
        """Pairs with |correlation| above :data:`CORRELATED`: the data cannot tell them apart."""
        out = []
        for i in range(len(self.names)):
            for j in range(i + 1, len(self.names)):
                c = float(self.correlation[i, j])
                if abs(c) > CORRELATED:
                    out.append((self.names[i], self.names[j], c))
        return out


def posterior(box: ParameterBox, u_done: np.ndarray, features_done: np.ndarray, problem: Problem,
              best_u: np.ndarray, *, replicate_misfit: float | None, seed: int, cloud: int = 16384) -> Posterior:
    """Posterior moments of the parameters by importance sampling of the surrogate (module docstring)."""
    surrogate = Surrogate(u_done, features_done)
    best_m = float(problem.misfit(surrogate(best_u))[0])
    t = temperature(problem, best_m, replicate_misfit)
    u, _, w = _posterior_cloud(surrogate, problem, t, box.dim, cloud, seed + 7, rounds=3)
    x = box.to_physical(u)
    mean = w @ x
    std = np.sqrt(np.maximum(w @ (x - mean) ** 2, 0.0))
    order = np.argsort(x, axis=0)
    q05, q95 = [], []
    for j in range(box.dim):
        cw = np.cumsum(w[order[:, j]])
        q05.append(float(x[order[np.searchsorted(cw, 0.05), j], j]))
        q95.append(float(x[order[min(np.searchsorted(cw, 0.95), len(cw) - 1), j], j]))
    um = w @ u
    cov = (u - um).T @ ((u - um) * w[:, None])
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    corr = cov / np.outer(sd, sd)
    best = box.as_dict(best_u)
    return Posterior(names=box.names, best=best, mean=dict(zip(box.names, map(float, mean))),
                     std=dict(zip(box.names, map(float, std))), q05=dict(zip(box.names, q05)),
                     q95=dict(zip(box.names, q95)), correlation=corr, temperature=t,
                     effective_samples=float(1.0 / np.sum(w ** 2)))


def search(box: ParameterBox, settings: CalibrateSettings, problem: Problem, evaluate) -> dict:
    """The whole search: design, ``settings.iterations`` refinements, the surrogate optimum.

    Parameters
    ----------
    evaluate : callable (k, d) unit-cube points -> (k, F) features, a row of NaN where the
        simulation failed; called once per batch (the caller runs a batch in parallel and may
        answer from stored evaluations: the points it is asked for depend only on the answers)

    Returns
    -------
    dict with ``u`` (n, d) and ``features`` (n, F) of every evaluation in order, ``batch`` (n,)
    the batch index (0 = design), ``best_u`` (d,) the surrogate optimum (not evaluated here).
    """
    u = design(box.dim, settings.design_points, settings.seed)
    features = np.asarray(evaluate(u), float)
    batches = [np.zeros(len(u), int)]
    for it in range(settings.iterations):
        ok = np.all(np.isfinite(features), axis=1)
        if ok.sum() < box.dim + 2:
            raise RuntimeError(f"only {int(ok.sum())} of {len(u)} evaluations succeeded: too few for a surrogate of "
                               f"{box.dim} parameters; narrow the [calibrate] bounds")
        new = propose(u[ok], features[ok], problem, settings.batch, seed=settings.seed, iteration=it)
        u = np.vstack([u, new])
        features = np.vstack([features, np.asarray(evaluate(new), float)])
        batches.append(np.full(len(new), it + 1))
    ok = np.all(np.isfinite(features), axis=1)
    return {"u": u, "features": features, "batch": np.concatenate(batches),
            "best_u": optimum(u[ok], features[ok], problem)}
