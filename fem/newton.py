"""Newton's method for one load increment of a displacement-controlled elastoplastic body.

Contract
--------
``solve_increment(evaluate, u_start, free, du_prescribed, ...)`` finds the displacement
``u = u_start + du`` with ``du = du_prescribed`` on the constrained dofs such that the residual of
the free dofs vanishes. ``evaluate(u)`` returns ``(residual (N,), tangent (N, N) sparse, state)``
where ``state`` is whatever the caller needs back from the converged iterate (stresses, ...).

The first iteration is the linearised predictor ``K_ff Δu_f = −K_fc Δu_c`` with the
tangent of the starting state, so that the prescribed displacement is spread over the body
instead of being imposed as a jump on the constrained nodes. The iteration stops when
``‖r_f‖ ≤ tol · ‖r_ref‖`` (``r_ref`` the internal force, which includes the reactions), and
reports failure (for the caller to cut the step) on divergence, stagnation (the residual not
halved over ``stagnation`` iterations), non-finite values or after ``max_iter`` iterations. A
full step that does not lower the residual is halved up to ``line_search − 1`` times. The residual history is returned so that the quadratic convergence can
be checked. The linear solves go through a :class:`FreeBlockSolver`, which the caller keeps over
the increments of one analysis: one fill-reducing ordering for the fixed pattern of the mesh's
tangents, and no second factorisation of a start tangent when a cut increment is retried.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


@dataclass
class NewtonResult:
    """Outcome of :func:`solve_increment`."""

    converged: bool
    u: np.ndarray
    state: object
    residuals: list = field(default_factory=list)  #: relative free-dof residual after each iterate
    iterations: int = 0
    best: tuple | None = None  #: (relative residual, u, state) of the best iterate of a failed increment
    out_of_balance: float = 0.0  #: N/m, free-dof residual norm of the returned iterate
    accepted: bool = False  #: converged by the out-of-balance test, not by ``tol``


#: SuperLU options of every factorisation. The tangent has a symmetric pattern and, even when the
#: flow rule makes it unsymmetric, a dominant diagonal: a symmetric ordering with threshold
#: pivoting keeps the fill (and time) of an elastic stiffness even where large parts of the body
#: are at yield.
_SUPERLU = dict(diag_pivot_thresh=0.01, options=dict(SymmetricMode=True))


def _checked_solve(lu_factor, K, rhs):
    """``K⁻¹ rhs`` by the factorisation ``lu_factor()`` of K, or NaN where it cannot be trusted."""
    try:
        lu = lu_factor()
    except RuntimeError:  # exactly singular: a mechanism; the caller cuts the increment
        return None, np.full(rhs.shape, np.nan)
    return lu, _checked(lu, K, rhs)


def _checked(lu, K, rhs):
    x = lu.solve(rhs)
    # With small diagonal pivots the factorisation of a (numerically) singular tangent can be
    # silently wrong (relative solve residuals of order 1 were measured in cohesionless footings):
    # report such a solution as unusable, so that the increment is cut, rather than follow it.
    if not (np.all(np.isfinite(x)) and np.linalg.norm(K @ x - rhs) <= 1e-8 * np.linalg.norm(rhs)):
        return np.full(rhs.shape, np.nan)
    return x


def _solve(K, rhs):
    """``K⁻¹ rhs`` (K sparse CSC), NaN where the factorisation cannot be trusted."""
    return _checked_solve(lambda: spla.splu(K, permc_spec="MMD_AT_PLUS_A", **_SUPERLU), K, rhs)[1]


#: A tangent whose block differs from its transpose by at most this (relative to its largest
#: entry) is factorised as symmetric, LDLᵀ: associated flow (every own run under Davis's rule).
SYMMETRY_TOLERANCE = 1e-12


class _SymmetricFactor:
    """LDLᵀ (QDLDL, AMD-ordered) of symmetric matrices of one pattern: the symbolic analysis once,
    then only numeric refactorisations (``update``); ``factor`` returns self or None on a zero pivot."""

    def __init__(self):
        self._solver = None

    def factor(self, upper: sp.csc_matrix):
        import qdldl

        try:
            if self._solver is None:
                self._solver = qdldl.Solver(upper)
            else:
                self._solver.update(upper)
        except (ValueError, RuntimeError):
            self._solver = None
            return None
        return self

    def solve(self, rhs):
        return self._solver.solve(rhs)


class FreeBlockSolver:
    """Solves with the free-free block ``K_ff`` of tangents that all share one sparsity pattern.

    SuperLU's minimum-degree ordering depends on the pattern only, and the pattern of a mesh's
    stiffness never changes: the ordering is computed once (the first factorisation's, so the
    factors are those of :func:`_solve`), and each later tangent's ``K_ff``, already permuted and
    in column order, is one gather of its data. The factorisations of the last matrix and of the
    last start tangent (``start=True``) are kept: the start tangent handed again by the retry of a
    cut increment is not factorised again. Matrices must not be modified after they are passed.

    A symmetric block (:data:`SYMMETRY_TOLERANCE`) is factorised as LDLᵀ by QDLDL, whose symbolic
    analysis is also done once per pattern: 17.4 against SuperLU's 32.5 ms per factorisation and
    solve on the tangents of a Mohr–Coulomb own run at level 2 (fem/README.md). A zero pivot
    (a mechanism, or a singular tangent) or a solve that fails the residual check falls back to
    SuperLU's threshold pivoting, which the non-symmetric tangents of a Drucker–Prager potential
    always take.
    """

    def __init__(self, free: np.ndarray):
        self.free = np.asarray(free, dtype=bool)
        self._pattern = None  # (indptr, indices) of the full CSR pattern
        self._last = self._start = (None, None)  # (matrix, its factorisation)

    def _setup(self, K: sp.csr_matrix) -> None:
        free = self.free
        block = K[free][:, free].tocsc()
        lu = spla.splu(block, permc_spec="MMD_AT_PLUS_A", **_SUPERLU)
        # perm_c[j] is the position of column j in the factorised matrix
        self._order = np.argsort(lu.perm_c)
        slots = sp.csr_matrix((np.arange(1, K.nnz + 1, dtype=np.float64), K.indices, K.indptr), shape=K.shape)
        permuted = slots[free][:, free][self._order][:, self._order].tocsc()
        permuted.sort_indices()
        self._gather = permuted.data.astype(np.int64) - 1
        self._block_indices, self._block_indptr = permuted.indices, permuted.indptr
        self._pattern = (K.indptr.copy(), K.indices.copy())
        # the pattern is symmetric: where each entry's transpose sits, and the upper triangle
        slots = sp.csc_matrix((np.arange(1, permuted.nnz + 1, dtype=np.float64), permuted.indices, permuted.indptr),
                              shape=permuted.shape)
        transposed = slots.T.tocsc()
        transposed.sort_indices()
        self._transpose = transposed.data.astype(np.int64) - 1
        upper = sp.triu(slots, format="csc")
        upper.sort_indices()
        self._upper = (upper.data.astype(np.int64) - 1, upper.indices, upper.indptr)
        self._ldl = {False: _SymmetricFactor(), True: _SymmetricFactor()}  # the last matrix's, the start tangent's

    def _block(self, K: sp.csr_matrix) -> sp.csc_matrix:
        n = self._order.size
        return sp.csc_matrix((K.data[self._gather], self._block_indices, self._block_indptr), shape=(n, n))

    def _symmetric(self, block: sp.csc_matrix) -> bool:
        data = block.data
        return bool(np.abs(data - data[self._transpose]).max() <= SYMMETRY_TOLERANCE * np.abs(data).max())

    def _same_pattern(self, K) -> bool:
        indptr, indices = self._pattern
        return (K.indptr is indptr or np.array_equal(K.indptr, indptr)) and \
            (K.indices is indices or np.array_equal(K.indices, indices))

    def solve(self, K, rhs_free: np.ndarray, start: bool = False) -> np.ndarray:
        """``K_ff⁻¹ rhs_free`` (free-dof vectors), NaN where the factorisation cannot be trusted;
        ``start``: K is an increment's start tangent (its factorisation is kept for a retry)."""
        K = K.tocsr()
        if not K.has_canonical_format:
            K = K.copy()
            K.sum_duplicates()
        if self._pattern is None or not self._same_pattern(K):
            self._setup(K)
            self._last = self._start = (None, None)
        order = self._order
        rhs = rhs_free[order]
        block = self._block(K)
        kept = next((lu for matrix, lu in (self._last, self._start) if matrix is K and lu is not None), None)
        if kept is not None:
            xp = _checked(kept, block, rhs)
        else:
            lu, xp = None, None
            if self._symmetric(block):
                gather, indices, indptr = self._upper
                lu = self._ldl[start].factor(sp.csc_matrix((block.data[gather], indices, indptr), shape=block.shape))
                xp = _checked(lu, block, rhs) if lu is not None else None
                if xp is not None and not np.all(np.isfinite(xp)):
                    lu = xp = None
            if xp is None:
                lu, xp = _checked_solve(lambda: spla.splu(block, permc_spec="NATURAL", **_SUPERLU), block, rhs)
            self._last = (K, lu)
            if start:
                self._start = (K, lu)
        x = np.empty_like(xp)
        x[order] = xp
        return x


