"""The time-step loop (dem.engine, dem.kernels): analytical collisions, energy, force balance,
oracles (un-jitted kernels), threads, wall control, time step, bad input."""
import math

import numpy as np
import pytest

from dem import kernels
from dem.contact import law_vector, pair_stiffness
from dem.engine import (EngineError, WallControl, advance, critical_timestep, make_state, permute_particles,
                        reorder_for_locality)
from dem.jit import set_threads
from dem.measure import energies, wall_stresses
from dem.params import ContactLaw, SampleSettings, SizeDistribution
from dem.sample import build_sample

CHENDE = ContactLaw(young=800e6, stiffness_ratio=0.1, friction_deg=22.0, rolling_beta=0.6, density=2650.0)
BIG_BOX = [-1.0, 1.0, -1.0, 1.0, -1.0, 1.0]


@pytest.fixture(scope="module")
def sample():
    """A consolidated 250-sphere Chende sample at 300 kPa (about a second to build)."""
    state, _ = build_sample(CHENDE, SizeDistribution(r_min=0.8e-3, r_max=1.2e-3),
                            SampleSettings(n_particles=250, p0=300e3, seed=3), chunk=250)
    return state


def head_on(damping, r=(1.0e-3, 0.7e-3), v0=0.05, steps_per_contact=2000):
    law = law_vector(ContactLaw(young=800e6, friction_deg=22.0, rolling_beta=0.6, density=2650.0))
    pos = np.array([[-r[0] - 1e-5, 0, 0], [r[1] + 1e-5, 0, 0]])
    state = make_state(pos, np.array(r), BIG_BOX, law, damping=damping, dt=1.0,
                       vel=[[v0, 0, 0], [-v0, 0, 0]])
    m = state.mass
    m_star = m[0] * m[1] / (m[0] + m[1])
    kn = pair_stiffness(r[0], r[1], law)[0]
    duration = math.pi * math.sqrt(m_star / kn)
    state.dt = duration / steps_per_contact
    gap = 2 * v0 * 300 * state.dt  # contact starts after about 300 steps
    state.pos[0, 0] = -r[0] - gap / 2
    state.pos[1, 0] = r[1] + gap / 2
    return state, duration


def test_head_on_collision_duration_and_restitution():
    state, duration = head_on(damping=0.0)
    v_rel0 = state.vel[0, 0] - state.vel[1, 0]
    momentum0 = (state.mass * state.vel[:, 0]).sum()
    overlaps, times = [], []
    for _ in range(3 * 2000 + 1000):
        gap = state.pos[1, 0] - state.pos[0, 0] - state.radius.sum()
        overlaps.append(-gap)
        times.append(state.time)
        advance(state, 1)
    ov, t = np.array(overlaps), np.array(times)
    inside = np.nonzero(ov > 0)[0]
    a, b = inside[0], inside[-1]
    # linear interpolation of the zero crossings of the overlap
    t_in = t[a - 1] + (t[a] - t[a - 1]) * (-ov[a - 1]) / (ov[a] - ov[a - 1])
    t_out = t[b] + (t[b + 1] - t[b]) * ov[b] / (ov[b] - ov[b + 1])
    assert (t_out - t_in) == pytest.approx(duration, rel=5e-3)
    assert (t_out - t_in) == pytest.approx(duration, rel=1e-3)  # in fact much better than required
    v_rel1 = state.vel[0, 0] - state.vel[1, 0]
    assert -v_rel1 / v_rel0 == pytest.approx(1.0, rel=5e-3)
    # momentum conserved, no spin from a head-on impact
    assert (state.mass * state.vel[:, 0]).sum() == pytest.approx(momentum0, rel=1e-12)
    assert np.all(state.angvel == 0.0)


def test_damped_collision_energy_strictly_decreases():
    state, _ = head_on(damping=0.2)
    e_prev, in_contact_steps = None, 0
    for _ in range(2500):
        advance(state, 1, energy_interval=1)
        e = energies(state)
        total = e["stored"]
        if e_prev is not None and state.wall_force.sum() == 0 and np.any(state.hist[:, 0] != 0):
            assert total < e_prev
            in_contact_steps += 1
        e_prev = total
    assert in_contact_steps > 1000
    e = energies(state)
    assert e["stored"] < 0.9 * e["initial_energy"]  # the bounce lost energy...
    assert abs(e["balance_error"]) < 1e-3 * e["initial_energy"]  # ...and it all went into damping


