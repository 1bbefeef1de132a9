"""Compiled kernels of one time step and of the time-step loop (called through :mod:`dem.engine`).

Plain functions over plain arrays; :mod:`dem.engine` documents the arrays. The arrays travel in
named tuples along their seams, so that a kernel takes the groups it works on:
:class:`Particles` (the per-particle arrays), :class:`Walls` (the six walls), :class:`VerletList`
(candidate pairs, their CSR and transposed indices, contact history and output, and the
positions the list was built at), :class:`Stepping` (time step, damping, skin, radius growth,
energy interval, threads), :class:`Control` (the wall control table) and :class:`Books` (energy
books and counters). Order within a step (leapfrog, as Yade's NewtonIntegrator):

1. rebuild the Verlet list if some particle moved (plus grew) by half the skin (tested at the end
   of the particle loop of the step before);
2. contact forces of all candidate pairs at the current positions (each pair writes only its
   own rows: no races);
3. per particle: gather the pair forces through the CSR and transposed indices (fixed order, so
   the result does not depend on the thread count), add the wall contacts (each wall's force and
   stiffness summed per chunk), apply local non-viscous damping, update ω, v, x (and radius,
   mass, inertia when growing);
4. wall work, servo control of the wall velocities, wall motion (serial, six walls).

Every threaded loop is the one ``prange`` of :func:`each_chunk`: one chunk of items per thread,
whose body is a single call of a serial function over its chunk (:data:`PAIRS`: the contact law,
:data:`MOVE`: the particle update, :data:`ENERGY`: the stored elastic energies). The parfor
passes then see a tiny body, compiled once for all three (on a large body they take most of the
compile time), the call is paid once per chunk, not per item, and the named tuples pass whole
into the call: Numba loses the writes to arrays that a ``prange`` body itself reads from a named
tuple by attribute (``tests/test_dem_jit.py``). Each chunk writes its sums (energies, wall
forces) to its own row of a table that is then added up in row order, so no sum depends on how
the threads were scheduled, and on one thread every sum runs in item order, as a plain loop's.
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from .contact import ALPHA, BETA_R, BETA_T, DENSITY, ROLLING_FORM, ROLLING_TOTAL, WALL_YOUNG, YOUNG, \
    law_tuple, moment_energies, normal_stiffness, sphere_contact, wall_normal_force
from .jit import FMA, chunk, inner_jit, jit, loop_jit, pjit, prange
from .neighbours import build_verlet, moved_too_far, needs_rebuild, transposed_index

#: per-particle arrays (see :mod:`dem.engine`)
Particles = namedtuple("Particles", "pos vel angvel radius mass inertia inv_mass inv_inertia force torque")
#: the six walls x−, x+, y−, y+, z−, z+: positions, velocities, forces, stiffnesses, and
#: ``prev`` (2, 6) = force and displacement of the last wall move (for the wall work)
Walls = namedtuple("Walls", "pos vel force stiffness prev")
#: candidate pairs with their indices, contact history and output, and the positions and radii
#: the list was built at
VerletList = namedtuple("VerletList", "ptr pair_i pair_j jptr jlist hist out pos_built radius_built")
#: how the steps run: time step (s), local damping (-), Verlet skin (m), radius growth rate
#: (1/s, dR/dt / R of the free particles), energy interval (steps, 0 = no books) and the number
#: of chunks (threads) of the threaded loops
Stepping = namedtuple("Stepping", "dt damping skin growth energy_interval n_chunks")
#: wall control: ``mode`` (3,) int64 per axis (STRAIN_RATE, STRESS, VELOCITY), ``table`` (3, 4)
#: (columns TARGET, RATE, GAIN, VMAX) and ``coupling`` (3, 3) of :meth:`dem.engine.WallControl.arrays`
Control = namedtuple("Control", "mode table coupling")
#: the run's books: ``energy`` (E_SIZE,) J and ``counters`` (C_SIZE,) int64
Books = namedtuple("Books", "energy counters")

# wall-control modes of each axis
STRAIN_RATE = 0  #: both walls of the axis move at ε̇·L/2 towards the centre (ε̇ > 0 compresses)
STRESS = 1  #: each wall servo-controlled to target + coupling·σ̄
VELOCITY = 2  #: wall velocities left as set from outside

# columns of the (3, 4) control table
TARGET = 0  #: Pa
RATE = 1  #: 1/s
GAIN = 2  #: -, fraction of the stress error closed per step through the wall stiffness
VMAX = 3  #: m/s, wall speed limit

# energy vector
E_KINETIC_T = 0
E_KINETIC_R = 1
E_NORMAL = 2
E_SHEAR = 3
E_ROLLING = 4
E_TWISTING = 5
D_FRICTION = 6
D_PLASTIC_MOMENT = 7
D_BROKEN = 8
D_DAMPING = 9
W_WALLS = 10
E_INITIAL = 11
E_STARTED = 12
E_SIZE = 13

# tasks of each_chunk
PAIRS = 0  #: the contact law of every candidate pair
MOVE = 1  #: gather, walls, damped leapfrog of every particle, and the rebuild test
ENERGY = 2  #: the stored elastic energy of every candidate pair

# columns of the per-chunk sums of each_chunk; MOVE writes the first 17, PAIRS and ENERGY theirs
S_WALL_FORCE = 0  #: 6 walls, N
S_WALL_STIFFNESS = 6  #: 6 walls, N/m
S_WALL_ENERGY = 12  #: J, elastic energy of the wall springs
S_DAMPING = 13  #: J, dissipated by local damping
S_KINETIC_T = 14  #: J
S_KINETIC_R = 15  #: J
S_TOO_FAR = 16  #: 1 when a particle of the chunk moved far enough for the Verlet list to be rebuilt
S_SLIP = 17  #: J, dissipated by Coulomb sliding (PAIRS)
S_PLASTIC = 18  #: J, dissipated by the rolling and twisting caps (PAIRS)
S_BROKEN = 19  #: J, elastic energy lost by contacts that opened (PAIRS)
S_ELASTIC = 20  #: J, stored normal, shear, rolling, twisting energy: 4 columns (ENERGY)
S_SIZE = 24

# counters
C_STEPS = 0
C_REBUILDS = 1
C_BLOWN_UP = 2  #: 1 when the loop stopped early on a non-finite position
C_SIZE = 3

@inner_jit(fastmath=FMA)
def _pair_range(lo, hi, c, particles, verlet, law, dt, sums):
    """The contact law over candidate pairs ``lo`` to ``hi - 1``; their (slip, plastic moment,
    broken) energies (J) go to row ``c`` of ``sums``."""
    pos, vel, angvel, radius = particles.pos, particles.vel, particles.angvel, particles.radius
    pair_i, pair_j, hist, out = verlet.pair_i, verlet.pair_j, verlet.hist, verlet.out
    slip = 0.0
    plastic = 0.0
    broken = 0.0
    values = law_tuple(law)
    for k in range(lo, hi):
        a, b, d = sphere_contact(k, pair_i[k], pair_j[k], pos, vel, angvel, radius, hist, out, values, dt)
        slip += a
        plastic += b
        broken += d
    sums[c, S_SLIP] = slip
    sums[c, S_PLASTIC] = plastic
    sums[c, S_BROKEN] = broken


@jit(inline="always")
def _gather(p, verlet):
    """Total pair force and torque on particle p (N, N·m): its rows as first member (CSR), then
    as second member (transposed index), always in this order."""
    out = verlet.out
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for k in range(verlet.ptr[p], verlet.ptr[p + 1]):
        fx += out[k, 0]
        fy += out[k, 1]
        fz += out[k, 2]
        tx += out[k, 3]
        ty += out[k, 4]
        tz += out[k, 5]
    for q in range(verlet.jptr[p], verlet.jptr[p + 1]):
        k = verlet.jlist[q]
        fx -= out[k, 0]
        fy -= out[k, 1]
        fz -= out[k, 2]
        tx += out[k, 6]
        ty += out[k, 7]
        tz += out[k, 8]
    return fx, fy, fz, tx, ty, tz


@jit(inline="always")
def _wall_pair(x, r, lo, hi, wall_young):
    """Normal forces (N, ≥ 0) and stiffnesses (N/m) of a sphere at coordinate ``x`` against the
    lower and the upper wall of one axis: ``(f_lo, k_lo, f_hi, k_hi)``."""
    f_lo = 0.0
    k_lo = 0.0
    f_hi = 0.0
    k_hi = 0.0
    if x - r < lo:
        f_lo, k_lo = wall_normal_force(x - lo, r, wall_young)
    if x + r > hi:
        f_hi, k_hi = wall_normal_force(hi - x, r, wall_young)
    return f_lo, k_lo, f_hi, k_hi


@jit(inline="always")
def _plus_walls(f, x, r, lo, hi, wall_young, axis, sums, c, do_energy):
    """Force component ``f`` (N) on a sphere at coordinate ``x`` plus the push of the two walls of
    ``axis``; a wall it touches gets its force and stiffness (and with ``do_energy`` the spring's
    elastic energy) added to row ``c`` of ``sums``."""
    f_lo, k_lo, f_hi, k_hi = _wall_pair(x, r, lo, hi, wall_young)
    if k_lo > 0.0:
        sums[c, S_WALL_FORCE + 2 * axis] += f_lo
        sums[c, S_WALL_STIFFNESS + 2 * axis] += k_lo
        if do_energy:
            sums[c, S_WALL_ENERGY] += 0.5 * f_lo * f_lo / k_lo
    if k_hi > 0.0:
        sums[c, S_WALL_FORCE + 2 * axis + 1] += f_hi
        sums[c, S_WALL_STIFFNESS + 2 * axis + 1] += k_hi
        if do_energy:
            sums[c, S_WALL_ENERGY] += 0.5 * f_hi * f_hi / k_hi
    return f + f_lo - f_hi


@jit(inline="always")
def _damped_kick(f, v, inv_m, damping, dt):
    """One component of the leapfrog kick with Cundall's local damping in Yade's 2nd-order form
    (sign of F·v at mid-step). Returns the new velocity, the energy the damping force dissipated
    over the step (J, F_d·v_mid·Δt) and v_mid² (for the kinetic energy at the step)."""
    acc = f * inv_m
    # copysign keeps this branch-free (the sign of F·v is random in a quasi-static packing); at
    # s = 0 either sign is right because then f = 0 or the damping term vanishes with f
    sg = math.copysign(1.0, f * (v + 0.5 * dt * acc))
    acc *= 1.0 - damping * sg
    v_mid = v + 0.5 * dt * acc
    return v + dt * acc, damping * sg * f * v_mid * dt, v_mid * v_mid


@jit(inline="always")
def _integrate(p, particles, damping, dt):
    """Damped leapfrog step of free particle p from its ``force`` and ``torque``: new v, x, ω.
    Returns the damping dissipation (J), Σ v_mid² and Σ ω_mid² of the step."""
    pos, vel, angvel, _, _, _, inv_mass, inv_inertia, force, torque = particles
    # loops over the axes (unrolled by LLVM): one inlined copy of the kick to compile, not six
    im = inv_mass[p]
    damp = 0.0
    v2 = 0.0
    for a in range(3):
        v, d, e = _damped_kick(force[p, a], vel[p, a], im, damping, dt)
        vel[p, a] = v
        pos[p, a] += dt * v
        damp += d
        v2 += e
    ii = inv_inertia[p]
    w2 = 0.0
    for a in range(3):
        w, d, e = _damped_kick(torque[p, a], angvel[p, a], ii, damping, dt)
        angvel[p, a] = w
        damp += d
        w2 += e
    return damp, v2, w2


@jit(inline="always")
def _grow(p, particles, grow, rho43pi):
    """Multiply the radius of particle p by ``grow``; mass and inertia follow (solid sphere)."""
    _, _, _, radius, mass, inertia, inv_mass, inv_inertia, _, _ = particles
    r_new = radius[p] * grow
    radius[p] = r_new
    mass[p] = rho43pi * r_new * r_new * r_new
    inertia[p] = 0.4 * mass[p] * r_new * r_new
    inv_mass[p] = 1.0 / mass[p]
    inv_inertia[p] = 1.0 / inertia[p]


@jit(inline="always")
def _move_particle(p, particles, verlet, wall_pos, law, damping, dt, growth, sums, c, do_energy):
    """Particle p: gather its pair forces, add the walls (their sums go to row ``c`` of ``sums``),
    store force and torque, then damp and integrate it (a fixed particle moves at its prescribed
    velocity). Returns the damping dissipation, and with ``do_energy`` the translational and
    rotational kinetic energy (J)."""
    pos, vel, _, radius, mass, inertia, inv_mass, _, force, torque = particles
    ft = _gather(p, verlet)
    r = radius[p]
    yw = law[WALL_YOUNG]
    for a in range(3):
        force[p, a] = _plus_walls(ft[a], pos[p, a], r, wall_pos[2 * a], wall_pos[2 * a + 1], yw, a, sums, c,
                                  do_energy)
        torque[p, a] = ft[3 + a]
    damp = 0.0
    ke_t = 0.0
    ke_r = 0.0
    if inv_mass[p] == 0.0:
        for a in range(3):
            pos[p, a] += dt * vel[p, a]
    else:
        damp, v2, w2 = _integrate(p, particles, damping, dt)
        if do_energy:
            ke_t = 0.5 * mass[p] * v2
            ke_r = 0.5 * inertia[p] * w2
        if growth != 0.0:
            _grow(p, particles, 1.0 + growth * dt, law[DENSITY] * 4.0 / 3.0 * math.pi)
    return damp, ke_t, ke_r


@inner_jit(fastmath=FMA)
def _move_range(lo, hi, c, particles, verlet, wall_pos, law, damping, dt, growth, half_skin, do_energy, sums):
    """:func:`_move_particle` over particles ``lo`` to ``hi - 1``; row ``c`` of ``sums`` gets
    their wall sums, damping dissipation and kinetic energies, and whether one of them moved far
    enough for the list to be rebuilt (:func:`dem.neighbours.moved_too_far`, tested here, where
    the particle is at hand, rather than in a pass of its own)."""
    for q in range(S_WALL_ENERGY + 1):
        sums[c, q] = 0.0
    damp = 0.0
    ke_t = 0.0
    ke_r = 0.0
    too_far = False
    values = law_tuple(law)
    for p in range(lo, hi):
        d, et, er = _move_particle(p, particles, verlet, wall_pos, values, damping, dt, growth, sums, c, do_energy)
        damp += d
        ke_t += et
        ke_r += er
        if not too_far:
            too_far = moved_too_far(p, particles.pos, particles.radius, verlet.pos_built, verlet.radius_built,
                                    half_skin)
    sums[c, S_DAMPING] = damp
    sums[c, S_KINETIC_T] = ke_t
    sums[c, S_KINETIC_R] = ke_r
    sums[c, S_TOO_FAR] = 1.0 if too_far else 0.0


@loop_jit
def _chunk_task(task, c, n_chunks, stepping, law, particles, verlet, walls, do_energy, sums):
    """Chunk ``c`` of ``n_chunks`` of ``task`` (:data:`PAIRS`, :data:`MOVE`, :data:`ENERGY`): its
    items split as :func:`dem.jit.chunk` does, its sums written to row c of ``sums``."""
    if task == MOVE:
        lo, hi = chunk(c, n_chunks, particles.pos.shape[0])
        _move_range(lo, hi, c, particles, verlet, walls.pos, law, stepping.damping, stepping.dt, stepping.growth,
                    0.5 * stepping.skin, do_energy, sums)
        return
    lo, hi = chunk(c, n_chunks, verlet.pair_i.shape[0])
    if task == PAIRS:
        _pair_range(lo, hi, c, particles, verlet, law, stepping.dt, sums)
    else:
        e_n, e_s, e_r, e_t = _energy_range(lo, hi, verlet.pair_i, verlet.pair_j, particles.radius, verlet.hist,
                                           verlet.out, law)
        sums[c, S_ELASTIC] = e_n
        sums[c, S_ELASTIC + 1] = e_s
        sums[c, S_ELASTIC + 2] = e_r
        sums[c, S_ELASTIC + 3] = e_t


def _each_chunk(task, stepping, law, particles, verlet, walls, do_energy, sums):
    """Run ``task`` over all its items (pairs or particles) in one chunk per row of ``sums`` (one
    per thread): row c gets chunk c's sums (columns ``S_*``), to be added up over the rows in row
    order by :func:`chunk_totals`.

    :data:`PAIRS`: the contact law of every candidate pair (``hist`` and ``out`` updated; slip,
    plastic and broken energies). :data:`MOVE`: every particle moved by :func:`_move_particle`
    (walls at ``walls.pos``; wall forces and stiffnesses, wall elastic energy, damping
    dissipation, with ``do_energy`` the kinetic energies, the rebuild flag). :data:`ENERGY`: the
    stored elastic energies of the particle-particle contacts."""
    n_chunks = sums.shape[0]
    for c in prange(n_chunks):
        _chunk_task(task, np.int64(c), n_chunks, stepping, law, particles, verlet, walls, do_energy, sums)


@jit
def chunk_totals(sums, totals):
    """``totals[q]`` = column q of the per-chunk ``sums`` added up over the chunks in chunk order."""
    for q in range(sums.shape[1]):
        total = 0.0
        for c in range(sums.shape[0]):
            total += sums[c, q]
        totals[q] = total


# The threaded loop is compiled for prange only: a serial run (dem.engine.advance with threaded
# False) sets one thread, hence one chunk, which is the plain loop of _pair_range or _move_range
# over all items. Below PARALLEL_MIN_PARTICLES a run is serial by default: starting a region on
# several threads costs more than it saves on a small sample, and far more when the cores are
# shared with other work.
each_chunk = pjit(_each_chunk)
PARALLEL_MIN_PARTICLES = 1000


@jit(inline="always")
def _pair_elastic_energy(k, pair_i, pair_j, radius, hist, out, law):
    """Stored elastic energy of pair k: normal, shear, rolling, twisting (J; zeros when apart)."""
    nx = hist[k, 0]
    ny = hist[k, 1]
    nz = hist[k, 2]
    if nx == 0.0 and ny == 0.0 and nz == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    ri = radius[pair_i[k]]
    rj = radius[pair_j[k]]
    kn = normal_stiffness(ri, rj, law[YOUNG])
    ks = law[ALPHA] * kn
    fs2 = hist[k, 3] ** 2 + hist[k, 4] ** 2 + hist[k, 5] ** 2
    fn = -(out[k, 0] * nx + out[k, 1] * ny + out[k, 2] * nz)
    e_r = 0.0
    e_t = 0.0
    if law[BETA_R] > 0.0 or law[BETA_T] > 0.0:
        total = law[ROLLING_FORM] == ROLLING_TOTAL
        er, et = moment_energies(hist, k, law[BETA_R] * ri * rj * ks, law[BETA_T] * ri * rj * ks, total)
        if law[BETA_R] > 0.0 or total:
            e_r = er
        if law[BETA_T] > 0.0:
            e_t = et
    return 0.5 * fn * fn / kn, 0.5 * fs2 / ks, e_r, e_t


@inner_jit
def _energy_range(lo, hi, pair_i, pair_j, radius, hist, out, law):
    """:func:`_pair_elastic_energy` summed over pairs ``lo`` to ``hi - 1`` (J)."""
    e_n = 0.0
    e_s = 0.0
    e_r = 0.0
    e_t = 0.0
    for k in range(lo, hi):
        a, b, c, d = _pair_elastic_energy(k, pair_i, pair_j, radius, hist, out, law)
        e_n += a
        e_s += b
        e_r += c
        e_t += d
    return e_n, e_s, e_r, e_t


@jit
def contact_elastic_energy(pair_i, pair_j, radius, hist, out, law, n_chunks):
    """Stored elastic energy of the particle-particle contacts: normal, shear, rolling, twisting
    (J), summed per chunk of pairs and then over the ``n_chunks`` chunks in chunk order (as
    :data:`ENERGY` of :func:`each_chunk` on that many threads)."""
    e_n = 0.0
    e_s = 0.0
    e_r = 0.0
    e_t = 0.0
    for c in range(n_chunks):
        lo, hi = chunk(np.int64(c), n_chunks, pair_i.shape[0])
        a, b, d, e = _energy_range(lo, hi, pair_i, pair_j, radius, hist, out, law)
        e_n += a
        e_s += b
        e_r += d
        e_t += e
    return e_n, e_s, e_r, e_t


@jit(inline="always")
def _areas(wall_pos):
    """Current areas (m²) of the walls normal to x, y, z, as a tuple."""
    lx = wall_pos[1] - wall_pos[0]
    ly = wall_pos[3] - wall_pos[2]
    lz = wall_pos[5] - wall_pos[4]
    return ly * lz, lx * lz, lx * ly


@jit
def wall_areas(wall_pos):
    """Current areas (m²) of the walls normal to x, y, z."""
    a_x, a_y, a_z = _areas(wall_pos)
    areas = np.empty(3)
    areas[0] = a_x
    areas[1] = a_y
    areas[2] = a_z
    return areas


@jit
def servo_wall_velocity(mode, table, coupling, wall_pos, wall_vel, wall_force, wall_stiffness, dt):
    """Set the six wall velocities (m/s, global axes) from the control of each axis.

    Stress mode: each wall moves outwards at ``gain·(σ_w − σ_target)·A/(k_w·Δt)`` (the PFC/Yade
    servo: the measured wall stiffness k_w = Σ k_n of its contacts turns the stress error into the
    displacement closing a fraction ``gain`` of it in one step), limited to ``vmax``; a wall
    without contacts approaches at ``vmax``. The target of axis a is
    ``target_a + Σ_b coupling[a, b]·σ̄_b`` with σ̄_b the mean stress of the two walls of axis b.
    """
    areas = _areas(wall_pos)
    mean = (0.5 * (wall_force[0] + wall_force[1]) / areas[0], 0.5 * (wall_force[2] + wall_force[3]) / areas[1],
            0.5 * (wall_force[4] + wall_force[5]) / areas[2])
    for a in range(3):
        if mode[a] == VELOCITY:
            continue
        if mode[a] == STRAIN_RATE:
            length = wall_pos[2 * a + 1] - wall_pos[2 * a]
            v_out = -0.5 * table[a, RATE] * length
            wall_vel[2 * a] = -v_out
            wall_vel[2 * a + 1] = v_out
            continue
        target = table[a, TARGET]
        for b in range(3):
            target += coupling[a, b] * mean[b]
        vmax = table[a, VMAX]
        for side in range(2):
            w = 2 * a + side
            kw = wall_stiffness[w]
            err = wall_force[w] / areas[a] - target
            if kw > 0.0:
                v_out = table[a, GAIN] * err * areas[a] / (kw * dt)
            else:
                v_out = -vmax if err < 0.0 else 0.0
            if v_out > vmax:
                v_out = vmax
            elif v_out < -vmax:
                v_out = -vmax
            wall_vel[w] = v_out if side == 1 else -v_out


@jit
def _rebuilt(particles, verlet, skin):
    """The Verlet list built anew at the current positions, history carried over."""
    n = particles.pos.shape[0]
    ptr = verlet.ptr
    if ptr.shape[0] != n + 1:
        ptr = np.zeros(n + 1, dtype=np.int64)
    ptr, pair_i, pair_j, hist, out = build_verlet(particles.pos, particles.radius, skin, ptr, verlet.pair_j,
                                                  verlet.hist)
    jptr, jlist = transposed_index(pair_j, n)
    for p in range(n):  # loops, not slice assignments: those compile NumPy's broadcasting checks
        for a in range(3):
            verlet.pos_built[p, a] = particles.pos[p, a]
        verlet.radius_built[p] = particles.radius[p]
    return VerletList(ptr, pair_i, pair_j, jptr, jlist, hist, out, verlet.pos_built, verlet.radius_built)


@jit
def _finite(x):
    """True when every entry of the 2-D array ``x`` is finite."""
    for p in range(x.shape[0]):
        for a in range(x.shape[1]):
            if not math.isfinite(x[p, a]):
                return False
    return True


@jit
def _wall_work(walls):
    """Work (J) the walls did on the particles over the last wall move (trapezoid rule)."""
    work = 0.0
    for w in range(6):
        sgn = 1.0 if w % 2 == 0 else -1.0
        work += sgn * 0.5 * (walls.prev[0, w] + walls.force[w]) * walls.prev[1, w]
    return work


@jit
def _book_energy(energy, dissipated, work, stored, do_energy):
    """Add this step's dissipation ``(slip, plastic, broken, damping)`` and wall work to the
    energy books; with ``do_energy`` also set the stored energies ``(kinetic_t, kinetic_r,
    normal particle-particle, normal walls, shear, rolling, twisting)``. The first step books
    nothing and takes the stored energy as the initial one."""
    if energy[E_STARTED] == 0.0:
        for q in range(D_FRICTION, W_WALLS + 1):
            energy[q] = 0.0
    else:
        energy[D_FRICTION] += dissipated[0]
        energy[D_PLASTIC_MOMENT] += dissipated[1]
        energy[D_BROKEN] += dissipated[2]
        energy[D_DAMPING] += dissipated[3]
        energy[W_WALLS] += work
    if do_energy:
        ke_t, ke_r, e_n, e_wall, e_s, e_r, e_t = stored
        energy[E_KINETIC_T] = ke_t
        energy[E_KINETIC_R] = ke_r
        energy[E_NORMAL] = e_n + e_wall
        energy[E_SHEAR] = e_s
        energy[E_ROLLING] = e_r
        energy[E_TWISTING] = e_t
        if energy[E_STARTED] == 0.0:
            energy[E_INITIAL] = ke_t + ke_r + e_n + e_wall + e_s + e_r + e_t
            energy[E_STARTED] = 1.0


@jit
def advance_kernel(n_steps, stepping, law, particles, walls, verlet, control, books):
    """Run ``n_steps`` time steps in one compiled call; returns the (possibly rebuilt)
    :class:`VerletList`. The groups are :class:`Stepping`, the law vector, :class:`Particles`,
    :class:`Walls`, :class:`VerletList`, :class:`Control` and :class:`Books`; the threaded
    loops split their work into ``stepping.n_chunks`` chunks, one per thread the caller set.
    See :func:`dem.engine.advance`."""
    n = particles.pos.shape[0]
    energy, counters = books
    energy_interval = stepping.energy_interval
    tracking = energy_interval > 0
    sums = np.zeros((stepping.n_chunks, S_SIZE))
    total = np.zeros(S_SIZE)
    # the tasks as plain int64: a literal would compile each_chunk once per task
    pairs, move, elastic = np.int64(PAIRS), np.int64(MOVE), np.int64(ENERGY)
    rebuild = verlet.ptr.shape[0] != n + 1 or needs_rebuild(particles.pos, particles.radius, verlet.pos_built,
                                                            verlet.radius_built, stepping.skin)
    for s in range(n_steps):
        if rebuild:
            if not _finite(particles.pos):
                counters[C_BLOWN_UP] = 1
                break
            verlet = _rebuilt(particles, verlet, stepping.skin)
            counters[C_REBUILDS] += 1
        step = counters[C_STEPS] + 1
        do_energy = tracking and (energy[E_STARTED] == 0.0 or step % energy_interval == 0 or s == n_steps - 1)
        each_chunk(pairs, stepping, law, particles, verlet, walls, do_energy, sums)
        each_chunk(move, stepping, law, particles, verlet, walls, do_energy, sums)
        if do_energy:
            each_chunk(elastic, stepping, law, particles, verlet, walls, do_energy, sums)
        chunk_totals(sums, total)
        rebuild = total[S_TOO_FAR] > 0.0
        for w in range(6):
            walls.force[w] = total[S_WALL_FORCE + w]
            walls.stiffness[w] = total[S_WALL_STIFFNESS + w]
        if tracking:
            _book_energy(energy, (total[S_SLIP], total[S_PLASTIC], total[S_BROKEN], total[S_DAMPING]),
                         _wall_work(walls), (total[S_KINETIC_T], total[S_KINETIC_R], total[S_ELASTIC],
                                             total[S_WALL_ENERGY], total[S_ELASTIC + 1], total[S_ELASTIC + 2],
                                             total[S_ELASTIC + 3]), do_energy)
        servo_wall_velocity(control.mode, control.table, control.coupling, walls.pos, walls.vel, walls.force,
                            walls.stiffness, stepping.dt)
        for w in range(6):
            walls.prev[0, w] = walls.force[w]
            walls.prev[1, w] = walls.vel[w] * stepping.dt
            walls.pos[w] += walls.vel[w] * stepping.dt
        counters[C_STEPS] = step
    return verlet
