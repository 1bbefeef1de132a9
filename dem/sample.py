"""Sample preparation: loose random cloud → radius expansion → isotropic servo consolidation to p0.

The contract of :func:`build_sample`: from a contact law, a size distribution and the sample
settings, return a :class:`~dem.engine.DemState` whose six walls all carry p0 within
``stress_tolerance`` and whose unbalanced-force ratio is below ``unbalanced_tolerance``, with
the material's friction, plus a dict of what happened (steps, porosity, time). Same seed, same
sample (on one machine and thread count; see :mod:`dem.kernels` on reductions).

1. Radii uniform in [r_min, r_max]; a random sequential addition places them, shrunk by a common
   factor, without overlap in a box sized so that the cloud has the ``initial_porosity``; rows
   are sorted by grid cell for memory locality.
2. Radius expansion with the walls fixed and the reduced ``compaction_friction_deg`` (lower
   friction gives a denser packing): all radii grow at a common rate, fast while the cloud is
   loose and slowly once it carries stress, until the mean wall stress reaches p0 (or
   ``preparation_p0``, where the density of a series of samples is set alike). The packing
   is then scaled uniformly (positions, radii, walls, contact history) back to the specified
   radii: with k_n ∝ R this homothety leaves every stress unchanged.
3. With ``target_void_ratio``: the expansion of step 2 runs at the material's friction, and the
   packing is then servo-compacted at ``preparation_p0`` (default p0) with a falling friction
   until its void ratio reaches the target (:func:`compact_to_void_ratio`); the void ratio after
   the consolidation at that stress is within ``void_ratio_tolerance`` of the target, or a
   :class:`VoidRatioError` says why not (a target looser or denser than these grains pack).
4. Friction restored; all three wall pairs servo-controlled to p0 until both tolerances hold
   (first to ``preparation_p0`` when it is given, then from there to p0).

The contact stiffness must suit the stress: the mean overlap over radius is checked against
:data:`MAX_MEAN_OVERLAP` before the expansion (a lower bound from Love's formula,
:func:`predicted_overlap`), and the measured overlap after it and after consolidation; a soft material at a
high p0 stops with a :class:`StiffnessError` that names the overlap and the Y that would do.
"""
from __future__ import annotations

import dataclasses
import math
import time as _time

import numpy as np

from .contact import MU, ROLLING_FORM, ROLLING_TOTAL, law_vector
from .engine import EngineError, WallControl, advance, critical_timestep, make_state
from .jit import jit
from .measure import axis_stresses, porosity, unbalanced_force_ratio, wall_stresses
from .neighbours import cell_grid
from .params import ContactLaw, SampleSettings, SizeDistribution