def lattice_gas(n_side=6, seed=0, speed=0.2):
    law = law_vector(ContactLaw(young=800e6, friction_deg=0.0, rolling_beta=0.0, density=2650.0))
    rng = np.random.default_rng(seed)
    g = (np.arange(n_side) + 0.5) * 2.6e-3
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    radius = rng.uniform(0.8e-3, 1.2e-3, len(pos))
    vel = rng.normal(scale=speed, size=pos.shape)
    L = n_side * 2.6e-3
    return make_state(pos, radius, [0, L, 0, L, 0, L], law, damping=0.0, vel=vel, angvel=rng.normal(size=pos.shape))


def test_frictionless_undamped_gas_conserves_energy():
    state = lattice_gas()
    spin0 = state.angvel.copy()
    rotational0 = 0.5 * (state.inertia * (spin0 ** 2).sum(axis=1)).sum()
    touched_walls = np.zeros(6, dtype=bool)
    pair_contacts = 0
    for _ in range(100):
        advance(state, 100, energy_interval=100)
        touched_walls |= state.wall_force > 0
        pair_contacts += int(np.any(state.hist[:, :3] != 0.0, axis=1).sum())
    e = energies(state)
    assert e["dissipated"] == pytest.approx(0.0, abs=1e-12 * e["initial_energy"])
    assert abs(e["stored"] - e["initial_energy"]) < 5e-3 * e["initial_energy"]
    # a frictionless sphere without rolling resistance feels no torque: every spin is kept exactly
    np.testing.assert_array_equal(state.angvel, spin0)
    assert e["kinetic_rotational"] == pytest.approx(rotational0, rel=1e-12)
    # and it really was a colliding gas, every wall included
    assert state.rebuilds > 10 and pair_contacts > 0 and touched_walls.all()


def test_energy_balance_with_friction_and_damping_closes(sample):
    state = sample.copy()
    p0 = 300e3
    control = WallControl(mode=("stress", "stress", "strain_rate"), target_stress=(p0, p0, 0.0),
                          strain_rate=(0.0, 0.0, 20.0), max_velocity=(0.05, 0.05, 1.0))
    advance(state, 4000, control, energy_interval=50)
    e = energies(state)
    assert e["wall_work"] > 0
    assert e["dissipated_friction"] > 0.01 * e["wall_work"]  # the test means something
    assert e["dissipated_damping"] > 0
    assert abs(e["balance_error"]) < 0.01 * e["wall_work"]


def test_newton_third_law_with_walls(sample):
    state = sample.copy()
    advance(state, 50, WallControl(strain_rate=(0.0, 0.0, 10.0)))
    wall_vectors = np.zeros(3)
    for a in range(3):
        wall_vectors[a] = -state.wall_force[2 * a] + state.wall_force[2 * a + 1]
    total = state.force.sum(axis=0) + wall_vectors
    scale = np.abs(state.out[:, :3]).sum() + state.wall_force.sum()
    assert np.abs(total).max() < 1e-13 * scale
    # angular momentum: pair torques balance the moments of the pair forces exactly (forces
    # evaluated again at the current positions, where the normals are)
    refresh(state)
    i, j = state.pair_i, state.pair_j
    f = state.out[:, :3]
    moment = np.cross(state.pos[i], f) - np.cross(state.pos[j], f) + state.out[:, 3:6] + state.out[:, 6:9]
    assert np.abs(moment.sum(axis=0)).max() < 1e-12 * scale * state.radius.max()


