"""One contact's force law: sphere-sphere and sphere-wall (DESIGN.md, "Contact law").

The scalar physics comes first, one small compiled function per part of the law, each tested
alone: :func:`normal_stiffness` and :func:`normal_force`, :func:`shear_force`,
:func:`rolling_moment`, :func:`twisting_moment`, the frame transport (:func:`frame_rotation`,
:func:`carry`) and the wall spring (:func:`wall_normal_force`). :func:`sphere_contact` composes
them for ONE candidate pair ``k = (i, j)`` from the current positions and the mid-step
velocities, reading and writing that pair's history row and force row; :mod:`dem.kernels` lifts
it over all candidate pairs in a ``prange`` loop. The tests call every piece alone (compiled and
as ``.py_func``) and the whole law on two spheres with prescribed kinematics.

Law, for the overlap δ = R_A + R_B − d and the unit normal n from A (= i) to B (= j):

.. math::

    F_n = k_n δ,\\quad k_n = \\frac{2 Y R_A R_B}{R_A + R_B},\\quad
    \\Delta F_s = -k_s\\,\\Delta u_s,\\quad k_s = α k_n,\\quad |F_s| \\le \\tan φ\\,F_n,

    \\Delta M_r = -k_r\\,\\Delta θ_r,\\quad k_r = β_r R_A R_B k_s,\\quad |M_r| \\le η_r \\bar R F_n,
    \\quad \\bar R = (R_A + R_B)/2,

    \\Delta M_t = -k_t\\,\\Delta θ_t,\\quad k_t = β_t R_A R_B k_s,\\quad |M_t| \\le η_t \\bar R F_n.

Before the increments, the stored shear force and rolling moment are carried into the current
contact frame by the exact minimal rotation that takes the previous normal onto the current one
(:math:`R v = c v + w\\times v + (w\\cdot v) w/(1+c)` with :math:`c = n_0\\cdot n`,
:math:`w = n_0\\times n`) followed by the twist of the pair about the normal, the mean spin
:math:`\\tfrac12(ω_A+ω_B)\\cdot\\bar n\\,Δt`. A rigid rotation of the pair therefore rotates the
history with it (objectivity), and the plastic caps act on the true stored values.

The rolling and twisting laws have two forms (``law[ROLLING_FORM]``). *Incremental* (above, and
Yade's ``useIncrementalForm = True``): the moments are integrated from the relative angular
velocity and carried with the contact frame, so that the caps η_r, η_t can act. *Total* (the
seed paper's Eq. 4, M = k_r·θ_r, and Yade's default ``useIncrementalForm = False``): the
contact stores the relative rotation of the two spheres since it formed, the unit quaternion
q = R_A·R_Bᵀ (Yade's ``ScGeom6D``: ori₁·ori₁₀* · ori₂₀·ori₂*), updated every step by the
rotations exp(ω Δt) of each sphere (:func:`relative_rotation`); with θ = angle·axis of q
(:func:`relative_rotation_vector`), θ_t = θ·n and θ_r = θ − θ_t n,

.. math:: M_r = -k_r\\,θ_r,\\qquad M_t = -k_t\\,θ_t \\qquad (\\text{on A; elastic, no cap}).

A rotation of both spheres together leaves q unchanged, so the total form is objective too. As
in the incremental form, the first step of a contact already counts that step's rotation.

History row (``hist[k]``, 10 floats): previous unit normal (3; all zero = no contact at the
previous step), shear force on i (3, N), then, incremental form, rolling moment on i (3, N·m)
and twisting moment on i along n (1, N·m); total form, the relative rotation quaternion
(x, y, z, w) of i with respect to j (4, -). Force row (``out[k]``, 9 floats): force on i (3, N;
the force on j is its opposite), torque on i (3, N·m), torque on j (3, N·m).

Walls are rigid and frictionless, so a sphere-wall contact is a normal spring k_n = Y_w·R with
no history (:func:`wall_normal_force`; :func:`wall_spring_forces` and
:func:`wall_spring_energy` are the same spring over arrays, for the measurements).

References: Cundall & Strack (1979); Iwashita & Oda (1998); Yade's
``ScGeom::rotate``, ``ScGeom6D::precomputeRotations`` and
``Law2_ScGeom6D_CohFrictPhys_CohesionMoment`` (both forms).
"""
from __future__ import annotations

