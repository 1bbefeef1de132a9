"""Sample preparation (dem.sample): the cloud, the homothety, and the consolidated sample's contract."""
import dataclasses
import functools
import math

import numpy as np
import pytest

from dem.contact import MU
from dem.engine import advance
from dem.measure import porosity, unbalanced_force_ratio, wall_stresses
from dem.neighbours import brute_force_pairs
from dem.params import ContactLaw, ParameterError, SampleSettings, SizeDistribution
import dem.sample as sample_module
from dem.sample import VoidRatioError, build_sample, random_cloud, scale_state, void_ratio

CHENDE = ContactLaw(young=800e6, stiffness_ratio=0.1, friction_deg=22.0, rolling_beta=0.6, density=2650.0)
SIZES = SizeDistribution(r_min=0.8e-3, r_max=1.2e-3)


def test_random_cloud_is_non_overlapping_in_the_box_and_reproducible():
    pos, radius, walls = random_cloud(400, SIZES, (1.0, 1.0, 2.0), 0.7, seed=4)
    assert len(brute_force_pairs(pos, radius, 0.0)) == 0
    assert np.all(pos - radius[:, None] >= walls[0::2]) and np.all(pos + radius[:, None] <= walls[1::2])
    lengths = walls[1::2] - walls[0::2]
    assert lengths[2] / lengths[0] == pytest.approx(2.0)
    solid = (4 / 3 * np.pi * radius**3).sum()
    assert 1 - solid / lengths.prod() == pytest.approx(0.7, rel=1e-12)
    assert radius.min() >= SIZES.r_min and radius.max() <= SIZES.r_max
    pos2, radius2, _ = random_cloud(400, SIZES, (1.0, 1.0, 2.0), 0.7, seed=4)
    np.testing.assert_array_equal(pos, pos2)
    np.testing.assert_array_equal(radius, radius2)
    # rows sorted by cell: neighbours in memory are neighbours in space
    step = np.linalg.norm(np.diff(pos, axis=0), axis=1).mean()
    shuffled = np.linalg.norm(np.diff(pos[np.random.default_rng(0).permutation(400)], axis=0), axis=1).mean()
    assert step < 0.5 * shuffled


def test_too_dense_cloud_is_a_clear_error():
    with pytest.raises(ValueError, match="initial_porosity"):
        random_cloud(300, SIZES, (1, 1, 1), 0.42, seed=1)


@pytest.fixture(scope="module")
def built():
    settings = SampleSettings(n_particles=200, p0=200e3, seed=5)
    return build_sample(CHENDE, SIZES, settings, chunk=250), settings


def test_consolidated_sample_meets_its_contract(built):
    (state, info), settings = built
    stresses = wall_stresses(state)
    assert np.all(np.abs(stresses / settings.p0 - 1) <= settings.stress_tolerance)
    assert unbalanced_force_ratio(state) <= settings.unbalanced_tolerance
    assert state.law[MU] == pytest.approx(math.tan(math.radians(22.0)))  # friction restored
    assert state.radius.min() >= SIZES.r_min * (1 - 1e-12) and state.radius.max() <= SIZES.r_max * (1 + 1e-12)
    overlap = state.radius[state.pair_i] + state.radius[state.pair_j] - np.linalg.norm(
        state.pos[state.pair_j] - state.pos[state.pair_i], axis=1)
    assert overlap.max() < 0.01 * SIZES.r_min  # a stiff sample at 200 kPa
    assert info["expansion_steps"] > 0 and info["consolidation_steps"] > 0
    # the homothety gives back the radii that were drawn (to the round-off of ~1e5 growth steps)
    drawn = random_cloud(settings.n_particles, SIZES, settings.box_aspect, settings.initial_porosity,
                         settings.seed)[1]
    np.testing.assert_allclose(np.sort(state.radius), np.sort(drawn), rtol=1e-10)


def test_same_seed_same_sample(built):
    (state, _), settings = built
    again, _ = build_sample(CHENDE, SIZES, settings, chunk=250)
    np.testing.assert_array_equal(state.radius, again.radius)
    assert porosity(again) == pytest.approx(porosity(state), rel=1e-9)


def test_homothety_leaves_stresses_unchanged(built):
    (state, _), _ = built
    a = state.copy()
    b = state.copy()
    scale_state(b, 1.7)
    scale_state(a, 1.0)  # same velocity reset as b
    advance(a, 20)
    advance(b, 20)
    np.testing.assert_allclose(wall_stresses(b), wall_stresses(a), rtol=1e-9)
    np.testing.assert_allclose(b.pos, 1.7 * a.pos, rtol=1e-9, atol=1e-15)


# --- preparation to a target void ratio --------------------------------------------------------

TARGET = SampleSettings(n_particles=200, p0=200e3, seed=5, target_void_ratio=0.9, void_ratio_tolerance=0.01)


