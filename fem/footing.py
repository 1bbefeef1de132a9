"""Rigid strip footing on an elastic–perfectly plastic half space, loaded to collapse.

Contract
--------
``analyse_footing(soil, problem, stepping)`` (or ``analyse_footing(soil, width=..., ...)`` with the
fields of :class:`FootingProblem` and :class:`Stepping` as keywords) builds the graded half model
(:mod:`fem.mesh`), sets the geostatic stress, pushes the footing down by prescribed vertical
displacement in adaptive increments (Newton per increment, :mod:`fem.newton`; an increment that
fails is halved and retried, an easy one lets the next grow) and stops on the plateau of the
load–settlement curve.
It returns a :class:`FootingResult` with the curve (average pressure on the full width B against
settlement), the bearing capacity, the Newton statistics and the final fields.

Model
-----
* Half model, x ≥ 0: symmetry ``u_x = 0`` on x = 0, ``u_x = 0`` on the far side, both components
  fixed at the base.
* Footing on ``0 ≤ x ≤ B/2`` at y = 0: ``u_y = −δ``; rough also ``u_x = 0``, smooth leaves u_x free.
* Self-weight γ (downward body force), surcharge q0 on the ground beside the footing, and the
  geostatic stress ``σ_yy = q0 + γ·z``, ``σ_xx = σ_zz = K0·σ_yy`` in equilibrium with both (the
  footing base initially carries q0 too, so the footing pressure starts at q0 and tends to the
  total bearing pressure ``q_u = c N_c + q0 N_q + ½ γ B N_γ``).

Limit load
----------
The curve is taken to have reached its plateau when the secant stiffness over the last
``plateau_window``·B of settlement has fallen below ``plateau_tolerance`` times the initial
(elastic) stiffness; the bearing capacity is then the largest pressure of the curve. A curve that does not plateau within
``max_settlement`` is reported with ``limit_reached = False``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, fields

import numpy as np

from fem.assembly import Discretisation
from fem.material import SoilModel
from fem.mesh import FootingMesh, footing_mesh
from fem.newton import FreeBlockSolver, solve_increment


class FootingAnalysisError(RuntimeError):
    """The analysis could not proceed (step size fell below its floor)."""


@dataclass(frozen=True, kw_only=True)
class FootingProblem:
    """The footing, the ground and the mesh of one analysis."""

    width: float  #: m, footing width B (the half model holds B/2)
    gamma: float = 0.0  #: N/m³, unit weight of the soil
    surcharge: float = 0.0  #: Pa, surcharge q0 on the ground beside the footing
    rough: bool = False  #: rough (no horizontal displacement under the footing) or smooth
    K0: float = 1.0  #: -, earth-pressure coefficient at rest of the geostatic stress
    mesh_level: int = 2  #: -, refinement level of :func:`fem.mesh.footing_mesh`
    extent: tuple[float, float] | None = None  #: (m, m), model size; None = sized by ``extent_phi_deg``
    extent_phi_deg: float = 30.0  #: deg, friction angle that sizes the model by Prandtl's mechanism


@dataclass(frozen=True, kw_only=True)
class Stepping:
    """Load stepping, Newton control and the end of an analysis (see :func:`analyse_footing`)."""

    max_settlement: float = 0.1  #: -, largest settlement as a fraction of B
    #: m, first settlement increment; None = the elastic settlement at which the footing pressure
    #: equals ``q0`` + the surface's attraction (the strength of the ground beside the footing
    #: edge, where the soil yields first), at most ``max_settlement·B/500``
    first_increment: float | None = None
    plateau_tolerance: float = 2e-3  #: -, secant-to-initial stiffness ratio that marks the plateau
    plateau_window: float = 2e-3  #: -, settlement (fraction of B) over which that secant is taken
    tolerance: float = 1e-5  #: -, Newton tolerance (relative free-dof residual)
    max_iter: int = 15  #: -, Newton iterations per increment
    max_increments: int = 200  #: -, attempted increments (converged or cut); the analysis ends there
    #: -, an increment that does not reach ``tolerance`` is still accepted when its free-dof residual
    #: is below this fraction of the footing load (:func:`fem.newton.solve_increment`)
    out_of_balance: float = 1e-3
    #: -, failed attempts in a row, once an increment has converged, after which the analysis ends
    #: "stalled": halving further meets the same state again. Before the first converged increment
    #: a too-large first step is halved to the floor.
    stall_attempts: int = 5
    #: -, the analysis also ends "stalled" when its last ``stall_window`` attempts advanced the
    #: footing by less than ``stall_progress``·B in all: a curve creeping on by cut after cut
    #: (measured for the UST on its kink: 1.3 mm of settlement in 100 attempts) would otherwise
    #: spend the whole attempt budget.
    stall_window: int = 20
    stall_progress: float = 1e-3  #: -, see ``stall_window``


def _split_keywords(keywords: dict) -> tuple[FootingProblem, Stepping]:
    names = {f.name for f in fields(FootingProblem)}, {f.name for f in fields(Stepping)}
    unknown = set(keywords) - names[0] - names[1]
    if unknown:
        raise TypeError(f"analyse_footing: unknown parameter(s) {', '.join(sorted(unknown))}")
    return (FootingProblem(**{k: v for k, v in keywords.items() if k in names[0]}),
            Stepping(**{k: v for k, v in keywords.items() if k in names[1]}))


@dataclass
class FootingResult:
    """Outcome of :func:`analyse_footing` (per unit length of the strip)."""

    settlement: np.ndarray  #: (S,) m, footing settlement after each converged increment (first 0)
    pressure: np.ndarray  #: (S,) Pa, average footing pressure on the full width
    bearing_capacity: float  #: Pa
    limit_reached: bool
    newton_iterations: np.ndarray  #: (S-1,) iterations of each converged increment
    residual_history: list  #: per converged increment, relative residuals of the iterates
    cuts: int  #: increments that failed and were retried with half the size
    accepted: int  #: increments accepted by the out-of-balance test (see ``out_of_balance``)
    termination: str  #: "plateau", "stalled" (failed or vanishing increments), "attempt_budget" or "max_settlement"
    seconds: float  #: wall time of the analysis
    #: -, heave of the ground beside the footing per unit footing settlement in the last
    #: increment, ``∫ Δu_y dx / (B/2 · Δδ)`` (u_y upward): at collapse under associated flow,
    #: dq_u/dq0 (the envelope theorem: the derivative of the limit load by a load parameter is that
    #: load's work on the collapse mechanism); N_q for a weightless soil. NaN before the first
    #: increment.
    surcharge_sensitivity: float
    mesh: FootingMesh
    discretisation: Discretisation = field(repr=False)
    displacement: np.ndarray = field(repr=False)  #: (N,) m
    last_increment: np.ndarray = field(repr=False)  #: (N,) m, displacement of the last converged increment
    last_plastic_increment: np.ndarray = field(repr=False)  #: (E, Q, 4) -, its plastic strain increment
    stress: np.ndarray = field(repr=False)  #: (E, Q, 4) Pa, compression positive
    plastic_strain: np.ndarray = field(repr=False)  #: (E, Q, 4) -, accumulated (engineering shear)
    yield_kind: np.ndarray = field(repr=False)  #: (E, Q) int8 of the last increment
    yield_value: np.ndarray = field(repr=False)  #: (E, Q) Pa, F at the final stress

    @property
    def elements(self) -> int:
        return self.discretisation.nelements

    @property
    def dofs(self) -> int:
        return self.discretisation.ndofs

    @property
    def total_iterations(self) -> int:
        return int(np.sum(self.newton_iterations))


def geostatic_stress(points: np.ndarray, gamma: float, surcharge: float, K0: float) -> np.ndarray:
    """Initial stress (..., 4) Pa at points (..., 2) m: σ_yy = q0 + γ z, σ_xx = σ_zz = K0 σ_yy."""
    sigma_v = surcharge + gamma * np.maximum(-points[..., 1], 0.0)
    stress = np.zeros(points.shape[:-1] + (4,))
    stress[..., 0] = K0 * sigma_v
    stress[..., 1] = sigma_v
    stress[..., 2] = K0 * sigma_v
    return stress


def check_geostatic(soil: SoilModel, stress: np.ndarray, K0: float) -> None:
    """Raise ``ValueError`` naming K0 and the criterion if geostatic stresses (M, 4) Pa are outside it."""
    F0 = soil.yield_value(stress)
    scale0 = np.abs(stress).max(axis=1) + 1e-300
    if np.any(F0 > 1e-9 * scale0 + 1e-12 * soil.elasticity.young):
        name = getattr(soil.criterion, "name", type(soil.criterion).__name__)
        raise ValueError(f"K0: the geostatic stress with K0={K0:g} violates the yield criterion {name} "
                         f"(max F = {F0.max():.4g} Pa); choose K0 inside the elastic range of every criterion run")


@dataclass(frozen=True)
class _Supports:
    """Dof sets of the boundary conditions (see the module docstring, "Model")."""

    free: np.ndarray  #: (N,) bool, unconstrained dofs
    footing_y: np.ndarray  #: (N,) bool, vertical dofs under the footing (prescribed settlement)


def _supports(disc: Discretisation, fmesh: FootingMesh, problem: FootingProblem) -> _Supports:
    b = 0.5 * problem.width
    x = disc.dof_locations
    comp = disc.component
    eps_x = 1e-9 * fmesh.length
    on_footing = (np.abs(x[:, 1]) < eps_x) & (x[:, 0] <= b + eps_x)
    fixed = np.zeros(disc.ndofs, dtype=bool)
    fixed |= (np.abs(x[:, 0]) < eps_x) & (comp == 0)
    fixed |= (np.abs(x[:, 0] - fmesh.length) < eps_x) & (comp == 0)
    fixed |= np.abs(x[:, 1] + fmesh.depth) < eps_x
    footing_y = on_footing & (comp == 1)
    fixed |= footing_y
    if problem.rough:
        fixed |= on_footing & (comp == 0)
    return _Supports(free=~fixed, footing_y=footing_y)


def _beside(fmesh: FootingMesh, problem: FootingProblem):
    """Facet test (midpoints (2, F) → bool) of the ground surface beside the footing."""
    b = 0.5 * problem.width
    eps_x = 1e-9 * fmesh.length
    return lambda m: (np.abs(m[1]) < eps_x) & (m[0] > b + eps_x)


def _external_force(disc: Discretisation, fmesh: FootingMesh, problem: FootingProblem) -> np.ndarray:
    """Self-weight and the surcharge beside the footing, (N,) N/m."""
    return disc.body_force(problem.gamma) + disc.surface_load(problem.surcharge, _beside(fmesh, problem))


def surcharge_sensitivity(disc: Discretisation, fmesh: FootingMesh, problem: FootingProblem,
                          increment: np.ndarray, settlement: float) -> float:
    """Heave beside the footing per unit footing settlement, ``∫ Δu_y dx / (B/2 · Δδ)``, of one
    increment (N,) m of footing settlement Δδ (m): the work of a unit surcharge on it
    (consistent nodal loads), per unit work of the footing pressure."""
    if not settlement > 0.0:
        return float("nan")
    unit = disc.surface_load(1.0, _beside(fmesh, problem))
    return float(-(unit @ increment) / (0.5 * problem.width * settlement))


class _Body:
    """The discretised soil at its last converged state; ``evaluate(u)`` is Newton's callback."""

    def __init__(self, disc: Discretisation, soil: SoilModel, f_ext: np.ndarray, stress0: np.ndarray):
        self.disc, self.soil, self.f_ext = disc, soil, f_ext
        self.shape = disc.weights.shape
        self.u = np.zeros(disc.ndofs)
        self.stress = stress0
        self.eps = disc.strain(self.u).reshape(-1, 4)

    def evaluate(self, u):
        """``u → (residual, tangent, state, force scale)`` for :func:`fem.newton.solve_increment`."""
        eps = self.disc.strain(u).reshape(-1, 4)
        upd = self.soil.update(self.stress, eps - self.eps)
        f_int = self.disc.internal_force(upd.stress.reshape(self.shape + (4,)))
        K = self.disc.stiffness(upd.tangent.reshape(self.shape + (4, 4)))
        r = f_int - self.f_ext
        force = np.linalg.norm(f_int) + np.linalg.norm(self.f_ext)
        return r, K, (upd, eps, r, K, force), force

    def commit(self, u, upd, eps) -> None:
        self.u, self.stress, self.eps = u, upd.stress, eps