import math

import numpy as np

from .jit import FMA, jit
from .params import ContactLaw

# Positions in the law vector (a float64 array, so that kernels take plain arrays).
YOUNG = 0  #: Pa, contact modulus Y
ALPHA = 1  #: -, k_s/k_n
MU = 2  #: -, tan φ
BETA_R = 3  #: -, rolling stiffness coefficient (0 = no rolling resistance)
ETA_R = 4  #: -, plastic rolling coefficient (< 0 = elastic, no cap)
BETA_T = 5  #: -, twisting stiffness coefficient (0 = no twisting resistance)
ETA_T = 6  #: -, plastic twisting coefficient (< 0 = elastic, no cap)
WALL_YOUNG = 7  #: Pa, wall-sphere modulus Y_w (k_n = Y_w R)
DENSITY = 8  #: kg/m³
ROLLING_FORM = 9  #: 0 = incremental rolling and twisting laws, :data:`ROLLING_TOTAL` = total
LAW_SIZE = 10
ROLLING_TOTAL = 1.0  #: value of ``law[ROLLING_FORM]`` for the total form
ROLLING_FORMS = {"incremental": 0.0, "total": ROLLING_TOTAL}

HIST_SIZE = 10
OUT_SIZE = 9


def law_vector(law: ContactLaw, *, friction_deg: float | None = None) -> np.ndarray:
    """The float64 law vector the kernels read, from a :class:`~dem.params.ContactLaw`.

    ``friction_deg`` overrides the friction angle (e.g. the reduced compaction friction).
    """
    phi = law.friction_deg if friction_deg is None else float(friction_deg)
    v = np.zeros(LAW_SIZE)
    v[YOUNG] = law.young
    v[ALPHA] = law.stiffness_ratio
    v[MU] = math.tan(math.radians(phi))
    v[BETA_R] = law.rolling_beta
    v[ETA_R] = -1.0 if law.rolling_eta is None else law.rolling_eta
    v[BETA_T] = law.twisting_beta
    v[ETA_T] = -1.0 if law.twisting_eta is None else law.twisting_eta
    v[WALL_YOUNG] = law.young if law.wall_young is None else law.wall_young
    v[DENSITY] = law.density
    v[ROLLING_FORM] = ROLLING_FORMS[law.rolling_form]
    return v


@jit(inline="always")
def law_tuple(law):
    """The law vector as a tuple, for a loop over pairs: its entries are then values held in
    registers, not loads from an array that every store to another array might have changed."""
    return (law[0], law[1], law[2], law[3], law[4], law[5], law[6], law[7], law[8], law[9])


assert LAW_SIZE == 10, "law_tuple lists every entry of the law vector"


# ---------------------------------------------------------------------------------------------
# the scalar law


@jit(fastmath=FMA)
def normal_stiffness(ri, rj, young):
    """k_n = 2·Y·R_A·R_B/(R_A + R_B) (N/m) of a sphere pair."""
    return 2.0 * young * ri * rj / (ri + rj)


@jit(fastmath=FMA)
def normal_force(kn, overlap):
    """F_n = k_n·δ (N, compressive, for δ ≥ 0)."""
    return kn * overlap


@jit(fastmath=FMA)
def frame_rotation(n0x, n0y, n0z, nx, ny, nz, wsx, wsy, wsz, dt):
    """The rotation that carries a tangential vector of the previous contact frame into the
    current one: minimal rotation n0 → n, then the twist of the pair about the mean normal by
    the mean spin ``ws``·n̄·Δt, ``ws`` = ω_A + ω_B.

    Returns ``(c, wx, wy, wz, inv1c, tc, ts)`` for :func:`carry`: c = n0·n, w = n0 × n,
    1/(1 + c), and cos, sin of the twist (exact for the rotation 2·atan(φ/2), error φ³/12)."""
    c = n0x * nx + n0y * ny + n0z * nz
    wx = n0y * nz - n0z * ny
    wy = n0z * nx - n0x * nz
    wz = n0x * ny - n0y * nx
    inv1c = 1.0 / (1.0 + c)
    phi = 0.5 * dt * (wsx * (n0x + nx) + wsy * (n0y + ny) + wsz * (n0z + nz)) * 0.5
    h = 0.5 * phi
    t = 1.0 / (1.0 + h * h)
    return c, wx, wy, wz, inv1c, (1.0 - h * h) * t, 2.0 * h * t