@pytest.fixture(scope="module")
def to_target():
    return build_sample(CHENDE, SIZES, TARGET, chunk=250)


def test_a_sample_prepared_to_a_void_ratio_hits_it_at_p0(to_target):
    """The densest (zero friction, 0.81) and loosest (the material's 22°, 1.03) of these 200 spheres
    at 200 kPa lie either side of 0.9; the controller lowers the friction until e is within the
    tolerance at p0, then the sample meets the contract of any other."""
    state, info = to_target
    e = void_ratio(state)
    assert abs(e - TARGET.target_void_ratio) <= TARGET.void_ratio_tolerance
    assert info["prepared_void_ratio"] == e
    assert 0.0 < info["controlled_friction_deg"] < CHENDE.friction_deg  # lowered, not by chance at 22°
    assert np.all(np.abs(wall_stresses(state) / TARGET.p0 - 1) <= TARGET.stress_tolerance)
    assert unbalanced_force_ratio(state) <= TARGET.unbalanced_tolerance
    assert state.law[MU] == pytest.approx(math.tan(math.radians(22.0)))  # friction restored


def test_a_target_at_the_preparation_stress_then_consolidated_to_p0(to_target):
    """With preparation_p0 the target is met at that stress, and the packing then consolidated to a
    higher p0 is denser than the target. The samples of one preparation share the packing up to the
    preparation stress (built once per process): bit for bit what each would be built alone."""
    state, info = to_target
    at_prep = dataclasses.replace(TARGET, preparation_p0=TARGET.p0)
    higher = dataclasses.replace(at_prep, p0=400e3)
    same, _ = build_sample(CHENDE, SIZES, at_prep, chunk=250)
    np.testing.assert_array_equal(same.pos, state.pos)  # preparation_p0 = p0: the sample without it
    shared, shared_info = build_sample(CHENDE, SIZES, higher, chunk=250)
    sample_module._PREPARED.clear()
    alone, _ = build_sample(CHENDE, SIZES, higher, chunk=250)
    for name in ("pos", "radius", "wall_pos", "force", "hist"):
        np.testing.assert_array_equal(getattr(shared, name), getattr(alone, name))
    assert shared_info["prepared_void_ratio"] == info["prepared_void_ratio"]
    assert void_ratio(shared) < void_ratio(state)
    assert np.all(np.abs(wall_stresses(shared) / 400e3 - 1) <= higher.stress_tolerance)


def test_a_compaction_that_flows_past_the_target_is_arrested_there(monkeypatch):
    """200 spheres, seed 2, to 0.9 ± 0.005 at 200 kPa: a lowered friction lets the packing flow and
    e falls through the window between two settled checks. With the material's friction restored
    at the first check below the target the sample ends inside the window without an overshoot;
    without it, the same packing misses the window five times (the failure the arrest removes)."""
    settings = dataclasses.replace(TARGET, seed=2, void_ratio_tolerance=0.005)
    trace = []
    monkeypatch.setattr(sample_module, "compact_to_void_ratio",
                        functools.partial(sample_module.compact_to_void_ratio, trace=trace))
    state, info = build_sample(CHENDE, SIZES, settings, chunk=250)
    assert abs(void_ratio(state) - 0.9) <= 0.005
    assert info["controlled_arrests"] == 1 and info["controlled_overshoots"] == 0
    arrest = next(k for k, row in enumerate(trace) if row[-1])
    e_before, e_at = trace[arrest - 1][2], trace[arrest][2]
    assert e_before >= 0.9 > e_at  # arrested at the first check below the target
    assert trace[arrest][3] > sample_module.SETTLED_STRESS  # ... in the middle of the flow, not settled
    monkeypatch.setattr(sample_module, "ARREST", False)
    with pytest.raises(VoidRatioError, match="missed 5 times"):
        build_sample(CHENDE, SIZES, settings, chunk=250)


@pytest.mark.parametrize("target, reason", [(3.0, "looser than this preparation packs"),
                                            (0.3, "denser than this preparation packs")])
def test_an_unreachable_target_void_ratio_is_a_one_line_error(target, reason):
    with pytest.raises(VoidRatioError) as err:
        build_sample(CHENDE, SIZES, dataclasses.replace(TARGET, n_particles=100, target_void_ratio=target), chunk=250)
    message = str(err.value)
    assert message.startswith(f"target_void_ratio: {target:g} is {reason}") and "\n" not in message


def test_bad_target_void_ratio_names_the_field():
    for changes, field in (({"target_void_ratio": 0.0}, "target_void_ratio"),
                           ({"void_ratio_tolerance": 0.0}, "void_ratio_tolerance")):
        with pytest.raises(ParameterError, match=f"^{field}:"):
            dataclasses.replace(TARGET, **changes)