#: porosity assumed for the dense packing when sizing the box (only sets the start of expansion)
DENSE_POROSITY = 0.36
#: largest mean contact overlap, as a fraction of the radius, a consolidated sample may have:
#: beyond it the linear springs stand for a grain deformation the rigid-grain picture (and the
#: calibration of Y) does not cover, and the overlaps alone change the porosity by ~3·δ/R·(1 − n)
MAX_MEAN_OVERLAP = 0.01
#: coordination number and porosity of the densest random packing: with them
#: :func:`predicted_overlap` is a lower bound of the mean overlap of any real sample
_DENSE_COORDINATION = 6.0
#: inertial number of the consolidation servo's wall speed limit: quasi-static (I ≤ 1e-3)
CONSOLIDATION_INERTIAL_NUMBER = 1e-3
#: the void-ratio controller multiplies the compaction friction by this at each settled check
#: (Yade's triaxial scripts lower it by 5 % per check)
FRICTION_DECREMENT = 0.95
#: ... and by this while e is more than NEAR_TOLERANCES void-ratio tolerances above the target
FAR_DECREMENT = 0.8
NEAR_TOLERANCES = 4.0
#: until the first settled check the servo's wall speed limit is this many times the
#: consolidation's: the packing closes from the gas the expansion may leave (its density is set
#: later, by the friction; at the consolidation's speed this took 40 000 steps of N = 500)
FAR_SPEEDUP = 10.0
#: deg, a compaction friction below this is set to zero (the geometric decrement never reaches it)
MIN_COMPACTION_FRICTION = 0.05
#: relative wall-stress error and unbalanced-force ratio under which the controller counts the
#: packing as settled at its friction and reads its void ratio (looser than the sample's
#: tolerances: the packing only has to stop compacting, the end is a full consolidation); far
#: from the target a rougher reading does
SETTLED_STRESS = 0.02
SETTLED_UNBALANCED = 1e-2
FAR_UNBALANCED = 5e-2
#: the last packing consolidated at its preparation stress, by everything that made it: samples
#: of one preparation at several p0 (a calibration's series, one worker) build it once
_PREPARED: dict = {}
#: overshoots below the target's tolerance the controller undoes before it gives up
MAX_OVERSHOOTS = 4
#: the controller stops at the first settled e below target + this × void_ratio_tolerance: most
#: steps of e per friction step (5e-4 to 3e-3 at N = 500) are below the default tolerance, so it
#: lands near the target, while an avalanche has one and a half tolerances below it before it
#: overshoots. After an overshoot the stop is the window's top (N = 1000, seed 14, target 0.87 ±
#: 0.005: five avalanches from below 0.8725 ended under 0.865; stopping at 0.875 after the first,
#: e = 0.8746)
STOP_TOLERANCE = 0.5
#: restore the material's friction at the first check where a compaction has brought e below the
#: target: a packing that flows at the lowered friction compacts at the servo's wall speed limit
#: (N = 1000, e falling 1.7e-3 per 500 steps for 9 000 steps, from 0.899 to 0.857 past the window
#: 0.87 ± 0.005), and the restored friction jams it within one check (e moved by 2e-4 after it)
ARREST = True


class StiffnessError(EngineError):
    """Contact stiffness too low for the stress: the overlaps would exceed :data:`MAX_MEAN_OVERLAP`."""


class ConsolidationError(EngineError):
    """A sample that did not reach p0 within the step budget."""


class VoidRatioError(EngineError):
    """A ``target_void_ratio`` the preparation cannot reach with this material and size distribution."""


def void_ratio(state) -> float:
    """e = n/(1 − n) of the box (:func:`dem.measure.porosity`)."""
    n = porosity(state)
    return n / (1.0 - n)


def predicted_overlap(p: float, young: float, *, coordination: float = _DENSE_COORDINATION,
                      porosity: float = DENSE_POROSITY) -> float:
    r"""Mean overlap over radius (-) of an isotropic packing of linear contacts at mean stress p (Pa).

    Love's formula p = (1/3V)·Σ_c F_c·l_c with l_c ≈ 2R, N_c = z·N/2 contacts and
    F = k_n·δ = Y·R·δ (equal spheres) gives

    .. math:: δ/R = \frac{4π}{z\,(1 − n)}\,\frac{p}{Y}

    (z: coordination number, n: porosity). With the defaults (z = 6, n = 0.36) it is a lower
    bound: real samples have z ≈ 3–5 at p/Y ~ 1e-4…1e-2, so 1.3–2× more overlap.
    """
    return 4.0 * math.pi / (coordination * (1.0 - porosity)) * p / young


def stiffness_error(mean: float, young: float, where: str, limit: float, *, target: float | None = None,
                    headroom: float = 1.0, worst: float | None = None) -> str:
    """The one "stiffness too low for this stress" message: mean overlap over radius ``mean`` (-)
    ``where`` (e.g. "at p = … after consolidation"), above ``limit``. The Y it asks for brings the
    mean overlap to ``target`` (default ``limit``) with ``headroom`` for the stress to rise (δ ∝ p/Y
    for linear springs)."""
    needed = headroom * young * mean / (limit if target is None else target)
    worst_part = "" if worst is None else f" (max {100 * worst:.2g} %)"
    return (f"stiffness too low for this stress: mean contact overlap {100 * mean:.2g} % of the radius{worst_part} "
            f"{where}, limit {100 * limit:g} %; raise contact.young to at least {needed:.3g} Pa (now {young:.3g} Pa) "
            f"or lower sample.p0")