@jit(fastmath=FMA)
def carry(ax, ay, az, c, wx, wy, wz, inv1c, nx, ny, nz, tc, ts):
    """Minimal rotation (n0 -> n) of the tangential vector a, then twist (cos tc, sin ts) about n."""
    wa = wx * ax + wy * ay + wz * az
    bx = c * ax + (wy * az - wz * ay) + wa * wx * inv1c
    by = c * ay + (wz * ax - wx * az) + wa * wy * inv1c
    bz = c * az + (wx * ay - wy * ax) + wa * wz * inv1c
    # drop the round-off normal part, then twist about n
    bn = bx * nx + by * ny + bz * nz
    bx -= bn * nx
    by -= bn * ny
    bz -= bn * nz
    cx = ny * bz - nz * by
    cy = nz * bx - nx * bz
    cz = nx * by - ny * bx
    return tc * bx + ts * cx, tc * by + ts * cy, tc * bz + ts * cz


@jit(fastmath=FMA)
def cap_vector(x, y, z, cap, k):
    """The trial value (x, y, z) of a spring of stiffness k scaled back onto |·| ≤ ``cap`` along
    itself (radial return); returns it and the energy the return dissipates, (|trial| − cap)·cap/k."""
    v2 = x * x + y * y + z * z
    if v2 > cap * cap:
        scale = cap / math.sqrt(v2)
        return x * scale, y * scale, z * scale, (1.0 - scale) * scale * v2 / k
    return x, y, z, 0.0


@jit(fastmath=FMA)
def shear_force(fsx, fsy, fsz, vx, vy, vz, ks, mu, fn, dt):
    """Incremental shear force with the Coulomb cap: F_s − k_s·v_t·Δt, limited to tan φ·F_n.

    ``fs`` is the stored force carried into the current frame, ``v`` the tangential velocity of
    i relative to j at the contact point. Returns the new force (3, N) and the energy the slip
    dissipated in this step (J, (F_trial − F)·F/k_s)."""
    fsx -= ks * vx * dt
    fsy -= ks * vy * dt
    fsz -= ks * vz * dt
    return cap_vector(fsx, fsy, fsz, mu * fn, ks)


@jit(fastmath=FMA)
def rolling_moment(mrx, mry, mrz, ox, oy, oz, kr, eta, r_bar, fn, dt):
    """Incremental rolling moment on i: M_r − k_r·ω_t·Δt, limited to η_r·R̄·F_n when η_r ≥ 0.

    ``m`` is the stored moment carried into the current frame, ``o`` the tangential part of
    ω_i − ω_j. Returns the new moment (3, N·m) and the energy the cap dissipated (J)."""
    mrx -= kr * ox * dt
    mry -= kr * oy * dt
    mrz -= kr * oz * dt
    if eta >= 0.0:
        return cap_vector(mrx, mry, mrz, eta * r_bar * fn, kr)
    return mrx, mry, mrz, 0.0


@jit(fastmath=FMA)
def twisting_moment(mt, on, kt, eta, r_bar, fn, dt):
    """Incremental twisting moment on i along n: M_t − k_t·(ω_i − ω_j)·n·Δt, limited to
    η_t·R̄·F_n when η_t ≥ 0. Returns the new moment (N·m) and the energy the cap dissipated (J)."""
    mt = mt - kt * on * dt
    plastic = 0.0
    if eta >= 0.0:
        mcap = eta * r_bar * fn
        if abs(mt) > mcap:
            mp = mcap if mt > 0.0 else -mcap
            plastic = (mt - mp) * mp / kt
            mt = mp
    return mt, plastic