def test_one_step_equals_unjitted_kernels(sample):
    fast = sample.copy()
    slow = sample.copy()
    fast.vel[:] = np.random.default_rng(1).normal(scale=1e-3, size=fast.vel.shape)
    fast.angvel[:] = np.random.default_rng(2).normal(scale=1.0, size=fast.vel.shape)
    slow.vel[:] = fast.vel
    slow.angvel[:] = fast.angvel
    for s, each_chunk in ((fast, kernels.each_chunk), (slow, kernels.each_chunk.py_func)):
        sums = np.zeros((1, kernels.S_SIZE))
        args = (s.stepping(), s.law, s.particles(), s.verlet(), s.walls(), True, sums)
        each_chunk(kernels.PAIRS, *args)
        each_chunk(kernels.MOVE, *args)
        each_chunk(kernels.ENERGY, *args)
        s.energy[:3] = sums[0, kernels.S_SLIP:kernels.S_BROKEN + 1]
        s.energy[3:8] = sums[0, kernels.S_WALL_ENERGY:kernels.S_TOO_FAR + 1]
        s.energy[8:12] = sums[0, kernels.S_ELASTIC:kernels.S_ELASTIC + 4]
        s.wall_force[:] = sums[0, kernels.S_WALL_FORCE:kernels.S_WALL_FORCE + 6]
        s.wall_stiffness[:] = sums[0, kernels.S_WALL_STIFFNESS:kernels.S_WALL_STIFFNESS + 6]
    for name in ("pos", "vel", "angvel", "hist", "out", "force", "torque", "wall_force", "wall_stiffness"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=1e-12, atol=1e-300, err_msg=name)
    np.testing.assert_allclose(fast.energy, slow.energy, rtol=1e-10, atol=1e-300)


def test_compiled_loop_equals_python_loop_over_compiled_kernels(sample):
    fast = sample.copy()
    slow = sample.copy()
    control = WallControl(mode=("stress", "strain_rate", "stress"), target_stress=(3.1e5, 0, 2.9e5),
                          strain_rate=(0, 5.0, 0), max_velocity=(0.01, 1, 0.01))
    advance(fast, 30, control, energy_interval=7)
    mode, table, coupling = control.arrays()
    s = slow
    kernels.advance_kernel.py_func(30, s.stepping(energy_interval=7), s.law, s.particles(), s.walls(), s.verlet(),
                                   kernels.Control(mode, table, coupling), s.books())
    for name in ("pos", "vel", "wall_pos", "wall_vel", "energy"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=1e-11, atol=1e-300, err_msg=name)


def test_one_and_two_threads_agree(sample):
    results = []
    control = WallControl.stress(3.2e5, max_velocity=0.01)
    before = set_threads(None)
    try:
        for threads in (1, 2):
            set_threads(threads)
            s = sample.copy()
            advance(s, 300, control, energy_interval=25, threaded=True)
            results.append(s)
    finally:
        set_threads(before)
    a, b = results
    # pair forces and per-particle gathers do not depend on the thread count; only the sums over
    # walls and energies are reduced in a thread-dependent order (round-off)
    for name in ("pos", "vel", "angvel", "hist", "wall_pos"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-14, err_msg=name)
    np.testing.assert_allclose(a.energy, b.energy, rtol=1e-8)
    np.testing.assert_array_equal(a.pair_j, b.pair_j)


def test_strain_rate_walls_and_stress_servo(sample):
    state = sample.copy()
    rate = 10.0
    L0 = state.box_lengths.copy()
    n = 500
    advance(state, n, WallControl(strain_rate=(rate, 0.0, -rate)))
    expected = L0 * (1 - np.array([rate, 0.0, -rate]) * state.dt) ** n
    np.testing.assert_allclose(state.box_lengths, expected, rtol=1e-12)
    # servo back to 300 kPa on all walls
    state2 = sample.copy()
    advance(state2, 3000, WallControl.stress(350e3, max_velocity=0.02))
    np.testing.assert_allclose(wall_stresses(state2), 350e3, rtol=0.02)


def test_wall_without_contact_approaches_at_speed_limit():
    law = law_vector(CHENDE)
    state = make_state(np.array([[0.0, 0.0, 0.0]]), np.array([1e-3]), [-0.01, 0.01, -0.01, 0.01, -0.01, 0.01],
                       law, dt=1e-7)
    advance(state, 100, WallControl.stress(1e5, max_velocity=0.2))
    np.testing.assert_allclose(state.wall_vel, [0.2, -0.2] * 3)
    np.testing.assert_allclose(state.box_lengths, 0.02 - 2 * 0.2 * 1e-7 * 100, rtol=1e-12)