def check_predicted_stiffness(p0: float, young: float, limit: float = MAX_MEAN_OVERLAP) -> None:
    """Raise :class:`StiffnessError` before any step when even the densest packing
    (:func:`predicted_overlap`, a lower bound) would overlap more than ``limit`` at p0."""
    predicted = predicted_overlap(p0, young)
    if predicted > limit:
        raise StiffnessError(
            f"stiffness too low for this stress: p0 = {p0:.4g} Pa with contact.young = {young:.3g} Pa gives mean "
            f"contact overlaps of at least {100 * predicted:.2g} % of the radius (limit {100 * limit:g} %; measured "
            f"samples: 4.5 to 7.5·p/Y); raise contact.young to at least {2000 * p0:.3g} Pa (Y/p0 >= 2000 leaves room "
            f"for the paths, which raise p up to ~2·p0) or lower sample.p0")


def check_stiffness(state, p: float, young: float, *, stage: str, limit: float = MAX_MEAN_OVERLAP) -> float:
    """Mean overlap over radius of the contacts of ``state`` (:func:`dem.measure.relative_overlaps`);
    raises :class:`StiffnessError` when it is above ``limit``. Returns it."""
    from .measure import relative_overlaps

    overlaps = relative_overlaps(state)
    mean = float(overlaps.mean()) if overlaps.size else 0.0
    if mean > limit:
        # the paths raise p up to ~2·p0: ask for twice the Y that would just do at p0
        raise StiffnessError(stiffness_error(mean, young, f"at p = {p:.4g} Pa after {stage}", limit, headroom=2.0,
                                             worst=float(overlaps.max())))
    return mean


def consolidation_strain_rate(d_mean: float, p0: float, density: float) -> float:
    """1/s, the wall speed limit of the consolidation servo as a strain rate: inertial number
    I = ε̇·d̄·√(ρ/p0) = :data:`CONSOLIDATION_INERTIAL_NUMBER` (d̄ the mean diameter, m; ρ kg/m³)."""
    return CONSOLIDATION_INERTIAL_NUMBER / (d_mean * math.sqrt(density / p0))


def consolidate_to(state, p0: float, settings: SampleSettings, *, max_strain_rate: float, chunk: int,
                   max_steps: int, steps: int = 0) -> tuple[int, float, float]:
    """Isotropic servo consolidation of ``state`` to ``p0`` (Pa), in place.

    All three wall pairs are servo-controlled to p0, the wall speeds limited to
    ``max_strain_rate``·L/2, until every wall stress is within ``settings.stress_tolerance``·p0
    and the unbalanced-force ratio is below ``settings.unbalanced_tolerance`` (checked every
    ``chunk`` steps). ``steps`` are the steps already spent on the sample; with them the budget
    ``max_steps`` is exceeded, :class:`ConsolidationError`.

    Returns (steps including ``steps``, final relative stress error, unbalanced-force ratio).
    """
    vmax = 0.5 * max_strain_rate * state.box_lengths
    servo = WallControl.stress(p0, gain=0.5, max_velocity=vmax)
    while True:
        advance(state, chunk, servo)
        steps += chunk
        err = np.abs(wall_stresses(state) / p0 - 1.0).max()
        unbalanced = unbalanced_force_ratio(state)
        if err <= settings.stress_tolerance and unbalanced <= settings.unbalanced_tolerance:
            return steps, float(err), float(unbalanced)
        if steps > max_steps:
            hint = ("sample.damping = 0: raise it (0.2 as in Yade and PFC)" if settings.damping == 0.0 else
                    "relax sample.stress_tolerance or sample.unbalanced_tolerance, check the contact law, or check "
                    "that an imported packing fills its box")
            raise ConsolidationError(f"consolidation to p0 = {p0:g} Pa not reached in {max_steps} steps "
                                     f"(wall stress error {err:.2e}, unbalanced-force ratio {unbalanced:.2e}): {hint}")