@jit(inline="always")
def _rotation_quaternion(wx, wy, wz, dt):
    """Unit quaternion (x, y, z, w) of the rotation exp(ω·Δt) (angle |ω|·Δt about ω)."""
    w2 = wx * wx + wy * wy + wz * wz
    if w2 == 0.0:
        return 0.0, 0.0, 0.0, 1.0
    w = math.sqrt(w2)
    s = math.sin(0.5 * w * dt) / w
    return wx * s, wy * s, wz * s, math.cos(0.5 * w * dt)


@jit(inline="always")
def _quaternion_product(ax, ay, az, aw, bx, by, bz, bw):
    """Hamilton product a·b of quaternions (x, y, z, w): the rotation b, then a."""
    return (aw * bx + bw * ax + ay * bz - az * by,
            aw * by + bw * ay + az * bx - ax * bz,
            aw * bz + bw * az + ax * by - ay * bx,
            aw * bw - ax * bx - ay * by - az * bz)


@jit(inline="always")
def relative_rotation(qx, qy, qz, qw, wix, wiy, wiz, wjx, wjy, wjz, dt):
    """The relative rotation q = R_i·R_jᵀ after one step in which sphere i turned by ω_i·Δt and
    sphere j by ω_j·Δt: exp(ω_i Δt)·q·exp(ω_j Δt)ᵀ, renormalised. Quaternions (x, y, z, w)."""
    ax, ay, az, aw = _rotation_quaternion(wix, wiy, wiz, dt)
    bx, by, bz, bw = _rotation_quaternion(wjx, wjy, wjz, dt)
    cx, cy, cz, cw = _quaternion_product(ax, ay, az, aw, qx, qy, qz, qw)
    qx, qy, qz, qw = _quaternion_product(cx, cy, cz, cw, -bx, -by, -bz, bw)
    norm = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    return qx * norm, qy * norm, qz * norm, qw * norm


@jit(inline="always")
def relative_rotation_vector(qx, qy, qz, qw):
    """θ = angle·axis (3, rad, angle in [0, π]) of the unit quaternion (x, y, z, w)."""
    if qw < 0.0:  # q and −q are the same rotation; take the one with the smaller angle
        qx, qy, qz, qw = -qx, -qy, -qz, -qw
    s = math.sqrt(qx * qx + qy * qy + qz * qz)
    f = 2.0 * math.atan2(s, qw) / s if s > 0.0 else 2.0
    return qx * f, qy * f, qz * f


@jit(inline="always")
def total_moments(qx, qy, qz, qw, nx, ny, nz, kr, kt):
    """Total form: rolling moment on i −k_r·θ_r (3, N·m), twisting moment on i along n −k_t·θ_t
    (N·m), and their elastic energy ½k_r|θ_r|² + ½k_t θ_t² (J), from the relative rotation q."""
    tx, ty, tz = relative_rotation_vector(qx, qy, qz, qw)
    twist = tx * nx + ty * ny + tz * nz
    bx = tx - twist * nx
    by = ty - twist * ny
    bz = tz - twist * nz
    energy = 0.5 * kr * (bx * bx + by * by + bz * bz) + 0.5 * kt * twist * twist
    return -kr * bx, -kr * by, -kr * bz, -kt * twist, energy


@jit(inline="always")
def moment_energies(hist, k, kr, kt, total):
    """Elastic rolling and twisting energy (J) stored in history row k, in either form (the total
    form books both in the rolling term: its θ is one rotation)."""
    if total:
        return total_moments(hist[k, 6], hist[k, 7], hist[k, 8], hist[k, 9], hist[k, 0], hist[k, 1], hist[k, 2],
                             kr, kt)[4], 0.0
    e_r = 0.0
    e_t = 0.0
    if kr > 0.0:
        e_r = 0.5 * (hist[k, 6] ** 2 + hist[k, 7] ** 2 + hist[k, 8] ** 2) / kr
    if kt > 0.0:
        e_t = 0.5 * hist[k, 9] ** 2 / kt
    return e_r, e_t