def _on_plateau(settlement: list, pressure: list, k_initial: float, stepping: Stepping, width: float) -> bool:
    """The secant over the last ``plateau_window``·B has fallen below ``plateau_tolerance``·k_initial.

    The secant spans a settlement window, not a number of increments, so that a run of tiny
    increments after step cuts cannot fake a plateau.
    """
    window = stepping.plateau_window * width
    j = max(int(np.searchsorted(settlement, settlement[-1] - window, side="right")) - 1, 0)
    span = settlement[-1] - settlement[j]
    return span >= window and (pressure[-1] - pressure[j]) / span < stepping.plateau_tolerance * k_initial


def _first_increment(soil, problem, K, solver, free, footing_y, b) -> float:
    """The elastic settlement (m) at which the footing pressure equals the strength scale of the
    ground beside its edge, ``q0 + attraction``; infinite where that scale is not finite.

    The soil at the footing edge yields at once; how far the first increment can go depends on
    how strong the ground there is. A cohesionless soil with self-weight has only the apex shift
    (a few hundred Pa), and its first 2 mm step stagnated at the edge and was halved four or five
    times (measured at level 2: MC to 0.0625 mm, LD to 0.125 mm; 95 of MC's 367 residual
    evaluations), where this settlement is 0.015 mm; with q0 = 10 kPa or c = 10 kPa (the
    verification cases) it is 0.95 or 1.65 mm. The elastic solve is the first predictor's
    factorisation, kept by ``solver`` for it.
    """
    strength = problem.surcharge + soil.criterion.attraction
    if not (np.isfinite(strength) and strength > 0.0):
        return np.inf
    du = np.where(footing_y, -1.0, 0.0)
    du[free] = solver.solve(K, -(K @ du)[free], start=True)
    stiffness = -(K @ du)[footing_y].sum() / b  # Pa per m of settlement (the pressure of footing_pressure)
    return strength / stiffness if np.isfinite(stiffness) and stiffness > 0.0 else np.inf