def compact_to_void_ratio(state, law: ContactLaw, settings: SampleSettings, p: float, *, max_strain_rate: float,
                          chunk: int, max_steps: int, steps: int = 0, log=None, trace: list | None = None):
    """Servo compaction at ``p`` (Pa) with a falling friction until the void ratio reaches
    ``settings.target_void_ratio`` (the porosity-controlled compaction of Yade's triaxial scripts).

    The walls are servo-controlled to p as in :func:`consolidate_to`, starting at the material's
    friction. At each check where the packing has settled (wall stresses within
    :data:`SETTLED_STRESS`·p, unbalanced-force ratio below :data:`SETTLED_UNBALANCED`, or
    :data:`FAR_UNBALANCED` while e is more than :data:`NEAR_TOLERANCES` tolerances above the
    target) with e above the target, the friction is multiplied by :data:`FRICTION_DECREMENT`
    (:data:`FAR_DECREMENT` while far): lower friction, denser packing; until the packing first
    settles the wall speed limit is :data:`FAR_SPEEDUP` times ``max_strain_rate``'s. The first
    settled e at most :data:`STOP_TOLERANCE` tolerances above the target ends it. Lowering the
    friction can make the packing flow: its stress drops, the servo drives the walls in at their
    speed limit and e falls steadily for thousands of steps, past the target (``dem/README.md``).
    At the first check (settled or not) where a compaction has brought e below the target the
    material's friction is restored (:data:`ARREST`), which jams the packing there. An overshoot
    below the target by more than ``void_ratio_tolerance`` all the same is undone: back to the
    packing of the k-th check before at the k-th overshoot, on with friction steps half as large in
    the logarithm each time and the stop at the window's top, at most :data:`MAX_OVERSHOOTS` times.
    The friction is left at the value reached: the caller restores the material's and consolidates.
    ``trace``, a list, receives one tuple per check: (steps, compaction friction in degrees, e,
    wall-stress error, unbalanced-force ratio, arrested).

    Raises :class:`VoidRatioError` when the friction has reached zero and the consolidated packing
    is still looser than the target (denser than this size distribution packs) or the overshoots
    are exhausted, and :class:`ConsolidationError` past ``max_steps``. Returns (the state: ``state``
    or a restored copy of it, steps including ``steps``, a dict with ``controlled_friction_deg``,
    ``controlled_void_ratio``, ``controlled_overshoots`` and ``controlled_arrests``).
    """
    target, tol = settings.target_void_ratio, settings.void_ratio_tolerance
    vmax = 0.5 * max_strain_rate * state.box_lengths
    servo = WallControl.stress(p, gain=0.5, max_velocity=vmax)
    fast = WallControl.stress(p, gain=0.5, max_velocity=FAR_SPEEDUP * vmax)
    phi, overshoots, first, arrests = law.friction_deg, 0, steps, 0
    arrested = False  # the material's friction is on since e passed the target in a compaction
    history = []  # (packing, friction) at the settled checks above the target, the last MAX_OVERSHOOTS
    state.law[MU] = math.tan(math.radians(phi))
    while True:
        advance(state, chunk, servo if history or overshoots else fast)
        steps += chunk
        err = np.abs(wall_stresses(state) / p - 1.0).max()
        unbalanced = unbalanced_force_ratio(state)
        e = void_ratio(state)
        near = e - target <= NEAR_TOLERANCES * tol
        if ARREST and history and not arrested and e < target:
            # a compaction passing the target, settled or not: the material's friction jams it
            # near there (at the lowered friction the flow runs on for thousands of steps)
            arrested, arrests = True, arrests + 1
            state.law[MU] = math.tan(math.radians(law.friction_deg))
        if trace is not None:
            trace.append((steps - first, phi, e, float(err), float(unbalanced), arrested))
        if err <= SETTLED_STRESS and unbalanced <= (SETTLED_UNBALANCED if near else FAR_UNBALANCED):
            if log:
                log(f"void-ratio control: step {steps - first}, friction {phi:.4g} deg, e = {e:.4f}")
            # after an overshoot the stop moves up to the window's top: the avalanche then has
            # the whole window below it
            if e <= target + min(1.0, STOP_TOLERANCE * 2 ** overshoots) * tol:
                if e >= target - tol or not history:  # no history: at the material's friction (check_void_ratio)
                    return state, steps, {"controlled_friction_deg": phi, "controlled_void_ratio": e,
                                          "controlled_overshoots": overshoots, "controlled_arrests": arrests,
                                          "control_steps": steps - first}
                overshoots += 1
                if overshoots > MAX_OVERSHOOTS:
                    raise VoidRatioError(
                        f"target_void_ratio: {target:g} ± {tol:g} missed {overshoots} times at p = {p:.4g} Pa: "
                        f"lowering the friction collapses the packing past it (last e = {e:.4f} at "
                        f"{phi:.3g} deg); widen sample.void_ratio_tolerance")
                # the packing just before the avalanche was on its edge: go further back each time
                back = max(0, len(history) - overshoots)
                (packing, phi), history = history[back], history[:back]
                state = packing.copy()
                state.law[MU] = math.tan(math.radians(phi))
                arrested = False
                continue
            arrested = False  # settled above the window's stop (after an arrest, too): compact on
            if phi == 0.0:
                if err <= settings.stress_tolerance and unbalanced <= settings.unbalanced_tolerance:
                    raise VoidRatioError(
                        f"target_void_ratio: {target:g} is denser than this preparation packs these sizes: "
                        f"e = {e:.4f} at p = {p:.4g} Pa with zero friction; give a larger target_void_ratio")
            else:
                history = history[-MAX_OVERSHOOTS:] + [(state.copy(), phi)]
                # smaller friction steps after each overshoot: 0.95, 0.975, 0.987, ...
                phi *= (FRICTION_DECREMENT if near else FAR_DECREMENT) ** (0.5 ** overshoots)
                phi = phi if phi >= MIN_COMPACTION_FRICTION else 0.0
                state.law[MU] = math.tan(math.radians(phi))
        if steps > max_steps:
            raise ConsolidationError(f"void-ratio control to target_void_ratio = {target:g} at p = {p:g} Pa not "
                                     f"reached in {max_steps} steps (e = {e:.4f}, compaction friction "
                                     f"{phi:.3g} deg, wall stress error {err:.2e}, unbalanced-force ratio "
                                     f"{unbalanced:.2e})")