@jit(inline="always")
def _contact_opened(k, hist, out, ks, kr, kt, total):
    """Clear the rows of pair k, which stopped touching; return the elastic shear, rolling and
    twisting energy (J) the opening released (0 if it was not in contact)."""
    if hist[k, 0] == 0.0 and hist[k, 1] == 0.0 and hist[k, 2] == 0.0:
        return 0.0
    fs2 = hist[k, 3] ** 2 + hist[k, 4] ** 2 + hist[k, 5] ** 2
    broken = 0.5 * fs2 / ks
    if kr > 0.0 or kt > 0.0:
        e_r, e_t = moment_energies(hist, k, kr, kt, total)
        if kr > 0.0 or total:
            broken += e_r
        if kt > 0.0:
            broken += e_t
    for q in range(HIST_SIZE):
        hist[k, q] = 0.0
    for q in range(OUT_SIZE):
        out[k, q] = 0.0
    return broken


# ---------------------------------------------------------------------------------------------
# one pair: the seams of sphere_contact

#: the frame transport of a contact that starts this step (no stored history to carry)
_NEW_FRAME = (1.0, 0.0, 0.0, 0.0, 0.5, 1.0, 0.0)


@jit(inline="always")
def _in_contact(hist, k):
    """True when pair k touched at the previous step (its stored normal is set)."""
    return hist[k, 0] != 0.0 or hist[k, 1] != 0.0 or hist[k, 2] != 0.0


@jit(fastmath=FMA)
def _tangential_velocity(vi, vj, sx, sy, sz, nx, ny, nz):
    """Velocity (m/s) of i relative to j at the contact point, tangential part: v_i − v_j + s × n
    with ``s`` = a_i ω_i + a_j ω_j (a the lever arms), minus its component along n."""
    vx = vi[0] - vj[0] + (sy * nz - sz * ny)
    vy = vi[1] - vj[1] + (sz * nx - sx * nz)
    vz = vi[2] - vj[2] + (sx * ny - sy * nx)
    vn = vx * nx + vy * ny + vz * nz
    return vx - vn * nx, vy - vn * ny, vz - vn * nz


@jit(fastmath=FMA)
def _shear_torques(ai, aj, nx, ny, nz, fsx, fsy, fsz):
    """Torques of the contact force −F_n n + F_s on i and on j about their centres: a n × F_s."""
    cx = ny * fsz - nz * fsy
    cy = nz * fsx - nx * fsz
    cz = nx * fsy - ny * fsx
    return ai * cx, ai * cy, ai * cz, aj * cx, aj * cy, aj * cz


@jit(inline="always")
def _incremental_moments(k, was, hist, frame, nx, ny, nz, wi, wj, kr, kt, law, r_bar, fn, dt, t):
    """Incremental rolling and twisting: the stored moments carried into the current frame, then
    :func:`rolling_moment` and :func:`twisting_moment`, added to the torques ``t`` (on i, on j).
    Returns the torques, the history slots 6..9 (M_r on i, M_t along n) and the cap dissipation."""
    tix, tiy, tiz, tjx, tjy, tjz = t
    c, wx, wy, wz, inv1c, tc, ts = frame
    ox = wi[0] - wj[0]
    oy = wi[1] - wj[1]
    oz = wi[2] - wj[2]
    on = ox * nx + oy * ny + oz * nz
    plastic = 0.0
    mrx = 0.0
    mry = 0.0
    mrz = 0.0
    mt = 0.0
    if kr > 0.0:
        if was:
            mrx, mry, mrz = carry(hist[k, 6], hist[k, 7], hist[k, 8], c, wx, wy, wz, inv1c, nx, ny, nz, tc, ts)
        mrx, mry, mrz, p = rolling_moment(mrx, mry, mrz, ox - on * nx, oy - on * ny, oz - on * nz, kr, law[ETA_R],
                                          r_bar, fn, dt)
        plastic += p
        tix += mrx
        tiy += mry
        tiz += mrz
        tjx -= mrx
        tjy -= mry
        tjz -= mrz
    if kt > 0.0:
        mt, p = twisting_moment(hist[k, 9] if was else 0.0, on, kt, law[ETA_T], r_bar, fn, dt)
        plastic += p
        tix += mt * nx
        tiy += mt * ny
        tiz += mt * nz
        tjx -= mt * nx
        tjy -= mt * ny
        tjz -= mt * nz
    return (tix, tiy, tiz, tjx, tjy, tjz), (mrx, mry, mrz, mt), plastic