def solve_increment(evaluate, u_start, free, du_prescribed, *, start_tangent, reference,
                    tol=1e-8, max_iter=15, divergence=1e4, stagnation=4, line_search=8,
                    step_limit_factor=10.0, out_of_balance=None, solver=None) -> NewtonResult:
    """Newton iteration for one increment; see the module docstring.

    Parameters
    ----------
    evaluate : callable
        ``u → (residual, tangent, state, reference_force)``.
    u_start : (N,) ndarray
        Converged displacement of the previous increment, m.
    free : (N,) bool ndarray
        Unconstrained dofs.
    du_prescribed : (N,) ndarray
        Increment of the constrained dofs (ignored on free dofs), m.
    start_tangent : sparse (N, N)
        Tangent at ``u_start`` for the predictor.
    reference : float
        Force scale of the body (N/m) under which a residual counts as zero, e.g. the norm of the
        internal force of the previous state; the current internal force norm is used if larger.
    out_of_balance : callable, optional
        ``state → N/m``: the largest out-of-balance force (free-dof residual norm) acceptable at
        that state. An increment that stagnates or runs out of iterations above ``tol`` is still
        accepted, at its best iterate, when that iterate's residual is below it. This is the
        global force-equilibrium test of commercial codes (PLAXIS: 1 % of the load; Abaqus: 0.5 %
        of the average nodal force); ``tol`` alone is far stricter, and a handful of points that
        switch between the apex and a face of a cone at every iterate can hold the residual just
        above it without any effect on the load the body carries.
    solver : FreeBlockSolver, optional
        Kept by the caller over the increments of one analysis (one ordering for all its
        factorisations, the start tangent's factorisation reused by a retried increment); default
        a new one for this increment.
    """
    fixed = ~free
    du = np.where(fixed, du_prescribed, 0.0)
    step_limit = step_limit_factor * np.abs(du).max()
    K = start_tangent
    # The predictor spreads only the prescribed displacement. The out-of-balance force left by
    # the previous increment is not fed to it: on a tangent made nearly singular by soil at the
    # apex of its cone, K⁻¹ of that small force is a large displacement of a few surface nodes
    # (measured: a first-iterate residual of 0.27-0.38 that step halving could not lower); the
    # corrector iterations remove it instead.
    solver = solver if solver is not None else FreeBlockSolver(free)
    rhs = -(K @ du)[free]  # −K_fc Δu_c: du is zero on the free dofs
    du[free] = solver.solve(K, rhs, start=True)
    if not np.all(np.isfinite(du)):
        return NewtonResult(False, u_start, None, [], 0)
    u = u_start + du
    history = []

    def measure(u):
        r, K, state, force = evaluate(u)
        absolute = np.linalg.norm(r[free])
        return r, K, state, absolute / max(reference, force), absolute

    r, K, state, norm, absolute = measure(u)
    first = norm
    best = (norm, u, state, absolute)

    def failed(it):
        if out_of_balance is not None and np.isfinite(best[0]) and best[3] <= out_of_balance(best[2]):
            return NewtonResult(True, best[1], best[2], history, it, out_of_balance=best[3], accepted=True)
        return NewtonResult(False, u, None, history, it, best[:3] if np.isfinite(best[0]) else None)

    for it in range(1, max_iter + 1):
        history.append(norm)
        if not np.isfinite(norm):
            return failed(it)
        if norm < best[0]:
            best = (norm, u, state, absolute)
        if norm <= tol:
            return NewtonResult(True, u, state, history, it, out_of_balance=absolute)
        if norm > divergence * first:
            return failed(it)
        # No progress over `stagnation` iterations: the increment is too large, cut it early.
        if it > stagnation and norm > 0.5 * history[-1 - stagnation]:
            return failed(it)
        step = np.zeros_like(u)
        step[free] = solver.solve(K, -r[free])
        if not np.all(np.isfinite(step)):
            return failed(it)
        # Trust region: soil at the apex has no stiffness, so a nearly singular tangent can throw
        # a correction far beyond anything the increment could cause; cap it.
        biggest = np.abs(step).max()
        if biggest > step_limit:
            step *= step_limit / biggest
        # Backtracking: the full Newton step is taken whenever it lowers the residual (so the
        # quadratic convergence near the solution is untouched); where points switch between the
        # faces, edges and apex of the surface it may not, and a shorter step is tried.
        alpha = 1.0
        tried = []
        for attempt in range(line_search):
            u_trial = u + alpha * step
            trial = measure(u_trial)
            tried.append((trial[3], attempt, u_trial, trial))
            if trial[3] < norm:
                break
            alpha *= 0.5
        # No step length lowered the residual: take the least bad one (not the last), which
        # breaks the two-cycles that points switching at the apex otherwise settle into.
        _, _, u, (r, K, state, norm, absolute) = min(tried, key=lambda t: (t[0] if np.isfinite(t[0]) else np.inf, t[1]))
    return failed(max_iter)