def check_void_ratio(e: float, law: ContactLaw, settings: SampleSettings, p: float, friction_deg: float) -> float:
    """``e``, the void ratio of the consolidated packing at ``p``, if it is within
    ``void_ratio_tolerance`` of ``target_void_ratio``; else :class:`VoidRatioError`, which says
    whether the target is looser than the material's friction packs (``friction_deg``, the
    controller's last compaction friction, is the material's) or the controller overshot it."""
    target, tol = settings.target_void_ratio, settings.void_ratio_tolerance
    if abs(e - target) <= tol:
        return e
    if friction_deg == law.friction_deg and e < target:
        raise VoidRatioError(
            f"target_void_ratio: {target:g} is looser than this preparation packs these sizes: e = {e:.4f} at "
            f"p = {p:.4g} Pa with the material's friction {law.friction_deg:g} deg; give a smaller target_void_ratio")
    raise VoidRatioError(
        f"target_void_ratio: e = {e:.4f} at p = {p:.4g} Pa after consolidation, outside {target:g} ± {tol:g} (the "
        f"friction control stopped at {friction_deg:.3g} deg); widen sample.void_ratio_tolerance")


@jit
def random_sequential_addition(radius, lo, hi, seed, max_tries):
    """Place spheres of the given radii (in this order) uniformly at random in the box [lo, hi]
    without overlap; returns (N, 3) positions, or raises if one cannot be placed."""
    np.random.seed(seed)
    n = radius.shape[0]
    r_max = radius.max()
    h = 2.0 * r_max
    nc = np.empty(3, dtype=np.int64)
    for a in range(3):
        nc[a] = max(1, int((hi[a] - lo[a]) / h))
    width = (hi - lo) / nc
    head = -np.ones(nc[0] * nc[1] * nc[2], dtype=np.int64)
    nxt = -np.ones(n, dtype=np.int64)
    pos = np.zeros((n, 3))
    for p in range(n):
        r = radius[p]
        placed = False
        for _ in range(max_tries):
            x = lo[0] + r + np.random.random() * (hi[0] - lo[0] - 2 * r)
            y = lo[1] + r + np.random.random() * (hi[1] - lo[1] - 2 * r)
            z = lo[2] + r + np.random.random() * (hi[2] - lo[2] - 2 * r)
            cx = min(int((x - lo[0]) / width[0]), nc[0] - 1)
            cy = min(int((y - lo[1]) / width[1]), nc[1] - 1)
            cz = min(int((z - lo[2]) / width[2]), nc[2] - 1)
            free = True
            for ax in range(max(cx - 1, 0), min(cx + 2, nc[0])):
                for ay in range(max(cy - 1, 0), min(cy + 2, nc[1])):
                    for az in range(max(cz - 1, 0), min(cz + 2, nc[2])):
                        q = head[(ax * nc[1] + ay) * nc[2] + az]
                        while q >= 0 and free:
                            dx = pos[q, 0] - x
                            dy = pos[q, 1] - y
                            dz = pos[q, 2] - z
                            rr = radius[q] + r
                            if dx * dx + dy * dy + dz * dz < rr * rr:
                                free = False
                            q = nxt[q]
            if free:
                pos[p, 0] = x
                pos[p, 1] = y
                pos[p, 2] = z
                c = (cx * nc[1] + cy) * nc[2] + cz
                nxt[p] = head[c]
                head[c] = p
                placed = True
                break
        if not placed:
            raise ValueError("initial_porosity: the random cloud is too dense to place every sphere")
    return pos