@jit(inline="always")
def _total_form_moments(k, was, hist, nx, ny, nz, wi, wj, kr, kt, dt, t):
    """Total form: the relative rotation advanced by this step's spins, the moments
    :func:`total_moments` of it, added to the torques ``t`` (on i, on j). Returns the torques and
    the history slots 6..9 (the relative rotation quaternion)."""
    tix, tiy, tiz, tjx, tjy, tjz = t
    qx, qy, qz, qw = (hist[k, 6], hist[k, 7], hist[k, 8], hist[k, 9]) if was else (0.0, 0.0, 0.0, 1.0)
    q = relative_rotation(qx, qy, qz, qw, wi[0], wi[1], wi[2], wj[0], wj[1], wj[2], dt)
    mrx, mry, mrz, mt, _ = total_moments(q[0], q[1], q[2], q[3], nx, ny, nz, kr, kt)
    tix += mrx + mt * nx
    tiy += mry + mt * ny
    tiz += mrz + mt * nz
    tjx -= mrx + mt * nx
    tjy -= mry + mt * ny
    tjz -= mrz + mt * nz
    return (tix, tiy, tiz, tjx, tjy, tjz), q


@jit(inline="always")
def _store(k, hist, out, nx, ny, nz, fs, h, fn, t):
    """Write pair k's history (normal, shear force, slots 6..9 ``h``) and force row (force on i,
    torques ``t`` on i and on j)."""
    hist[k, 0] = nx
    hist[k, 1] = ny
    hist[k, 2] = nz
    hist[k, 3] = fs[0]
    hist[k, 4] = fs[1]
    hist[k, 5] = fs[2]
    for q in range(4):
        hist[k, 6 + q] = h[q]
    out[k, 0] = fs[0] - fn * nx
    out[k, 1] = fs[1] - fn * ny
    out[k, 2] = fs[2] - fn * nz
    for q in range(6):
        out[k, 3 + q] = t[q]