def test_coupled_target_holds_mean_stress(sample):
    """z strain-driven, x and y servo targets (3p − σ_z)/2 keep p constant inside the loop."""
    state = sample.copy()
    p = 300e3
    coupling = ((0, 0, -0.5), (0, 0, -0.5), (0, 0, 0))
    control = WallControl(mode=("stress", "stress", "strain_rate"), target_stress=(1.5 * p, 1.5 * p, 0.0),
                          strain_rate=(0, 0, 20.0), max_velocity=(0.5, 0.5, 1.0), coupling=coupling)
    advance(state, 6000, control)
    s = wall_stresses(state)
    sx, sy, sz = 0.5 * (s[0::2] + s[1::2])
    assert sz > 1.1 * p  # loaded
    assert (sx + sy + sz) / 3 == pytest.approx(p, rel=0.02)


def wall_oscillator(dt_factor, steps, stop_above=np.inf):
    """One sphere squeezed between the two x walls, displaced by u0 from the centre and let go
    (no damping): a linear oscillator of stiffness 2·Y_w·R while both wall contacts hold. Returns
    the state, the leapfrog stability limit 2/ω = √(2m/k_w) and the largest |x|/u0 seen."""
    r, squeeze, u0 = 1e-3, 1e-4, 1e-8
    law = law_vector(CHENDE)
    state = make_state(np.array([[u0, 0.0, 0.0]]), np.array([r]), [-r + squeeze, r - squeeze, -1, 1, -1, 1], law,
                       damping=0.0, dt=1.0)
    k_w = law[7] * r
    limit = math.sqrt(2.0 * state.mass[0] / k_w)
    state.dt = dt_factor * limit
    amplitude = 0.0
    for _ in range(steps):
        advance(state, 1)
        amplitude = max(amplitude, abs(state.pos[0, 0]) / u0)
        if amplitude > stop_above:
            break  # before the contacts open (|x| = 1e4·u0)
    return state, limit, amplitude


def test_critical_timestep_is_a_stable_step():
    """Leapfrog is stable below 2/ω and blows up above it; critical_timestep stays below it."""
    state, limit, _ = wall_oscillator(0.5, 1)
    assert critical_timestep(state, safety=1.0) <= limit
    # just below the limit the oscillation stays bounded (leapfrog amplitude ≤ u0/√(1 − (ωΔt/2)²))
    _, _, amplitude = wall_oscillator(0.99, 5000)
    assert amplitude <= 1.0 / math.sqrt(1.0 - 0.99 ** 2) * (1 + 1e-6)
    # just above it every step multiplies the amplitude by |λ| > 1: exponential growth
    _, _, amplitude = wall_oscillator(1.01, 60, stop_above=1e3)
    assert amplitude > 1e3
    # at the critical step of a real packing, an undamped sample keeps its energy books closed
    law = law_vector(CHENDE)
    lattice = lattice_gas(speed=0.05)
    gas = make_state(lattice.pos, lattice.radius, lattice.wall_pos, law, damping=0.0, vel=lattice.vel)
    gas.dt = critical_timestep(gas, safety=1.0, coordination=12)
    advance(gas, 3000, energy_interval=10)
    e = energies(gas)
    assert np.isfinite(gas.pos).all() and abs(e["balance_error"]) < 1e-2 * e["initial_energy"]


def test_radius_growth_and_the_bound_of_an_unformed_packing():
    law = law_vector(CHENDE)
    r = np.array([1e-3, 1e-3])
    state = make_state(np.array([[0, 0, 0], [1.999e-3, 0, 0]]), r, BIG_BOX, law, dt=1e-8)
    advance(state, 1)
    # the bound for an unformed packing (12 contacts each) is smaller, and grows with the radius
    small = critical_timestep(state, safety=0.5, coordination=12)
    assert small < critical_timestep(state, safety=0.5)
    advance(state, 100, WallControl(radius_growth_rate=0.01 / (100 * state.dt)))
    assert state.radius[0] == pytest.approx(1e-3 * (1 + 0.01 / 100) ** 100, rel=1e-12)
    assert state.mass[0] == pytest.approx(2650 * 4 / 3 * math.pi * state.radius[0] ** 3, rel=1e-12)
    assert critical_timestep(state, safety=0.5, coordination=12) > small