def random_cloud(n: int, sizes: SizeDistribution, box_aspect, initial_porosity: float, seed: int,
                 *, shrink: float = 1.0):
    """Radii (uniform in [r_min, r_max], times ``shrink``) and non-overlapping random positions in a
    box of the given aspect whose porosity is ``initial_porosity``; rows sorted by grid cell.

    Returns pos (N, 3) m, radius (N,) m, wall_pos (6,) m.
    """
    rng = np.random.default_rng(seed)
    radius = rng.uniform(sizes.r_min, sizes.r_max, n) * shrink
    solid = (4.0 / 3.0 * np.pi * radius**3).sum()
    aspect = np.asarray(box_aspect, dtype=float)
    scale = (solid / (1.0 - initial_porosity) / aspect.prod()) ** (1.0 / 3.0)
    lengths = aspect * scale
    if np.any(lengths < 2.0 * radius.max()):
        raise ValueError("n_particles: too few particles for this box aspect (a side is shorter than a sphere)")
    order = np.argsort(-radius, kind="stable")  # big ones first: fewer rejections
    radius = radius[order]
    pos = random_sequential_addition(radius, np.zeros(3), lengths, int(rng.integers(2**31 - 1)), 10000)
    cell_of = cell_grid(pos, 2.0 * radius.max())[3]
    local = np.argsort(cell_of, kind="stable")
    wall_pos = np.array([0.0, lengths[0], 0.0, lengths[1], 0.0, lengths[2]])
    return np.ascontiguousarray(pos[local]), np.ascontiguousarray(radius[local]), wall_pos


def scale_state(state, factor: float) -> None:
    """Scale a packing uniformly in place (homothety about the origin): lengths × f, forces × f²,
    moments × f³, masses × f³, rotations unchanged; velocities set to zero. With k_n ∝ R,
    stresses are unchanged."""
    f = float(factor)
    for name in ("pos", "radius", "wall_pos", "pos_built", "radius_built"):
        getattr(state, name)[...] *= f
    state.skin *= f
    state.hist[:, 3:6] *= f**2
    if state.law[ROLLING_FORM] != ROLLING_TOTAL:  # moments; the total form stores a rotation
        state.hist[:, 6:10] *= f**3
    state.out[:, :3] *= f**2
    state.out[:, 3:] *= f**3
    state.force *= f**2
    state.torque *= f**3
    state.wall_force *= f**2
    state.wall_stiffness *= f
    state.wall_prev[0] *= f**2
    state.wall_prev[1] *= f
    state.mass *= f**3
    state.inertia *= f**5
    state.inv_mass /= f**3
    state.inv_inertia /= f**5
    state.vel[:] = 0.0
    state.angvel[:] = 0.0
    state.wall_vel[:] = 0.0
    state.dt *= f