@jit(inline="always")
def sphere_contact(k, i, j, pos, vel, angvel, radius, hist, out, law, dt):
    """Update candidate pair ``k = (i, j)``: history ``hist[k]`` and forces ``out[k]``.

    Parameters
    ----------
    k, i, j : int
        Pair index and the two particle indices (any order; n points from i to j).
    pos, vel, angvel : (N, 3) float64
        Positions (m) at the current step, velocities (m/s) and angular velocities (rad/s) at the
        previous half step (the ones that moved the particles here).
    radius : (N,) float64, m
    hist : (M, 10) float64, updated in place (see the module docstring).
    out : (M, 9) float64, overwritten (see the module docstring).
    law : (LAW_SIZE,) float64, from :func:`law_vector` (or its :func:`law_tuple`).
    dt : float, s

    Returns
    -------
    slip, plastic_moment, broken : float, J
        Energy dissipated by Coulomb sliding, by the rolling/twisting caps, and the elastic
        shear/rolling/twisting energy lost because the contact opened, in this step.
    """
    ri = radius[i]
    rj = radius[j]
    dx = pos[j, 0] - pos[i, 0]
    dy = pos[j, 1] - pos[i, 1]
    dz = pos[j, 2] - pos[i, 2]
    d2 = dx * dx + dy * dy + dz * dz
    rs = ri + rj
    was = _in_contact(hist, k)
    if d2 >= rs * rs and not was:
        return 0.0, 0.0, 0.0  # apart, as at the previous step: nothing stored, nothing to do
    kn = normal_stiffness(ri, rj, law[YOUNG])
    ks = law[ALPHA] * kn
    kr = law[BETA_R] * ri * rj * ks if law[BETA_R] > 0.0 else 0.0
    kt = law[BETA_T] * ri * rj * ks if law[BETA_T] > 0.0 else 0.0
    total = law[ROLLING_FORM] == ROLLING_TOTAL
    if d2 >= rs * rs:
        return 0.0, 0.0, _contact_opened(k, hist, out, ks, kr, kt, total)

    d = math.sqrt(d2)
    inv_d = 1.0 / d
    nx = dx * inv_d
    ny = dy * inv_d
    nz = dz * inv_d
    overlap = rs - d
    fn = normal_force(kn, overlap)
    ai = ri - 0.5 * overlap  # lever arms to the contact point
    aj = rj - 0.5 * overlap
    wi = (angvel[i, 0], angvel[i, 1], angvel[i, 2])
    wj = (angvel[j, 0], angvel[j, 1], angvel[j, 2])
    vx, vy, vz = _tangential_velocity((vel[i, 0], vel[i, 1], vel[i, 2]), (vel[j, 0], vel[j, 1], vel[j, 2]),
                                      ai * wi[0] + aj * wj[0], ai * wi[1] + aj * wj[1], ai * wi[2] + aj * wj[2],
                                      nx, ny, nz)

    frame = _NEW_FRAME
    fsx, fsy, fsz = 0.0, 0.0, 0.0
    if was:
        frame = frame_rotation(hist[k, 0], hist[k, 1], hist[k, 2], nx, ny, nz, wi[0] + wj[0], wi[1] + wj[1],
                               wi[2] + wj[2], dt)
        c, wx, wy, wz, inv1c, tc, ts = frame
        fsx, fsy, fsz = carry(hist[k, 3], hist[k, 4], hist[k, 5], c, wx, wy, wz, inv1c, nx, ny, nz, tc, ts)
    fsx, fsy, fsz, slip = shear_force(fsx, fsy, fsz, vx, vy, vz, ks, law[MU], fn, dt)
    torques = _shear_torques(ai, aj, nx, ny, nz, fsx, fsy, fsz)

    plastic = 0.0
    moments = (0.0, 0.0, 0.0, 0.0)  # history slots 6..9: the moments (incremental) or the rotation (total)
    if total and (kr > 0.0 or kt > 0.0):
        torques, moments = _total_form_moments(k, was, hist, nx, ny, nz, wi, wj, kr, kt, dt, torques)
    elif kr > 0.0 or kt > 0.0:
        torques, moments, plastic = _incremental_moments(k, was, hist, frame, nx, ny, nz, wi, wj, kr, kt, law,
                                                         0.5 * rs, fn, dt, torques)
    _store(k, hist, out, nx, ny, nz, (fsx, fsy, fsz), moments, fn, torques)
    return slip, plastic, 0.0


@jit
def pair_stiffness(ri, rj, law):
    """(k_n, k_s, k_r, k_t) of a sphere pair, in N/m and N·m/rad."""
    kn = normal_stiffness(ri, rj, law[YOUNG])
    ks = law[ALPHA] * kn
    return kn, ks, law[BETA_R] * ri * rj * ks, law[BETA_T] * ri * rj * ks


# ---------------------------------------------------------------------------------------------
# the wall spring


@jit(fastmath=FMA)
def wall_stiffness(r, wall_young):
    """k_n = Y_w·R (N/m) of a sphere of radius ``r`` against a wall."""
    return wall_young * r


@jit(fastmath=FMA)
def wall_normal_force(gap, r, wall_young):
    """Normal force (N, ≥ 0) and stiffness (N/m) of a sphere of radius ``r`` whose centre is at
    distance ``gap`` from a wall (k_n = Y_w·r; no tension)."""
    overlap = r - gap
    if overlap <= 0.0:
        return 0.0, 0.0
    kn = wall_stiffness(r, wall_young)
    return kn * overlap, kn


def wall_spring_forces(overlaps: np.ndarray, radius: np.ndarray, wall_young: float) -> np.ndarray:
    """(N, W) N, the wall spring of :func:`wall_normal_force` over arrays: ``overlaps`` (N, W) m
    of each sphere with each wall (0 when apart), ``radius`` (N,) m."""
    return overlaps * wall_young * radius[:, None]


def wall_spring_energy(overlaps: np.ndarray, radius: np.ndarray, wall_young: float) -> float:
    """J, elastic energy ½·Y_w·R·δ² of the wall springs (``overlaps`` (N, W) m, ``radius`` (N,) m)."""
    return float(0.5 * wall_young * (radius[:, None] * overlaps ** 2).sum())