def test_bad_input_names_the_field():
    law = law_vector(CHENDE)
    with pytest.raises(EngineError, match="pos"):
        make_state(np.zeros((3, 2)), np.ones(3), BIG_BOX, law)
    with pytest.raises(EngineError, match="radius"):
        make_state(np.zeros((3, 3)), -np.ones(3), BIG_BOX, law)
    with pytest.raises(EngineError, match="wall_pos"):
        make_state(np.zeros((1, 3)), np.ones(1), [1, 0, 0, 1, 0, 1], law)
    with pytest.raises(EngineError, match="mode"):
        WallControl(mode=("stress", "stress", "pressure"))
    with pytest.raises(EngineError, match="gain"):
        WallControl.stress(1e5, gain=2.0, max_velocity=0.1)
    with pytest.raises(EngineError, match="max_velocity"):
        WallControl(mode=("stress", "strain_rate", "strain_rate"))
    with pytest.raises(EngineError, match="n_steps"):
        advance(make_state(np.zeros((1, 3)), np.ones(1), BIG_BOX, law, dt=1e-6), -1)
    blow = make_state(np.array([[0, 0, 0], [1e-3, 0, 0]]), np.array([1e-3, 1e-3]), BIG_BOX, law, dt=1e-3)
    with pytest.raises(EngineError, match="blew up"):
        advance(blow, 2000)