def build_sample(law: ContactLaw, sizes: SizeDistribution, settings: SampleSettings, *,
                 chunk: int = 500, max_steps: int = 2_000_000, max_strain_rate: float | None = None,
                 overlap_limit: float | None = MAX_MEAN_OVERLAP, log=None):
    """Make a consolidated sample (see the module docstring).

    Parameters
    ----------
    chunk : steps between two checks of the stopping criteria
    max_steps : error if expansion plus consolidation need more steps
    max_strain_rate : 1/s, servo wall speed limit as a strain rate; default from an inertial
        number of 1e-3 at p0
    overlap_limit : largest mean overlap over radius accepted (:func:`check_stiffness`, before the
        expansion from :func:`predicted_overlap`, after it and after consolidation as measured);
        None switches the check off (to study a soft material knowingly)
    log : callable(str) or None, progress messages

    Raises
    ------
    StiffnessError
        "stiffness too low for this stress", naming the overlap and the Y that would do
    ConsolidationError
        consolidation not reached within ``max_steps``
    EngineError
        the expansion budget exhausted, no dissipation at all, or a state that blew up
        (:func:`dem.engine.check_state`)

    Returns
    -------
    state : DemState, info : dict
    """
    t_start = _time.perf_counter()
    p0 = settings.p0
    p_prep = p0 if settings.preparation_p0 is None else settings.preparation_p0
    if overlap_limit is not None:  # even the densest packing would overlap too much: say so first
        check_predicted_stiffness(max(p0, p_prep), law.young, overlap_limit)
    if settings.damping == 0.0 and law.friction_deg == 0.0 and law.rolling_eta is None:
        raise EngineError("sample.damping = 0 with contact.friction_deg = 0 and elastic rolling: nothing dissipates "
                          "kinetic energy, the sample can never become quasi-static; set sample.damping > 0 "
                          "(0.2 as in Yade and PFC)")
    if settings.preparation_p0 is None:
        prepared = _prepare(law, sizes, settings, p_prep, chunk, max_steps, max_strain_rate, overlap_limit, log)
    else:  # the samples of one preparation at several p0 share the packing up to here
        key = (law, sizes, dataclasses.replace(settings, p0=p_prep), chunk, max_steps, max_strain_rate, overlap_limit)
        if key not in _PREPARED:
            _PREPARED.clear()
            _PREPARED[key] = _prepare(law, sizes, settings, p_prep, chunk, max_steps, max_strain_rate, overlap_limit,
                                      log)
        state, *rest, controlled = _PREPARED[key]
        prepared = (state.copy(), *rest, dict(controlled))
    state, expansion_steps, factor, steps, err, unbalanced, controlled = prepared
    if p0 != p_prep:
        rate = max_strain_rate or consolidation_strain_rate(2.0 * sizes.r_mean, p0, law.density)
        steps, err, unbalanced = consolidate_to(state, p0, settings, max_strain_rate=rate, chunk=chunk,
                                                max_steps=max_steps, steps=steps)
    if overlap_limit is not None:
        check_stiffness(state, p0, law.young, stage="consolidation", limit=overlap_limit)
    state.wall_vel[:] = 0.0
    info = dict(expansion_steps=expansion_steps, consolidation_steps=steps - expansion_steps,
                homothety=factor, wall_time=_time.perf_counter() - t_start, dt=state.dt,
                stress_error=err, unbalanced=unbalanced, **controlled)
    if log:
        log(f"consolidation: {steps - expansion_steps} steps, error {err:.2e}, unbalanced {unbalanced:.2e}")
    return state, info


