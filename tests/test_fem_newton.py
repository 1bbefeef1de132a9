"""Newton: a factorisation that does not solve the system is reported, not followed; the
out-of-balance test accepts a residual held above the tolerance only below its limit; the
free-block solver of one pattern equals the plain solve and factorises each matrix once."""
import numpy as np
import scipy.sparse as sp

from fem.newton import _solve


def test_linear_solve_is_checked():
    rhs = np.array([1.0, 0.0, 1.0])
    regular = sp.csc_matrix(np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 0.0], [0.0, 0.0, 2.0]]))
    x = _solve(regular, rhs)
    np.testing.assert_allclose(regular @ x, rhs, atol=1e-12)
    # Numerically singular (rank 2 up to rounding), inconsistent right-hand side: SuperLU
    # factorises it with a tiny pivot; the answer is garbage and must come back as NaN.
    singular = sp.csc_matrix(np.array([[1.0, 2.0, 0.0], [2.0, 4.0 + 1e-17, 0.0], [0.0, 0.0, 1.0]]))
    assert np.all(np.isnan(_solve(singular, rhs)))


def _cycling_body(jump):
    """Two dofs, the first prescribed; the free one's residual has a jump of ``jump`` N/m at its
    solution u = 1/3 (a point switching between two returns), so Newton cannot get below it."""
    K = sp.csr_matrix(np.array([[1.0, 0.0], [0.0, 1.0]]))

    def evaluate(u):
        r = np.array([0.0, (u[1] - 1.0 / 3.0) + jump * np.sign(u[1] - 1.0 / 3.0)])
        return r, K, ("state", u.copy()), 1.0

    return evaluate, K


def test_out_of_balance_acceptance():
    from fem.newton import solve_increment

    evaluate, K = _cycling_body(jump=1e-3)
    free = np.array([False, True])
    start = np.zeros(2)
    kw = dict(start_tangent=K, reference=1.0, tol=1e-8, max_iter=10, line_search=1)  # full steps: the cycle
    moved = np.array([1.0, 0.0])  # the prescribed dof moves (it sets Newton's step limit); the free one is uncoupled
    strict = solve_increment(evaluate, start, free, moved, **kw)
    assert not strict.converged  # the jump holds the residual at ~1e-3 > tol
    loose = solve_increment(evaluate, start, free, moved, out_of_balance=lambda state: 2.5e-3, **kw)
    assert loose.converged and loose.accepted
    assert loose.out_of_balance <= 2.5e-3 and abs(loose.u[1] - 1.0 / 3.0) < 2e-3
    tight = solve_increment(evaluate, start, free, moved, out_of_balance=lambda state: 1e-4, **kw)
    assert not tight.converged  # an out-of-balance above the limit is not accepted


def _stiffnesses():
    """Two tangents of one small P2 mesh (one pattern): elastic, and with a softened region."""
    from skfem import MeshTri

    from fem.assembly import Discretisation
    from fem.plane_strain import Elasticity

    disc = Discretisation(MeshTri.init_tensor(np.linspace(0.0, 1.0, 5), np.linspace(0.0, 1.0, 4)))
    D = Elasticity(young=1e7, poisson=0.3).stiffness()
    soft = np.broadcast_to(D, disc.weights.shape + (4, 4)).copy()
    soft[: disc.nelements // 2] *= 0.05
    soft[: disc.nelements // 2, :, 0, 1] *= 0.3  # an unsymmetric tangent (a non-associated flow)
    free = ~np.isclose(disc.dof_locations[:, 1], 0.0)
    return disc.stiffness(D), disc.stiffness(soft), free


def test_free_block_solver_matches_the_plain_solve():
    from fem.newton import FreeBlockSolver

    K1, K2, free = _stiffnesses()
    rng = np.random.default_rng(3)
    solver = FreeBlockSolver(free)
    for K in (K1, K2, K1):
        rhs = rng.standard_normal(free.sum())
        x = solver.solve(K, rhs)
        expected = _solve(K[free][:, free].tocsc(), rhs)
        np.testing.assert_allclose(x, expected, rtol=1e-10, atol=1e-12 * np.abs(expected).max())
        np.testing.assert_allclose(K[free][:, free] @ x, rhs, atol=1e-9 * np.abs(rhs).max())


def test_free_block_solver_factorises_once_per_matrix(monkeypatch):
    import fem.newton as newton

    K1, K2, free = _stiffnesses()
    calls = []
    splu = newton.spla.splu

    class Counting:
        def splu(self, *args, **kwargs):
            calls.append(kwargs.get("permc_spec"))
            return splu(*args, **kwargs)

    factor = newton._SymmetricFactor.factor

    def counting_factor(self, upper):
        calls.append("LDL")
        return factor(self, upper)

    monkeypatch.setattr(newton, "spla", Counting())
    monkeypatch.setattr(newton._SymmetricFactor, "factor", counting_factor)
    solver = newton.FreeBlockSolver(free)
    rhs = np.ones(free.sum())
    solver.solve(K1, rhs, start=True)  # the ordering (one factorisation), then K1's own, symmetric
    assert calls == ["MMD_AT_PLUS_A", "LDL"]
    solver.solve(K2, rhs)  # not symmetric (a non-associated flow): SuperLU
    solver.solve(K1, 2 * rhs)  # the start tangent again (a retried increment): kept
    solver.solve(K2, rhs)  # the last matrix: kept
    assert calls == ["MMD_AT_PLUS_A", "LDL", "NATURAL"]
    solver.solve(K1.copy(), rhs)  # another matrix object is factorised
    assert calls == ["MMD_AT_PLUS_A", "LDL", "NATURAL", "LDL"]


def test_free_block_solver_follows_a_new_pattern():
    from fem.newton import FreeBlockSolver

    K1, _, free = _stiffnesses()
    solver = FreeBlockSolver(free)
    rhs = np.linspace(1.0, 2.0, free.sum())
    solver.solve(K1, rhs)
    # a pattern with one more (tiny) coupling: a new ordering, still the exact solution
    extra = K1.tolil()
    i, j = np.flatnonzero(free)[[0, -1]]
    extra[i, j] = extra[j, i] = 1e-3 * abs(K1[i, i])
    extra = extra.tocsr()
    x = solver.solve(extra, rhs)
    np.testing.assert_allclose(extra[free][:, free] @ x, rhs, atol=1e-9 * np.abs(rhs).max())


def test_free_block_solver_reports_a_singular_block():
    from fem.newton import FreeBlockSolver

    K1, _, free = _stiffnesses()
    solver = FreeBlockSolver(np.ones(K1.shape[0], dtype=bool))  # nothing fixed: rigid-body modes
    x = solver.solve(K1, np.linspace(1.0, 2.0, K1.shape[0]))
    assert np.all(np.isnan(x))