def test_renumbering_particles_keeps_the_dynamics(sample):
    a = sample.copy()
    b = sample.copy()
    permute_particles(b, np.random.default_rng(4).permutation(b.n))
    control = WallControl(mode=("stress", "stress", "strain_rate"), target_stress=(3e5, 3e5, 0),
                          strain_rate=(0, 0, 10.0), max_velocity=(0.05, 0.05, 1.0))
    advance(a, 200, control)
    advance(b, 200, control)
    back = np.argsort(b.ids)
    np.testing.assert_allclose(b.pos[back], a.pos, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(b.angvel[back], a.angvel, rtol=1e-6, atol=1e-9 * np.abs(a.angvel).max())
    np.testing.assert_allclose(b.wall_force, a.wall_force, rtol=1e-8)
    assert reorder_for_locality(b)
    assert not reorder_for_locality(b)
    advance(b, 10, control)
    with pytest.raises(EngineError, match="order"):
        permute_particles(b, np.zeros(b.n, dtype=int))


def test_wall_contacts_equal_brute_force(sample):
    """Every sphere touching a wall, and only those, pushes on it with k_n = Y_w·R (wall search)."""
    s = sample.copy()
    s.wall_pos[:] += np.array([1, -1, 1, -1, 1, -1]) * 0.2e-3  # squeeze: many wall contacts
    sums = np.zeros((1, kernels.S_SIZE))
    s.damping = 0.0
    s.dt = 0.0
    kernels.each_chunk(kernels.MOVE, s.stepping(), s.law, s.particles(), s.verlet(), s.walls(), True, sums)
    forces = sums[0, kernels.S_WALL_FORCE:kernels.S_WALL_FORCE + 6]
    stiffnesses = sums[0, kernels.S_WALL_STIFFNESS:kernels.S_WALL_STIFFNESS + 6]
    energy = sums[0, kernels.S_WALL_ENERGY]
    gaps = np.empty((s.n, 6))
    gaps[:, 0::2] = s.pos - s.wall_pos[0::2]
    gaps[:, 1::2] = s.wall_pos[1::2] - s.pos
    overlap = np.clip(s.radius[:, None] - gaps, 0, None)
    expected = (overlap * s.law[7] * s.radius[:, None]).sum(axis=0)
    assert np.all((overlap > 0).sum(axis=0) > 5)
    np.testing.assert_allclose(forces, expected, rtol=1e-12)
    np.testing.assert_allclose(stiffnesses, ((overlap > 0) * s.law[7] * s.radius[:, None]).sum(axis=0), rtol=1e-12)
    assert energy == pytest.approx((0.5 * s.law[7] * s.radius[:, None] * overlap ** 2).sum(), rel=1e-12)


def test_verlet_skin_changes_the_cost_not_the_dynamics(sample):
    """set_skin: the list is rebuilt for the new skin with the history carried; shearing the sample
    with a 4x larger or a 2x smaller skin gives the very same trajectory (a candidate pair not in
    contact adds an exact zero) with fewer or more rebuilds."""
    from dem.engine import set_skin
    from dem.measure import stress_tensor, unbalanced_force_ratio

    control = WallControl(mode=("stress", "stress", "strain_rate"), target_stress=(3e5, 3e5, 0),
                          strain_rate=(0, 0, 20.0), max_velocity=(0.05, 0.05, 1.0))
    runs = {}
    for factor in (0.5, 1.0, 4.0):
        s = sample.copy()
        if factor != 1.0:
            before = s.hist[np.any(s.hist[:, :3] != 0.0, axis=1)].copy()
            set_skin(s, factor * sample.skin)
            assert s.skin == factor * sample.skin
            # every contact kept its history (normal, shear force, moments), in the same order
            np.testing.assert_array_equal(s.hist[np.any(s.hist[:, :3] != 0.0, axis=1)], before)
            # the last step's contact output is kept: readings before the next step are unchanged
            assert unbalanced_force_ratio(s) == unbalanced_force_ratio(sample)
            np.testing.assert_allclose(stress_tensor(s), stress_tensor(sample), rtol=1e-12)
        rebuilds0 = s.rebuilds
        advance(s, 1500, control, energy_interval=50)
        runs[factor] = (s, s.rebuilds - rebuilds0)
    ref = runs[1.0][0]
    for factor in (0.5, 4.0):
        s = runs[factor][0]
        np.testing.assert_array_equal(s.pos, ref.pos)
        np.testing.assert_array_equal(s.angvel, ref.angvel)
        np.testing.assert_array_equal(s.wall_force, ref.wall_force)
        # the energy sums run over the candidate pairs: equal to round-off
        np.testing.assert_allclose(s.energy, ref.energy, rtol=1e-12)
    assert runs[4.0][1] < runs[1.0][1] < runs[0.5][1]
    assert runs[4.0][0].pair_i.size > ref.pair_i.size > runs[0.5][0].pair_i.size
    with pytest.raises(EngineError, match="skin"):
        set_skin(sample.copy(), 0.0)


def refresh(s):
    """The contact forces of the current positions and velocities, no step."""
    kernels.each_chunk(kernels.PAIRS, s.stepping(), s.law, s.particles(), s.verlet(), s.walls(), False,
                       np.zeros((1, kernels.S_SIZE)))


def test_switching_the_rolling_form_keeps_every_moment(sample):
    """set_rolling_form converts the stored history: at the same positions and at rest, both forms
    give the same pair torques, and converting back restores the history."""
    from dem.contact import ROLLING_FORM, ROLLING_TOTAL
    from dem.engine import set_rolling_form

    incremental = sample.copy()
    incremental.vel[:] = 0.0
    incremental.angvel[:] = 0.0
    # the contact normals of the current positions (the last step stored those before its move)
    refresh(incremental)
    total = incremental.copy()
    set_rolling_form(total, "total")
    assert total.law[ROLLING_FORM] == ROLLING_TOTAL
    touching = np.any(total.hist[:, :3] != 0.0, axis=1)
    np.testing.assert_allclose(np.linalg.norm(total.hist[touching, 6:10], axis=1), 1.0, rtol=1e-14)
    for s in (incremental, total):
        refresh(s)
    scale = np.abs(incremental.out[:, 3:9]).max()
    np.testing.assert_allclose(total.out, incremental.out, rtol=0, atol=1e-12 * scale)
    back = total.copy()
    set_rolling_form(back, "incremental")
    moments = np.abs(incremental.hist[:, 6:9]).max()
    np.testing.assert_allclose(back.hist, incremental.hist, rtol=1e-9, atol=1e-12 * moments)
    with pytest.raises(EngineError, match="rolling_form"):
        set_rolling_form(back, "spring")