def _prepare(law, sizes, settings, p_prep, chunk, max_steps, max_strain_rate, overlap_limit, log):
    """Steps 1–4 of the module docstring up to the consolidation at the preparation stress
    ``p_prep``; returns (state, expansion steps, homothety factor, steps, stress error,
    unbalanced-force ratio, the controller's info)."""
    target = settings.target_void_ratio
    # to a target the expansion starts from the loosest packing (the material's friction); the
    # controller then only has to densify
    state, drawn = _loose_cloud(law, sizes, settings, law.friction_deg if target is not None
                                else settings.compaction_friction_deg)
    steps = _expand_radii(state, p_prep, settings, chunk=chunk, max_steps=max_steps)
    expansion_steps = steps
    if overlap_limit is not None:  # homothety and consolidation keep δ/R at this stress level
        check_stiffness(state, float(axis_stresses(state).mean()), law.young, stage="radius expansion",
                        limit=overlap_limit)
    factor = float(drawn[0] / state.radius[0])  # every radius grew by the same factor
    scale_state(state, factor)
    if log:
        log(f"expansion: {steps} steps, homothety x{factor:.4f}")

    # 4. friction restored, isotropic servo consolidation
    state.law = law_vector(law)
    state.dt = min(critical_timestep(state, safety=settings.dt_safety),
                   critical_timestep(state, safety=settings.dt_safety, coordination=12))
    controlled = {}
    if target is not None:
        rate = max_strain_rate or consolidation_strain_rate(2.0 * sizes.r_mean, p_prep, law.density)
        state, steps, controlled = compact_to_void_ratio(state, law, settings, p_prep, max_strain_rate=rate,
                                                         chunk=chunk, max_steps=max_steps, steps=steps, log=log)
        state.law = law_vector(law)
        if log:
            log(f"void-ratio control: e = {controlled['controlled_void_ratio']:.4f} at compaction friction "
                f"{controlled['controlled_friction_deg']:.3g} deg")
    rate = max_strain_rate or consolidation_strain_rate(2.0 * sizes.r_mean, p_prep, law.density)
    steps, err, unbalanced = consolidate_to(state, p_prep, settings, max_strain_rate=rate, chunk=chunk,
                                            max_steps=max_steps, steps=steps)
    if target is not None:
        controlled["prepared_void_ratio"] = check_void_ratio(void_ratio(state), law, settings, p_prep,
                                                             controlled["controlled_friction_deg"])
    return state, expansion_steps, factor, steps, err, unbalanced, controlled


def _loose_cloud(law: ContactLaw, sizes: SizeDistribution, settings: SampleSettings, friction_deg: float):
    """Step 1: the random cloud, radii shrunk so that the dense packing will need expansion, with
    the compaction friction ``friction_deg``. Returns the state and the radii drawn (m)."""
    shrink = ((1.0 - settings.initial_porosity) / (1.0 - DENSE_POROSITY)) ** (1.0 / 3.0)
    pos, radius, wall_pos = random_cloud(settings.n_particles, sizes, settings.box_aspect,
                                         settings.initial_porosity, settings.seed, shrink=shrink)
    compaction = law_vector(law, friction_deg=friction_deg)
    state = make_state(pos, radius, wall_pos, compaction, damping=settings.damping, dt=1.0)
    state.dt = critical_timestep(state, safety=settings.dt_safety, coordination=12)
    return state, radius / shrink


def _expand_radii(state, p0: float, settings: SampleSettings, *, chunk: int, max_steps: int) -> int:
    """Step 2: grow every radius at a common rate, walls fixed, until the mean wall stress reaches
    p0; then one chunk at rest. Returns the steps run."""
    steps = 0
    while True:
        p_mean = axis_stresses(state).mean()
        # fast while a gas, slow once stress chains form so that the packing stays quasi-static
        per_step = 1e-4 if p_mean < 1e-3 * p0 else (1e-5 if p_mean < 0.1 * p0 else 3e-6)
        # the critical step grows with the radius (m/k ∝ R²): recheck it as the spheres grow
        state.dt = critical_timestep(state, safety=settings.dt_safety, coordination=12)
        advance(state, chunk, WallControl(radius_growth_rate=per_step / state.dt))
        steps += chunk
        if axis_stresses(state).mean() >= p0:
            break
        if steps > max_steps:
            raise EngineError(f"radius expansion did not reach p0 = {p0:g} Pa in {max_steps} steps (mean wall "
                              f"stress {axis_stresses(state).mean():.3g} Pa): raise max_steps or lower "
                              f"sample.initial_porosity (now {settings.initial_porosity:g})")
    advance(state, chunk, WallControl.fixed())
    return steps + chunk