def _next_step(step: float, iterations: int, delta_max: float) -> float:
    """Grow the step after an easy increment, shrink it after a hard one; at most 1/8 of the path."""
    if iterations <= 6:
        step *= 1.5
    elif iterations >= 10:
        step *= 0.7
    return min(step, delta_max / 8.0)


def _termination(limit_reached: bool, stalled: bool, settlement: float, delta_max: float) -> str:
    if limit_reached:
        return "plateau"
    if stalled:
        return "stalled"
    return "attempt_budget" if settlement < delta_max * (1 - 1e-12) else "max_settlement"


def analyse_footing(soil: SoilModel, problem: FootingProblem | None = None, stepping: Stepping | None = None,
                    **keywords) -> FootingResult:
    """Load a rigid strip footing to collapse; see the module docstring.

    Parameters
    ----------
    soil : SoilModel
        Elasticity, yield surface and flow rule.
    problem : FootingProblem
        Footing, ground and mesh.
    stepping : Stepping, optional
        Load stepping and termination; default ``Stepping()``.
    **keywords
        Instead of the records: their fields by name (``width=2.0, gamma=18e3, max_settlement=0.5``).
    """
    if keywords:
        if problem is not None or stepping is not None:
            raise TypeError("analyse_footing: give the records or their fields as keywords, not both")
        problem, stepping = _split_keywords(keywords)
    if problem is None:
        raise TypeError("analyse_footing: the footing problem (at least width) is required")
    stepping = stepping or Stepping()
    t_start = time.perf_counter()
    width = problem.width
    fmesh = footing_mesh(width, problem.mesh_level, problem.extent, phi_deg=problem.extent_phi_deg)
    disc = Discretisation(fmesh.mesh)
    b = 0.5 * width
    supports = _supports(disc, fmesh, problem)
    free, footing_y = supports.free, supports.footing_y
    stress0 = geostatic_stress(disc.points, problem.gamma, problem.surcharge, problem.K0).reshape(-1, 4)
    check_geostatic(soil, stress0, problem.K0)
    body = _Body(disc, soil, _external_force(disc, fmesh, problem), stress0)

    def footing_pressure(residual):
        return -residual[footing_y].sum() / b

    r, K, (upd0, *_), force0 = body.evaluate(body.u)
    if np.linalg.norm(r[free]) > 1e-8 * max(force0, 1e-300):
        raise FootingAnalysisError("the geostatic stress is not in equilibrium with the loads "
                                   f"(relative residual {np.linalg.norm(r[free]) / force0:.3g})")
    plastic_strain = np.zeros_like(stress0)
    last_du, last_plastic = np.zeros(disc.ndofs), np.zeros_like(stress0)
    kind = upd0.kind
    settlement = [0.0]
    pressure = [footing_pressure(r)]
    iterations, histories = [], []
    cuts = accepted = failures = attempts = 0
    delta_max = stepping.max_settlement * width
    solver = FreeBlockSolver(free)  # one ordering for every factorisation of the analysis
    if stepping.first_increment is not None:
        step = stepping.first_increment
    else:
        step = min(delta_max / 500.0, _first_increment(soil, problem, K, solver, free, footing_y, b))
    step_floor = min(delta_max * 1e-6, 1e-3 * step)
    k_initial = None
    limit_reached = stalled = False
    direction = np.where(footing_y, -1.0, 0.0)
    reached = [0.0]  # settlement after each attempt

    def out_of_balance(state):
        return stepping.out_of_balance * abs(state[2][footing_y].sum())

    while settlement[-1] < delta_max * (1 - 1e-12) and attempts < stepping.max_increments:
        if (attempts >= stepping.stall_window
                and settlement[-1] - reached[-stepping.stall_window] < stepping.stall_progress * width):
            stalled = True
            break
        attempts += 1
        reached.append(settlement[-1])
        step = min(step, delta_max - settlement[-1])
        result = solve_increment(body.evaluate, body.u, free, direction * step, start_tangent=K,
                                 reference=force0, tol=stepping.tolerance, max_iter=stepping.max_iter,
                                 out_of_balance=out_of_balance, solver=solver)
        if not result.converged:
            cuts += 1
            failures += 1
            step *= 0.5
            if step < step_floor or (failures >= stepping.stall_attempts and len(settlement) > 1):
                stalled = True
                break
            continue
        failures = 0
        last_du = result.u - body.u
        accepted += int(result.accepted)
        upd, eps, r, K, force0 = result.state  # residual and tangent at the converged state seed the next predictor
        body.commit(result.u, upd, eps)
        plastic_strain = plastic_strain + upd.plastic_strain
        last_plastic = upd.plastic_strain
        kind = upd.kind
        settlement.append(settlement[-1] + step)
        pressure.append(footing_pressure(r))
        iterations.append(result.iterations)
        histories.append(np.array(result.residuals))
        if k_initial is None:
            k_initial = (pressure[-1] - pressure[-2]) / step
        elif _on_plateau(settlement, pressure, k_initial, stepping, width):
            limit_reached = True
            break
        step = _next_step(step, result.iterations, delta_max)
    termination = _termination(limit_reached, stalled, settlement[-1], delta_max)
    last_step = settlement[-1] - settlement[-2] if len(settlement) > 1 else 0.0
    settlement = np.array(settlement)
    pressure = np.array(pressure)
    shape = body.shape
    stress = body.stress
    return FootingResult(
        settlement=settlement, pressure=pressure, bearing_capacity=float(pressure.max()),
        limit_reached=limit_reached, newton_iterations=np.array(iterations, dtype=int),
        residual_history=histories, cuts=cuts, accepted=accepted, termination=termination,
        seconds=time.perf_counter() - t_start,
        surcharge_sensitivity=surcharge_sensitivity(disc, fmesh, problem, last_du, last_step), mesh=fmesh,
        discretisation=disc, displacement=body.u, last_increment=last_du,
        last_plastic_increment=last_plastic.reshape(shape + (4,)), stress=stress.reshape(shape + (4,)),
        plastic_strain=plastic_strain.reshape(shape + (4,)), yield_kind=kind.reshape(shape),
        yield_value=soil.yield_value(stress).reshape(shape))
