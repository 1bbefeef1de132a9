"""The DEM engine's contract: a state of plain arrays, and :func:`advance` running n steps at once.

State (:class:`DemState`, SI units, N particles, M candidate pairs):

================== ============ ====================================================================
``pos``            (N, 3) m     centres
``vel``            (N, 3) m/s   velocities (leapfrog: at the half step before the next force step)
``angvel``         (N, 3) rad/s angular velocities (same half step)
``radius``         (N,) m
``mass``           (N,) kg      and ``inertia`` (N,) kg·m² = 0.4·m·R² (solid spheres)
``inv_mass``       (N,) 1/kg    and ``inv_inertia``; 0 marks a particle whose motion is prescribed
                                (it keeps its ``vel``/``angvel``, feels no force)
``force``          (N, 3) N     total contact force of the last step (and ``torque`` (N, 3) N·m)
``ids``            (N,) int     original particle index (rows are reordered for locality)
``wall_pos``       (6,) m       walls x−, x+, y−, y+, z−, z+ (plane coordinates; x− < x+ …)
``wall_vel``       (6,) m/s     velocity of each wall along its axis (global sign)
``wall_force``     (6,) N       total normal force the particles exert on each wall (≥ 0), last step
``wall_stiffness`` (6,) N/m     Σ k_n of the wall's contacts, last step (servo gain, time step)
``pair_i, pair_j`` (M,) int     candidate pairs i < j of the Verlet list, sorted; ``ptr`` (N+1,) CSR
``hist``           (M, 10)      contact history: normal (3), shear force (3, N), rolling moment
                                (3, N·m), twisting moment (1, N·m) — see :mod:`dem.contact`
``out``            (M, 9)       force on i (3, N), torque on i (3), torque on j (3) of the last step
``law``            (9,)         contact-law vector from :func:`dem.contact.law_vector`
``dt``             s            time step; ``damping`` local damping coefficient; ``skin`` m
``energy``         (13,)        energy bookkeeping, read it with :func:`dem.measure.energies`
``steps``, ``time`` int, s      steps run and simulated time
================== ============ ====================================================================

Walls are rigid frictionless planes. :func:`advance` moves them from :class:`WallControl`: per
axis either a prescribed strain rate (``ε̇ > 0`` compresses; ``ε = ln(L0/L)``), or servo control
of both walls to a target stress (plus an optional linear coupling to the measured mean stresses,
so that "p constant" or "b constant" are held inside the loop), or velocities set by the caller.

Typical use (the apparatus)::

    state = make_state(pos, radius, wall_pos, law_vector(contact_law), damping=0.2)
    state.dt = critical_timestep(state, safety=0.3)
    control = WallControl.stress((p0, p0, p0), max_velocity=0.01)
    advance(state, 1000, control, energy_interval=100)
    m = measure(state)  # dem.measure: wall stresses, stress tensor, porosity, ...

Nothing here loops over particles in Python; :func:`advance` is one compiled call.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from . import kernels
from .contact import HIST_SIZE, LAW_SIZE, OUT_SIZE, WALL_YOUNG, pair_stiffness, total_moments, wall_stiffness
from .jit import jit, set_threads


class EngineError(ValueError):
    """Bad engine input or a simulation that went wrong (NaN, particle out of the box)."""


@dataclass(eq=False)
class DemState:
    """Plain arrays of a DEM sample in a box of six walls (see the module docstring)."""

    pos: np.ndarray
    vel: np.ndarray
    angvel: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    inv_mass: np.ndarray
    inv_inertia: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    ids: np.ndarray
    wall_pos: np.ndarray
    wall_vel: np.ndarray
    wall_force: np.ndarray
    wall_stiffness: np.ndarray
    law: np.ndarray
    dt: float
    damping: float
    skin: float
    ptr: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pair_i: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pair_j: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    jptr: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    jlist: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    hist: np.ndarray = field(default_factory=lambda: np.zeros((0, HIST_SIZE)))
    out: np.ndarray = field(default_factory=lambda: np.zeros((0, OUT_SIZE)))
    pos_built: np.ndarray | None = None
    radius_built: np.ndarray | None = None
    wall_prev: np.ndarray = field(default_factory=lambda: np.zeros((2, 6)))
    energy: np.ndarray = field(default_factory=lambda: np.zeros(kernels.E_SIZE))
    counters: np.ndarray = field(default_factory=lambda: np.zeros(kernels.C_SIZE, dtype=np.int64))
    time: float = 0.0

    @property
    def n(self) -> int:
        """Number of particles."""
        return self.pos.shape[0]

    @property
    def steps(self) -> int:
        """Time steps run so far."""
        return int(self.counters[kernels.C_STEPS])

    @property
    def rebuilds(self) -> int:
        """Verlet-list rebuilds so far."""
        return int(self.counters[kernels.C_REBUILDS])

    @property
    def box_lengths(self) -> np.ndarray:
        """(3,) m, current distances between opposite walls."""
        return self.wall_pos[1::2] - self.wall_pos[0::2]

    def particles(self) -> kernels.Particles:
        """The per-particle arrays as the kernels take them (views, not copies)."""
        return kernels.Particles(self.pos, self.vel, self.angvel, self.radius, self.mass, self.inertia,
                                 self.inv_mass, self.inv_inertia, self.force, self.torque)

    def walls(self) -> kernels.Walls:
        """The wall arrays as the kernels take them (views, not copies)."""
        return kernels.Walls(self.wall_pos, self.wall_vel, self.wall_force, self.wall_stiffness, self.wall_prev)

    def verlet(self) -> kernels.VerletList:
        """The candidate pairs, their indices and contact rows as the kernels take them."""
        return kernels.VerletList(self.ptr, self.pair_i, self.pair_j, self.jptr, self.jlist, self.hist, self.out,
                                  self.pos_built, self.radius_built)

    def stepping(self, *, growth: float = 0.0, energy_interval: int = 0, n_chunks: int = 1) -> kernels.Stepping:
        """How the kernels step this state: its dt, damping and skin, with the radius growth rate
        (1/s), the energy interval (0 = no books) and the number of chunks (threads) given."""
        return kernels.Stepping(float(self.dt), float(self.damping), float(self.skin), float(growth),
                                int(energy_interval), int(n_chunks))

    def books(self) -> kernels.Books:
        """The energy books and counters as the kernels take them (views, not copies)."""
        return kernels.Books(self.energy, self.counters)

    def copy(self) -> "DemState":
        """A deep copy (every array copied)."""
        kw = {}
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            kw[name] = v.copy() if isinstance(v, np.ndarray) else v
        return DemState(**kw)


def sphere_mass(radius: np.ndarray, density: float) -> tuple[np.ndarray, np.ndarray]:
    """Mass (kg) and moment of inertia (kg·m²) of solid spheres."""
    mass = density * 4.0 / 3.0 * np.pi * radius**3
    return mass, 0.4 * mass * radius**2


def make_state(pos, radius, wall_pos, law, *, damping: float = 0.2, dt: float | None = None,
               skin: float | None = None, vel=None, angvel=None, dt_safety: float = 0.3) -> DemState:
    """A state at rest (unless ``vel``/``angvel`` are given) with no contact history.

    Parameters
    ----------
    pos : (N, 3) m; radius : (N,) m; wall_pos : (6,) m (x−, x+, y−, y+, z−, z+)
    law : (9,) contact-law vector (:func:`dem.contact.law_vector`)
    damping : local non-viscous damping coefficient in [0, 1)
    dt : s; default ``dt_safety`` × :func:`critical_timestep` of a dense packing
    skin : m, Verlet skin; default 0.1·min(radius)
    """
    pos = np.ascontiguousarray(pos, dtype=float)
    radius = np.ascontiguousarray(radius, dtype=float)
    wall_pos = np.ascontiguousarray(wall_pos, dtype=float)
    law = np.ascontiguousarray(law, dtype=float)
    n = pos.shape[0]
    if pos.ndim != 2 or pos.shape[1] != 3 or n < 1:
        raise EngineError(f"pos: must have shape (N, 3) with N >= 1, got {pos.shape}")
    if radius.shape != (n,) or not np.all(radius > 0) or not np.all(np.isfinite(radius)):
        raise EngineError(f"radius: must be {n} positive finite radii")
    if not np.all(np.isfinite(pos)):
        raise EngineError("pos: contains NaN or infinite values")
    if wall_pos.shape != (6,) or not np.all(wall_pos[1::2] > wall_pos[0::2]):
        raise EngineError("wall_pos: must be (x-, x+, y-, y+, z-, z+) with each minus wall below its plus wall")
    if law.shape != (LAW_SIZE,):
        raise EngineError(f"law: must be a contact-law vector of length {LAW_SIZE}")
    if not 0.0 <= damping < 1.0:
        raise EngineError(f"damping: must be in [0, 1), got {damping!r}")
    mass, inertia = sphere_mass(radius, law[kernels.DENSITY])
    zeros3 = np.zeros((n, 3))
    state = DemState(
        pos=pos.copy(), vel=zeros3.copy() if vel is None else np.array(vel, dtype=float),
        angvel=zeros3.copy() if angvel is None else np.array(angvel, dtype=float),
        radius=radius.copy(), mass=mass, inertia=inertia, inv_mass=1.0 / mass, inv_inertia=1.0 / inertia,
        force=zeros3.copy(), torque=zeros3.copy(), ids=np.arange(n, dtype=np.int64),
        wall_pos=wall_pos.copy(), wall_vel=np.zeros(6), wall_force=np.zeros(6), wall_stiffness=np.zeros(6),
        law=law.copy(), dt=1.0, damping=float(damping),
        skin=float(0.1 * radius.min() if skin is None else skin))
    state.dt = float(dt) if dt is not None else critical_timestep(state, safety=dt_safety, coordination=12)
    return state


@dataclass(frozen=True, kw_only=True)
class WallControl:
    """How the six walls move during :func:`advance` (one entry per axis x, y, z).

    mode : "strain_rate", "stress" or "velocity" per axis
    target_stress : Pa, servo target (stress mode), compression positive
    strain_rate : 1/s, ε̇ = −dL/dt / L (strain-rate mode), compression positive
    gain : -, fraction of the stress error closed per step through the measured wall stiffness
        (0 < gain ≤ 1; the sample is softer than the wall contacts, so the response is damped)
    max_velocity : m/s, wall speed limit of the servo (also the approach speed of a wall that
        touches nothing)
    coupling : (3, 3), target_a = target_stress[a] + Σ_b coupling[a][b]·σ̄_b with σ̄_b the measured
        mean stress of axis b (e.g. constant p with z strain-driven: x, y targets
        (3p − σ̄_z)/2 → target 1.5·p, coupling −0.5 on z)
    """

    mode: tuple[str, str, str] = ("strain_rate", "strain_rate", "strain_rate")
    target_stress: tuple[float, float, float] = (0.0, 0.0, 0.0)
    strain_rate: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gain: tuple[float, float, float] = (0.5, 0.5, 0.5)
    max_velocity: tuple[float, float, float] = (np.inf, np.inf, np.inf)
    coupling: tuple[tuple[float, float, float], ...] = ((0.0,) * 3,) * 3
    radius_growth_rate: float = 0.0  #: 1/s, dR/dt / R of every free particle (radius expansion)

    MODES = {"strain_rate": kernels.STRAIN_RATE, "stress": kernels.STRESS, "velocity": kernels.VELOCITY}

    def __post_init__(self):
        for name in ("mode", "target_stress", "strain_rate", "gain", "max_velocity"):
            if len(getattr(self, name)) != 3:
                raise EngineError(f"{name}: needs one entry per axis (x, y, z)")
        for m in self.mode:
            if m not in self.MODES:
                raise EngineError(f"mode: must be strain_rate, stress or velocity, got {m!r}")
        for a, g in enumerate(self.gain):
            if self.mode[a] == "stress" and not 0.0 < g <= 1.0:
                raise EngineError(f"gain: must be in (0, 1] on a stress-controlled axis, got {g!r}")
        for a, v in enumerate(self.max_velocity):
            if not v > 0.0:
                raise EngineError(f"max_velocity: must be positive, got {v!r}")
            if self.mode[a] == "stress" and not np.isfinite(v):
                raise EngineError("max_velocity: a stress-controlled axis needs a finite wall speed limit "
                                  "(it is also the approach speed of a wall without contacts)")
        c = np.asarray(self.coupling, dtype=float)
        if c.shape != (3, 3) or not np.all(np.isfinite(c)):
            raise EngineError("coupling: must be a finite 3x3 matrix")
        if not np.all(np.isfinite(self.target_stress)) or not np.all(np.isfinite(self.strain_rate)):
            raise EngineError("target_stress/strain_rate: must be finite")

    @classmethod
    def fixed(cls) -> "WallControl":
        """Walls at rest."""
        return cls()

    @classmethod
    def stress(cls, target, *, max_velocity, gain=0.5) -> "WallControl":
        """All three axes servo-controlled to ``target`` (Pa, scalar or per axis), wall speed
        limit ``max_velocity`` (m/s, scalar or per axis)."""
        t = np.broadcast_to(np.asarray(target, dtype=float), (3,))
        g = np.broadcast_to(np.asarray(gain, dtype=float), (3,))
        v = np.broadcast_to(np.asarray(max_velocity, dtype=float), (3,))
        return cls(mode=("stress",) * 3, target_stress=tuple(t), gain=tuple(g), max_velocity=tuple(v))

    def arrays(self):
        """(mode (3,) int64, table (3, 4) float64, coupling (3, 3) float64) for the kernel."""
        mode = np.array([self.MODES[m] for m in self.mode], dtype=np.int64)
        table = np.empty((3, 4))
        table[:, kernels.TARGET] = self.target_stress
        table[:, kernels.RATE] = self.strain_rate
        table[:, kernels.GAIN] = self.gain
        table[:, kernels.VMAX] = self.max_velocity
        return mode, table, np.ascontiguousarray(self.coupling, dtype=float)


def advance(state: DemState, n_steps: int, control: WallControl | None = None, *,
            energy_interval: int = 0, threaded: bool | None = None) -> DemState:
    """Run ``n_steps`` time steps of ``state`` in place, in one compiled call; return ``state``.

    Parameters
    ----------
    n_steps : number of steps (≥ 0)
    control : wall control; None keeps the walls at rest
    energy_interval : 0 = no energy bookkeeping; k > 0 = dissipation and wall work accumulated
        every step (exact increments) and the stored energies evaluated every k steps and at the
        last step (:func:`dem.measure.energies`). Tracking starts at the first step run with k > 0;
        :func:`reset_energy` restarts it.
    threaded : run the ``prange`` kernels on all the threads set (:func:`dem.jit.set_threads`);
        False runs them on one. None: threaded when more than one thread is set and
        N ≥ ``kernels.PARALLEL_MIN_PARTICLES``

    Raises
    ------
    EngineError
        if the state became non-finite or a particle escaped through a wall (:func:`check_state`).
    """
    if n_steps < 0:
        raise EngineError(f"n_steps: must be >= 0, got {n_steps!r}")
    if energy_interval < 0:
        raise EngineError(f"energy_interval: must be >= 0, got {energy_interval!r}")
    control = WallControl.fixed() if control is None else control
    mode, table, coupling = control.arrays()
    if threaded is None:
        threaded = numba.get_num_threads() > 1 and state.n >= kernels.PARALLEL_MIN_PARTICLES
    _canonical(state)
    state.counters[kernels.C_BLOWN_UP] = 0
    if state.pos_built is None:
        state.pos_built = state.pos.copy()
        state.radius_built = state.radius.copy()
    if state.ptr.shape[0] != state.n + 1:
        state.ptr = np.zeros(0, dtype=np.int64)  # forces a build at the first step
    previous = set_threads(None)
    if not threaded and previous > 1:
        set_threads(1)
    try:
        stepping = state.stepping(growth=control.radius_growth_rate, energy_interval=energy_interval,
                                  n_chunks=set_threads(None))
        verlet = kernels.advance_kernel(int(n_steps), stepping, state.law, state.particles(), state.walls(),
                                        state.verlet(), kernels.Control(mode, table, coupling), state.books())
    finally:
        if set_threads(None) != previous:
            set_threads(previous)
    state.ptr, state.pair_i, state.pair_j, state.jptr, state.jlist, state.hist, state.out = verlet[:7]
    state.time += n_steps * state.dt
    check_state(state)
    return state


def check_state(state: DemState) -> None:
    """Raise :class:`EngineError` on a state no quasi-static run can come back from.

    * a non-finite position, velocity, angular velocity or wall position (the time step was too
      large for the stiffest contact, or a NaN came in with the input);
    * a particle centre beyond a wall plane, i.e. a wall overlap larger than the radius: the
      wall spring (k = Y_w·R) then pushes with more than Y_w·R², the particle has been run over
      by a wall that moves too fast for it (or the time step is too large).

    The message names the particle (original id ``state.ids``), the wall or the array, the step
    and what to change.
    """
    finite = (np.isfinite(state.pos).all(axis=1) & np.isfinite(state.vel).all(axis=1)
              & np.isfinite(state.angvel).all(axis=1))
    if state.counters[kernels.C_BLOWN_UP] or not finite.all() or not np.isfinite(state.wall_pos).all():
        where = (f"particle {int(state.ids[np.flatnonzero(~finite)[0]])}" if not finite.all()
                 else "a wall position" if not np.isfinite(state.wall_pos).all() else "a particle position")
        raise EngineError(f"simulation blew up (non-finite state, first at {where}) by step {state.steps}: "
                          f"reduce dt (now {state.dt:.3e} s; critical_timestep(state) with dt_safety <= 0.3) "
                          f"and check the input for NaN")
    lo = state.wall_pos[0::2]
    hi = state.wall_pos[1::2]
    through = (state.pos < lo) | (state.pos > hi)
    if through.any():
        p, a = np.argwhere(through)[0]
        side = "-" if state.pos[p, a] < lo[a] else "+"
        depth = (lo[a] - state.pos[p, a]) if side == "-" else (state.pos[p, a] - hi[a])
        raise EngineError(f"particle {int(state.ids[p])} escaped through the {'xyz'[a]}{side} wall by step "
                          f"{state.steps} (wall overlap {depth / state.radius[p] + 1.0:.3g} radii): the walls "
                          f"move too fast for the particles (lower the wall speed limit max_velocity, now "
                          f"{state.wall_vel[2 * a + (side == '+')]:.3g} m/s on that wall) or dt is too large "
                          f"(now {state.dt:.3e} s)")


_FLOAT_ARRAYS = ("pos", "vel", "angvel", "radius", "mass", "inertia", "inv_mass", "inv_inertia", "force", "torque",
                 "wall_pos", "wall_vel", "wall_force", "wall_stiffness", "wall_prev", "hist", "out", "pos_built",
                 "radius_built", "law", "energy")
_INT_ARRAYS = ("ptr", "pair_i", "pair_j", "jptr", "jlist", "counters", "ids")


def _canonical(state: DemState) -> None:
    """Writable C-contiguous float64/int64 arrays (one compiled signature for every caller, e.g.
    arrays read back from netCDF); counters padded if they come from an older state."""
    for names, dtype in ((_FLOAT_ARRAYS, np.float64), (_INT_ARRAYS, np.int64)):
        for name in names:
            v = getattr(state, name)
            if v is None:
                continue
            if v.dtype != dtype or not v.flags.c_contiguous or not v.flags.writeable:
                setattr(state, name, np.array(v, dtype=dtype, order="C"))
    if state.counters.shape[0] < kernels.C_SIZE:
        state.counters = np.concatenate([state.counters, np.zeros(kernels.C_SIZE - state.counters.shape[0],
                                                                  dtype=np.int64)])
    if state.energy.shape[0] < kernels.E_SIZE:
        raise EngineError(f"energy: needs {kernels.E_SIZE} entries, got {state.energy.shape[0]}")


def set_skin(state: DemState, skin: float) -> None:
    """Set the Verlet-list skin (m) of ``state`` in place and rebuild the list for it now.

    The skin only decides how often the list is rebuilt (a larger skin: fewer rebuilds, more
    candidate pairs per step); no contact is ever missed, so the dynamics does not depend on it
    (bit for bit: a candidate pair not in contact adds an exact zero). The rebuild carries the
    contact history over and keeps the last step's contact output, so measurements between now
    and the next :func:`advance` read the same forces. Needed because the list in place was built
    for the old skin: with a larger skin, :func:`dem.neighbours.needs_rebuild` alone would let
    particles move past pairs the old list does not hold.
    """
    from .neighbours import build_verlet, transposed_index

    skin = float(skin)
    if not (np.isfinite(skin) and skin > 0.0):
        raise EngineError(f"skin: must be a positive length in m, got {skin!r}")
    state.skin = skin
    _canonical(state)
    if state.ptr.shape[0] != state.n + 1:
        return  # no list yet: the first step builds it with this skin
    n = state.n
    old_key = state.pair_i * n + state.pair_j
    old_out = state.out
    ptr, pair_i, pair_j, hist, out = build_verlet(state.pos, state.radius, skin, state.ptr, state.pair_j,
                                                  state.hist)
    key = pair_i * n + pair_j
    if old_key.size:  # both key lists sorted: (i, j) order is key order
        at = np.minimum(np.searchsorted(old_key, key), old_key.size - 1)
        kept = old_key[at] == key
        out[kept] = old_out[at[kept]]
    state.ptr, state.pair_i, state.pair_j, state.hist, state.out = ptr, pair_i, pair_j, hist, out
    state.jptr, state.jlist = transposed_index(pair_j, n)
    state.pos_built = state.pos.copy()
    state.radius_built = state.radius.copy()
    state.counters[kernels.C_REBUILDS] += 1


def reset_energy(state: DemState) -> None:
    """Restart the energy bookkeeping at the next step of :func:`advance` with energy on."""
    state.energy[:] = 0.0


@jit
def _contact_stiffness_sums(pair_i, pair_j, hist, pos, radius, wall_pos, law, coordination):
    """Per-particle Σ stiffness, translational (N/m) and rotational (N·m/rad)."""
    n = pos.shape[0]
    kt = np.zeros(n)
    kr = np.zeros(n)
    if coordination > 0:
        r_max = radius.max()
        for p in range(n):
            kn, ks, kroll, ktw = pair_stiffness(radius[p], r_max, law)
            kt[p] = coordination * max(kn, ks)
            kr[p] = coordination * (ks * radius[p] ** 2 + kroll + ktw)
        return kt, kr
    for k in range(pair_i.shape[0]):
        if hist[k, 0] == 0.0 and hist[k, 1] == 0.0 and hist[k, 2] == 0.0:
            continue
        i = pair_i[k]
        j = pair_j[k]
        kn, ks, kroll, ktw = pair_stiffness(radius[i], radius[j], law)
        kt[i] += max(kn, ks)
        kt[j] += max(kn, ks)
        kr[i] += ks * radius[i] ** 2 + kroll + ktw
        kr[j] += ks * radius[j] ** 2 + kroll + ktw
    for p in range(n):
        for a in range(3):
            if pos[p, a] - radius[p] < wall_pos[2 * a] or pos[p, a] + radius[p] > wall_pos[2 * a + 1]:
                kt[p] += wall_stiffness(radius[p], law[WALL_YOUNG])
    return kt, kr


def critical_timestep(state: DemState, *, safety: float = 0.3, coordination: int | None = None) -> float:
    """``safety`` × the smallest of √(m/K_t) and √(I/K_r) over the particles (s).

    K_t and K_r sum the translational (max(k_n, k_s), walls Y_w·R) and rotational
    (k_s·R² + k_r + k_t) stiffness of the particle's contacts (Yade's GlobalStiffnessTimeStepper
    in its scalar form). With ``coordination = z`` the contacts are not read: every particle is
    given z contacts with the largest particle instead — a bound for a packing not yet formed
    (cloud, radius expansion). Falls back on that bound (z = 12) when no contact exists.
    """
    if not 0.0 < safety <= 1.0:
        raise EngineError(f"dt_safety: must be in (0, 1], got {safety!r}")
    z = 0 if coordination is None else int(coordination)
    kt, kr = _contact_stiffness_sums(state.pair_i, state.pair_j, state.hist, state.pos, state.radius,
                                     state.wall_pos, state.law, z)
    if z == 0 and not np.any(kt > 0):
        return critical_timestep(state, safety=safety, coordination=12)
    free = (state.inv_mass > 0) & (kt > 0)
    if not np.any(free):
        raise EngineError("critical_timestep: no free particle has a contact")
    dt_t = np.sqrt(state.mass[free] / kt[free]).min()
    rot = free & (kr > 0)
    dt_r = np.sqrt(state.inertia[rot] / kr[rot]).min() if np.any(rot) else np.inf
    return float(safety * min(dt_t, dt_r))


#: per-particle arrays of the state, permuted together by :func:`reorder_for_locality`
PARTICLE_ARRAYS = ("pos", "vel", "angvel", "radius", "mass", "inertia", "inv_mass", "inv_inertia", "force",
                   "torque", "ids", "pos_built", "radius_built")


def reorder_for_locality(state: DemState) -> bool:
    """Sort the particle rows by grid cell, in place, so that neighbours sit close in memory.

    The Verlet list and the contact history follow (pairs renumbered, the members of a pair
    swapped where needed with the history's sign flipped accordingly), so the dynamics is the
    same up to round-off (summation order). ``state.ids`` keeps the original numbering. The
    sample builder sorts its cloud this way; call this after importing an unsorted packing.
    Returns False when the rows were already sorted.
    """
    from .neighbours import cell_grid

    cell_of = cell_grid(state.pos, 2.0 * state.radius.max() + state.skin)[3]
    order = np.argsort(cell_of, kind="stable")
    if np.array_equal(order, np.arange(state.n)):
        return False
    permute_particles(state, order)
    return True


def permute_particles(state: DemState, order: np.ndarray) -> None:
    """Renumber the particles in place: new row k is old row ``order[k]``; pairs and contact
    history follow (see :func:`reorder_for_locality`)."""
    from .neighbours import transposed_index

    n = state.n
    order = np.asarray(order, dtype=np.int64)
    if not np.array_equal(np.sort(order), np.arange(n)):
        raise EngineError("order: must be a permutation of the particle rows")
    new_index = np.empty(n, dtype=np.int64)
    new_index[order] = np.arange(n)
    for name in PARTICLE_ARRAYS:
        value = getattr(state, name)
        if value is not None:
            setattr(state, name, np.ascontiguousarray(value[order]))
    if state.pair_i.size:
        i = new_index[state.pair_i]
        j = new_index[state.pair_j]
        swap = i > j
        hist = state.hist.copy()
        out = state.out.copy()
        hist[swap, :9] *= -1.0  # normal, shear force and rolling moment seen from the other member
        out[swap, :3] *= -1.0
        out[swap, 3:6], out[swap, 6:9] = state.out[swap, 6:9], state.out[swap, 3:6]
        lo, hi = np.where(swap, j, i), np.where(swap, i, j)
        key = np.lexsort((hi, lo))
        state.pair_i = np.ascontiguousarray(lo[key])
        state.pair_j = np.ascontiguousarray(hi[key])
        state.hist = np.ascontiguousarray(hist[key])
        state.out = np.ascontiguousarray(out[key])
        ptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(state.pair_i, minlength=n), out=ptr[1:])
        state.ptr = ptr
        state.jptr, state.jlist = transposed_index(state.pair_j, n)



@jit
def _convert_rolling_history(pair_i, pair_j, radius, hist, law, to_total):
    """Rewrite slots 6..9 of every contact's history for the other rolling form, same moments."""
    for k in range(pair_i.shape[0]):
        nx, ny, nz = hist[k, 0], hist[k, 1], hist[k, 2]
        if nx == 0.0 and ny == 0.0 and nz == 0.0:
            continue
        _, _, kr, kt = pair_stiffness(radius[pair_i[k]], radius[pair_j[k]], law)
        if to_total:
            tx = -hist[k, 6] / kr if kr > 0.0 else 0.0
            ty = -hist[k, 7] / kr if kr > 0.0 else 0.0
            tz = -hist[k, 8] / kr if kr > 0.0 else 0.0
            if kt > 0.0:
                tx -= hist[k, 9] / kt * nx
                ty -= hist[k, 9] / kt * ny
                tz -= hist[k, 9] / kt * nz
            angle = math.sqrt(tx * tx + ty * ty + tz * tz)
            s = math.sin(0.5 * angle) / angle if angle > 0.0 else 0.5
            hist[k, 6] = tx * s
            hist[k, 7] = ty * s
            hist[k, 8] = tz * s
            hist[k, 9] = math.cos(0.5 * angle)
        else:
            mx, my, mz, mt, _ = total_moments(hist[k, 6], hist[k, 7], hist[k, 8], hist[k, 9], nx, ny, nz, kr, kt)
            hist[k, 6] = mx
            hist[k, 7] = my
            hist[k, 8] = mz
            hist[k, 9] = mt


def set_rolling_form(state: DemState, form: str) -> None:
    """Switch the rolling and twisting laws of ``state`` to ``form`` ("incremental" or "total"),
    in place, keeping every contact's moments: the stored history is converted, so the packing
    stays in the equilibrium it had (a paired comparison of the two forms on one sample).

    Elastic laws only (no η caps): there the two forms agree at this instant, M = −k·θ;
    incremental → total stores the rotation θ = −M_r/k_r − (M_t/k_t)·n (a twist only with
    twisting springs), total → incremental the moments of :func:`dem.contact.total_moments`.
    """
    from .contact import ETA_R, ETA_T, ROLLING_FORM, ROLLING_FORMS, ROLLING_TOTAL

    if form not in ROLLING_FORMS:
        raise EngineError(f"rolling_form: must be 'incremental' or 'total', got {form!r}")
    if state.law[ETA_R] >= 0.0 or state.law[ETA_T] >= 0.0:
        raise EngineError("rolling_form: only an elastic rolling law (no rolling_eta, twisting_eta) can change form")
    to_total = form == "total"
    if (state.law[ROLLING_FORM] == ROLLING_TOTAL) == to_total:
        return
    _canonical(state)
    _convert_rolling_history(state.pair_i, state.pair_j, state.radius, state.hist, state.law, to_total)
    state.law[ROLLING_FORM] = ROLLING_FORMS[form]
