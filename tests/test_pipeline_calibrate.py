"""Calibration: the search numerics against closed forms, bad input, and DEM round trips at small N.

The round trip makes lab curves with the tool at known parameters on one sample seed and
calibrates them on another; the bar is the seed-to-seed scatter itself: the calibrated material
must fit the lab curves at least as well as the true parameters do on the calibration's seed
(a perfect recovery of the truth would fit exactly that well).
"""
import dataclasses
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline import calibrate as cal
from pipeline import cli
from pipeline import calibration_search as cs
from pipeline.calibration_settings import CalibrateSettings, PARAMETERS, PARAMETER_SECTION
from pipeline import config as cfg
from dem.params import ParameterError
import schema

# --- the parameter box, the grid, the misfit --------------------------------------------------


def test_box_maps_the_cube_onto_the_prior_and_back():
    box = cs.ParameterBox.from_settings(CalibrateSettings())
    u = cs.design(box.dim, 32, seed=3)
    assert np.allclose(box.to_unit(box.to_physical(u)), u)
    mid = box.as_dict(np.full(box.dim, 0.5))
    lo, hi = CalibrateSettings().young
    assert math.isclose(mid["young"], math.sqrt(lo * hi), rel_tol=1e-12)  # log-uniform: geometric mean
    lo, hi = CalibrateSettings().friction_deg
    assert math.isclose(mid["friction_deg"], 0.5 * (lo + hi), rel_tol=1e-12)


def test_design_is_quasi_random_in_the_cube_and_seeded():
    a, b = cs.design(4, 16, seed=1), cs.design(4, 16, seed=1)
    assert a.shape == (16, 4) and np.array_equal(a, b)
    assert np.all((a >= 0) & (a < 1))
    assert not np.array_equal(a, cs.design(4, 16, seed=2))
    # a Sobol design of 16 points puts exactly one point in each 1/16 slice of every axis
    for j in range(4):
        assert sorted(np.floor(16 * a[:, j]).astype(int)) == list(range(16))


def test_strain_grid_is_uniform_in_its_square_root():
    g = cs.strain_grid(0.08, 10)
    assert g[-1] == pytest.approx(0.08) and np.allclose(np.diff(np.sqrt(g)), np.sqrt(0.08) / 10)


def _curve(eps, qmax=300e3, e0=0.01, dil=0.2):
    return eps, qmax * eps / (e0 + eps), 0.002 * np.sin(20 * eps) - dil * eps


def test_misfit_of_a_known_offset():
    eps = np.linspace(0, 0.1, 200)
    a, q, ev = _curve(eps)
    t = cs.lab_target(100e3, a, q, ev, 16)
    lab = cs.lab_features(t)
    assert cs.misfit(cs.curve_misfits(cs.curve_features(t, a, q, ev), lab, 1)) == pytest.approx(0.0, abs=1e-24)
    # q higher by a tenth of the lab peak everywhere: the q term is 0.1² and the ε_v term 0
    shifted = cs.curve_features(t, a, q + 0.1 * t.q_scale, ev)
    assert cs.curve_misfits(shifted, lab, 1)[0] == pytest.approx(0.01, rel=1e-12)
    # normalised per curve: scaling the stresses of lab and simulation alike changes nothing
    t2 = cs.lab_target(100e3, a, 7 * q, ev, 16)
    assert np.allclose(cs.curve_features(t2, a, 7 * (q + 0.1 * t.q_scale), ev), shifted)


def test_a_simulation_that_ends_early_is_held_at_its_last_value():
    eps = np.linspace(0, 0.1, 200)
    t = cs.lab_target(100e3, *_curve(eps), 12)
    short = eps < 0.05
    a, q, ev = _curve(eps[short])
    f = cs.curve_features(t, a, q, ev)
    beyond = t.grid > a[-1]
    assert np.allclose(f[:12][beyond], q[-1] / t.q_scale) and np.allclose(f[12:][beyond], ev[-1] / t.eps_v_scale)


def test_posterior_of_a_linear_model_is_the_gaussian_of_its_normal_equations():
    """Features linear in u make the misfit quadratic: the posterior exp(-m/T) is the normal
    N(u*, T·G·n_c/2·(AᵀA)⁻¹); the surrogate's linear tail reproduces the model exactly."""
    settings = CalibrateSettings(fixed=("stiffness_ratio", "compaction_friction_deg"))
    box = cs.ParameterBox.from_settings(settings)
    rng = np.random.default_rng(5)
    g, n_curves = 8, 2
    a = rng.normal(size=(2 * g * n_curves, box.dim)) * 0.3
    u_true = np.array([0.45, 0.55, 0.5])
    lab = a @ u_true
    problem = cs.Problem(lab, n_curves)
    u = cs.design(box.dim, 24, seed=0)
    features = u @ a.T
    replicate = 1e-3
    post = cs.posterior(box, u, features, problem, u_true, replicate_misfit=replicate, seed=0)
    t = 2 * replicate / problem.n_obs
    cov = t * g * n_curves / 2 * np.linalg.inv(a.T @ a)
    assert post.temperature == pytest.approx(t)
    sd_u = np.sqrt(np.diag(cov))
    assert max(6 * sd_u) < 0.45  # the box does not truncate it
    span = [math.log(h / lo) if lg else h - lo for lo, h, lg in zip(box.low, box.high, box.log)]
    for j, name in enumerate(box.names):
        x_best = box.to_physical(u_true)[j]
        sd = sd_u[j] * span[j] * (x_best if box.log[j] else 1.0)  # to first order for the log axis
        assert post.std[name] == pytest.approx(sd, rel=0.05), name
        assert post.best[name] == pytest.approx(x_best)
    assert np.allclose(post.correlation, cov / np.outer(sd_u, sd_u), atol=0.03)


def _analytic_curves(x, eps, p0s):
    """A cheap stand-in for two CD curves: hyperbolic q (modulus, friction), dilatant ε_v."""
    young, phi, beta = x
    out = []
    for p0 in p0s:
        qmax = p0 * 6 * np.sin(np.radians(phi)) / (3 - np.sin(np.radians(phi)))
        q = qmax * eps / (qmax / (young * 1e-3 * (p0 / 1e5) ** 0.5) + eps)
        ev = 0.2 * eps * np.exp(-eps / 0.02) - 0.3 * beta * eps * (1 - np.exp(-eps / 0.02))
        out.append((eps, q, ev))
    return out


def test_search_recovers_the_parameters_of_an_analytic_model():
    settings = CalibrateSettings(fixed=("stiffness_ratio", "compaction_friction_deg"), design_points=12,
                                    iterations=3, batch=6, grid_points=20)
    box = cs.ParameterBox.from_settings(settings)
    eps, p0s = np.linspace(0, 0.1, 101), (100e3, 300e3)
    truth = np.array([900e6, 27.0, 0.7])
    targets = [cs.lab_target(p0, *c, settings.grid_points) for p0, c in zip(p0s, _analytic_curves(truth, eps, p0s))]
    problem = cs.Problem(np.concatenate([cs.lab_features(t) for t in targets]), 2)
    calls = []

    def evaluate(u):
        calls.append(len(u))
        return np.array([np.concatenate([cs.curve_features(t, *c) for t, c in
                                         zip(targets, _analytic_curves(x, eps, p0s))]) for x in box.to_physical(u)])

    found = cs.search(box, settings, problem, evaluate)
    assert calls == [12, 6, 6, 6] and len(found["u"]) == 30
    best = box.to_physical(found["best_u"])
    assert best[0] == pytest.approx(truth[0], rel=0.05)
    assert best[1] == pytest.approx(truth[1], abs=0.3)
    assert best[2] == pytest.approx(truth[2], abs=0.05)
    # deterministic: the same evaluations give the same proposals (what resuming relies on)
    again = cs.search(box, settings, problem, evaluate)
    assert np.array_equal(again["u"], found["u"]) and np.array_equal(again["best_u"], found["best_u"])


# --- bad input -----------------------------------------------------------------------------------

@pytest.mark.parametrize("changes, field", [
    ({"young": (1e9, 5e8)}, "young"),
    ({"friction_deg": (10.0, 95.0)}, "friction_deg"),
    ({"stiffness_ratio": (0.0, 0.5)}, "stiffness_ratio"),
    ({"fixed": ("modulus",)}, "fixed"),
    ({"log_scale": ("rolling_beta",)}, "rolling_beta"),
    ({"design_points": 3}, "design_points"),
    ({"batch": 0}, "batch"),
    ({"fixed": PARAMETERS}, "fixed"),
    ({"seeds": 0}, "seeds"),
    ({"noise_groups": -1}, "noise_groups"),
    ({"preparation": "each"}, "preparation"),
])
def test_bad_calibrate_settings_name_the_field(changes, field):
    with pytest.raises(ValueError) as err:
        CalibrateSettings(**changes)
    message = str(err.value)
    assert message.startswith(f"{field}:") and "\n" not in message


def _write_csv(path, eps_a, q, eps_v):
    rows = "".join(f"{a:.9g},{b:.9g},{c:.9g}\n" for a, b, c in zip(eps_a, q, eps_v))
    path.write_text("eps_a,q,eps_v\n" + rows)


def _lab_config(folder: Path, curves: list[tuple[float, str]], **replace) -> cfg.RunConfig:
    config = cfg.load("chende")
    for section, changes in replace.items():
        config = config.replace(section, **changes)
    lab = cfg.LabData(cd_curves=tuple(cfg.LabCurve(p0=p0, file=f) for p0, f in curves))
    path = folder / "material.toml"
    path.write_text(cfg.dump(dataclasses.replace(config, lab=lab)))
    return cfg.load(str(path))


@pytest.mark.parametrize("case, expected", [
    ("one curve", "[lab] cd_curves: a calibration needs curves at two confining stresses"),
    ("same p0", "[lab] cd_curves: two curves at p0 = 100000 Pa"),
    ("too short", "[lab] cd_curves[1] the curve at p0 = 300000 Pa reaches only eps_a = 0.0005"),
    ("no deviator", "[lab] cd_curves[0] the curve at p0 = 100000 Pa has q <= 0 throughout"),
    ("too soft", "[calibrate] young: lower bound 4e+08 Pa is too soft for the lab's p0 = 5e+05 Pa"),
])
def test_bad_lab_input_is_one_line_naming_the_field(tmp_path, case, expected):
    eps = np.linspace(0, 0.08, 30)
    a, q, ev = _curve(eps)
    _write_csv(tmp_path / "a.csv", a, q, ev)
    _write_csv(tmp_path / "short.csv", a / 160, q, ev)
    _write_csv(tmp_path / "zero.csv", a, 0 * q, ev)
    curves = {"one curve": [(100e3, "a.csv")], "same p0": [(100e3, "a.csv"), (100e3, "a.csv")],
              "too short": [(100e3, "a.csv"), (300e3, "short.csv")],
              "no deviator": [(100e3, "zero.csv"), (300e3, "a.csv")],
              "too soft": [(100e3, "a.csv"), (500e3, "a.csv")]}[case]
    config = _lab_config(tmp_path, curves)
    with pytest.raises(cfg.ConfigError) as err:
        cal.read_lab(config)
    message = str(err.value)
    assert expected in message and "\n" not in message and message.startswith(config.source)


def test_a_bad_lab_void_ratio_is_one_line_naming_it(tmp_path):
    eps = np.linspace(0, 0.08, 30)
    _write_csv(tmp_path / "a.csv", *_curve(eps))
    config = _lab_config(tmp_path, [(100e3, "a.csv"), (300e3, "a.csv")])
    text = Path(config.source).read_text().replace("[lab]\n", "[lab]\nvoid_ratio = -0.8\n")
    with pytest.raises(cfg.ConfigError) as err:
        cfg.loads(text, source="m.toml")
    assert str(err.value) == "m.toml: [lab] void_ratio: must be a void ratio in (0, 5) or absent, got -0.8"


def test_the_cli_refuses_bad_lab_input_with_one_line_and_status_2(tmp_path, capsys):
    eps = np.linspace(0, 0.08, 30)
    _write_csv(tmp_path / "a.csv", *_curve(eps))
    config = _lab_config(tmp_path, [(100e3, "a.csv")])
    out = tmp_path / "run"
    assert cli.main(["calibrate", "--material", config.source, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "[lab] cd_curves: a calibration needs curves at two confining stresses" in err and "\n" not in err
    assert not out.exists()


def test_the_cli_refuses_a_bad_calibrate_section_with_one_line_and_status_2(tmp_path, capsys):
    eps = np.linspace(0, 0.08, 30)
    _write_csv(tmp_path / "a.csv", *_curve(eps))
    config = _lab_config(tmp_path, [(100e3, "a.csv"), (300e3, "a.csv")])
    text = Path(config.source).read_text().replace("friction_deg = [10.0, 40.0]", "friction_deg = [40.0, 10.0]")
    Path(config.source).write_text(text)
    out = tmp_path / "run"
    assert cli.main(["calibrate", "--material", config.source, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "[calibrate] friction_deg: bounds must be two finite numbers [low, high] with low < high" in err
    assert "\n" not in err and not out.exists()


# --- the DEM round trip ----------------------------------------------------------------------

N = 150
TRUE = {"young": 1.2e9, "stiffness_ratio": 0.1, "friction_deg": 28.0, "rolling_beta": 0.3,
        "compaction_friction_deg": 5.0}
LAB_SEED, CALIBRATION_SEED = 11, 1
#: each curve its own sample (the shared packing is checked by the lab-seed test below)
SETTINGS = CalibrateSettings(fixed=("stiffness_ratio", "compaction_friction_deg"), design_points=8,
                             iterations=1, batch=4, noise_groups=1, grid_points=12, preparation="per_p0")


def _small_material(folder: Path) -> cfg.RunConfig:
    base = cfg.load("chende").replace("loading", inertial_number=3e-3, strain_rate=None,
                                      max_shear_strain_meridian=0.05, record_interval=0.003)
    base = base.replace("sample", n_particles=N, seed=CALIBRATION_SEED)
    csvs, _ = cal.simulate_lab_curves(base, TRUE, (100e3, 300e3), folder, seeds=[LAB_SEED], n_particles=N,
                                      limit=0.05, workers=2)
    lab = cfg.LabData(cd_curves=tuple(cfg.LabCurve(p0=p0, file=c.name) for p0, c in zip((100e3, 300e3), csvs)))
    path = folder / "synthetic.toml"
    path.write_text(cfg.dump(dataclasses.replace(base, lab=lab)))
    return cfg.load(str(path))


@pytest.fixture(scope="module")
def round_trip(tmp_path_factory):
    folder = tmp_path_factory.mktemp("calibrate")
    config = _small_material(folder)
    # one worker process: the suite already runs a test file per core, and each process of a
    # round costs ~2.5 CPU s to start (imports, the compiled kernels from the cache)
    result = cal.calibrate(config, folder / "run", settings=SETTINGS, workers=1)
    return config, folder, result


@pytest.mark.slow
def test_round_trip_fits_as_well_as_the_truth_on_the_calibration_seed(round_trip):
    config, folder, result = round_trip
    lab = cal.read_lab(config, SETTINGS)
    box = cs.ParameterBox.from_settings(SETTINGS)
    evaluator = cal.Evaluator(config, cal.RunStore(folder / "truth"), lab, box, cal.strain_limit(lab), N, workers=2)
    truth = evaluator.paths([(TRUE, CALIBRATION_SEED)])[0]
    scatter = float(lab.problem.misfit(evaluator.features(truth)))
    assert result.misfit <= scatter, (result.params, result.misfit, scatter)
    assert result.evaluations == SETTINGS.design_points + SETTINGS.iterations * SETTINGS.batch + 1 + SETTINGS.noise_groups


@pytest.mark.slow
def test_outputs_are_complete_and_consistent(round_trip):
    config, folder, result = round_trip
    out = folder / "run"
    calibrated = cfg.load(str(out / cal.CALIBRATED_FILE))
    for name, value in result.params.items():
        section = getattr(calibrated, PARAMETER_SECTION[name])
        assert getattr(section, name) == pytest.approx(value, rel=1e-5)
    cal.read_lab(calibrated, SETTINGS)  # its lab CSVs resolve from where it was written
    assert calibrated.sample.n_particles == N and calibrated.sample.seed == CALIBRATION_SEED
    with xr.open_dataset(out / cal.SEARCH_FILE) as ds:
        assert schema.check_dataset(ds, "calibration_search") == []
        assert ds.sizes["evaluation"] == result.evaluations
        k = int(np.flatnonzero(ds["role"].values == "calibrated")[0])
        assert float(ds["misfit"][k]) == pytest.approx(result.misfit)
        assert np.all(np.isfinite(ds["sim_q"].values[k])) and ds.sizes["curve"] == 2
        assert set(ds["free_parameter"].values) == {"young", "friction_deg", "rolling_beta"}
    report = (out / cal.REPORT_FILE).read_text()
    assert "## Misfit per curve" in report and "CD-300kPa" in report and (out / cal.FIGURE_FILE).is_file()


@pytest.mark.slow
def test_a_second_call_is_up_to_date(round_trip):
    config, folder, result = round_trip
    again = cal.calibrate(config, folder / "run", settings=SETTINGS, workers=2)
    assert again.tasks_run == 0 and again.params == result.params and again.misfit == result.misfit


def _paths_of(config, settings, run: Path, keep) -> list[str]:
    """The stored CD paths (names in ``run``'s store) of the evaluations of ``run``'s calibration
    whose role ``keep(role)`` accepts."""
    held, settings = cal.prepared_at_lab_void_ratio(config, settings)
    lab = cal.read_lab(held, settings)
    evaluator = cal.Evaluator(held, cal.RunStore(run), lab, cs.ParameterBox.from_settings(settings),
                              cal.strain_limit(lab), N)
    k = settings.seeds or held.replicates.seeds
    names = []
    with xr.open_dataset(run / cal.SEARCH_FILE) as ds:
        for row in range(ds.sizes["evaluation"]):
            if keep(str(ds["role"].values[row])):
                params = dict(zip(ds["parameter"].values, ds["value"].values[row]))
                first = int(ds["sample_seed"].values[row])
                names += [evaluator.key(params, p0, s)[0] for s in range(first, first + k) for p0 in lab.p0]
    return names


def _copy_paths(source: Path, target: Path, names) -> None:
    """Store the CD paths ``names`` of the run directory ``source`` in ``target``, as a run that got
    that far would have stored them."""
    src, dst = cal.RunStore(source), cal.RunStore(target)
    for name in names:
        h = src.recorded_hash(name)
        dst.put_dataset(name, src.get_dataset(name, h), h)


@pytest.mark.slow
def test_a_killed_calibration_resumes_from_its_stored_evaluations(round_trip, tmp_path):
    """The run to be killed starts with the reference's designed evaluations stored (what a run
    killed after its design would leave), is killed by SIGKILL once two more paths of its
    refinement are stored (its two workers in the middle of others), and is run again: every
    stored path is reused, every other one run, and the result is the uninterrupted one (made by
    one worker: the result does not depend on how many)."""
    config, folder, reference = round_trip
    out = tmp_path / "run"
    designed = _paths_of(config, SETTINGS, folder / "run", lambda role: role == "design")
    assert len(designed) == 2 * SETTINGS.design_points
    _copy_paths(folder / "run", out, designed)
    script = textwrap.dedent(f"""
        from pipeline import calibrate as cal, config as cfg
        from tests.test_pipeline_calibrate import SETTINGS
        if __name__ == "__main__":
            cal.calibrate(cfg.load({config.source!r}), {str(out)!r}, settings=SETTINGS, workers=2)
    """)
    (tmp_path / "run_calibration.py").write_text(script)
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parent.parent))
    errors = tmp_path / "stderr.txt"
    with open(errors, "wb") as stderr:
        proc = subprocess.Popen([sys.executable, str(tmp_path / "run_calibration.py")], env=env,
                                stdout=subprocess.DEVNULL, stderr=stderr)
    try:
        deadline = time.monotonic() + 600
        while len(list((out / "calibration").glob("*.nc"))) < len(designed) + 2:
            assert proc.poll() is None, errors.read_text()
            assert time.monotonic() < deadline
            time.sleep(0.2)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # stored: recorded in the store's manifest (a path written but not yet recorded when the
    # kill came is run again)
    store = cal.RunStore(out)
    names = [f"calibration/{f.name}" for f in (out / "calibration").glob("*.nc")]
    stored = sum(store.is_current(name, store.recorded_hash(name) or "") for name in names)
    assert len(designed) < stored < 2 * reference.evaluations  # killed in the middle of the refinement
    resumed = cal.calibrate(config, out, settings=SETTINGS, workers=2)
    total = 2 * reference.evaluations
    assert resumed.tasks_run == total - stored  # every stored path reused, every other one run
    assert resumed.params == reference.params and resumed.misfit == reference.misfit


@pytest.mark.slow
def test_an_evaluation_is_the_mean_over_its_seeds_and_the_lab_seed_gives_the_lab_curves(round_trip):
    """Seed 11 made the lab curves (packings expanded at 100 kPa): the true parameters evaluated on
    seed 11 alone, prepared alike, give the lab features (to the CSV's nine digits); an evaluation
    on seeds (1, 11) is the mean of the two single-seed evaluations."""
    config, folder, _ = round_trip
    shared = folder / "shared"
    shared.mkdir(exist_ok=True)
    csvs, _ = cal.simulate_lab_curves(config, TRUE, (100e3, 300e3), shared, seeds=[LAB_SEED], n_particles=N,
                                      limit=0.05, workers=2, preparation_p0=100e3)
    lab_data = cfg.LabData(cd_curves=tuple(cfg.LabCurve(p0=p0, file=str(c)) for p0, c in zip((100e3, 300e3), csvs)))
    config = dataclasses.replace(config, lab=lab_data)
    lab = cal.read_lab(config, SETTINGS)
    box = cs.ParameterBox.from_settings(SETTINGS)
    u = box.to_unit([TRUE[n] for n in box.names])

    def evaluator(seeds):
        return cal.Evaluator(config, cal.RunStore(shared), lab, box, cal.strain_limit(lab), N,
                             workers=1, seeds=seeds, preparation_p0=100e3)

    one = evaluator((LAB_SEED,))
    # every path of the test in one round of workers; the evaluations below find them stored
    at_u = one.params(u)
    runs = one.paths([(TRUE, LAB_SEED), (at_u, CALIBRATION_SEED), (at_u, LAB_SEED)])
    lab_seed = one.features(runs[0])
    # the lab path stopped at its own limit with a last record there; up to its last full record
    # interval the two runs are the same computation
    inside = np.concatenate([np.tile(t.grid <= raw["eps_a"][-2], 2) for t, raw in zip(lab.targets, lab.raw)])
    assert inside.mean() > 0.8
    assert np.allclose(lab_seed[inside], lab.problem.lab[inside], rtol=0, atol=1e-6)
    # the unit-cube point is the truth to the last bit or so: a DEM run is chaotic in its parameters,
    # so the averaging is checked on the point itself
    pair = evaluator((CALIBRATION_SEED, LAB_SEED))
    both = pair(u)[0]
    singles = [evaluator((s,))(u)[0] for s in (CALIBRATION_SEED, LAB_SEED)]
    assert pair.ran == 0
    assert np.allclose(both, 0.5 * (singles[0] + singles[1]), rtol=0, atol=1e-14)
    assert not np.allclose(singles[0], singles[1], atol=1e-3)  # two seeds differ: the mean is neither


def test_a_packing_expanded_at_a_lower_stress_is_consolidated_to_its_p0():
    """[sample] preparation_p0: the packing expanded and consolidated at 100 kPa, then at 300 kPa,
    carries 300 kPa and is the 100 kPa sample compressed (smaller void ratio, same grains);
    preparation_p0 = p0 is the sample without it, bit for bit."""
    config = cfg.load("chende")
    contact, at_100 = cal.materials_at(config, {}, 100e3, 3, 120)
    _, prepared = cal.materials_at(config, {}, 300e3, 3, 120, preparation_p0=100e3)
    low = cal.sample_stage(contact, config.sizes, at_100)
    high = cal.sample_stage(contact, config.sizes, prepared)
    stress = high["wall_stress"].values
    assert np.all(np.abs(stress / 300e3 - 1) <= prepared.stress_tolerance), stress
    assert np.array_equal(np.sort(high["radius"].values), np.sort(low["radius"].values))
    assert float(high["void_ratio"]) < float(low["void_ratio"])
    same = cal.sample_stage(contact, config.sizes, dataclasses.replace(at_100, preparation_p0=100e3))
    assert np.array_equal(same["position"].values, low["position"].values)
    with pytest.raises(ParameterError, match="preparation_p0"):
        dataclasses.replace(at_100, preparation_p0=-1.0)


#: one free parameter, three designed sets: the small calibration below, its samples prepared to the
#: lab's void ratio (the loosest and densest packings of 150 spheres at 100–300 kPa and 20–35° lie
#: near 1.06–1.15 and 0.81–0.87)
SMALL = dataclasses.replace(SETTINGS, fixed=("young", "stiffness_ratio", "rolling_beta", "compaction_friction_deg"),
                            friction_deg=(20.0, 35.0), design_points=3, iterations=0, noise_groups=0)
SMALL_VOID_RATIO = 0.95


@pytest.fixture(scope="module")
def small_calibration(round_trip):
    """The round trip's lab curves, with [lab] void_ratio, calibrated with :data:`SMALL` (from its
    own material file) on local workers."""
    config, folder, _ = round_trip
    path = folder / "small.toml"
    small = dataclasses.replace(config, calibrate=SMALL, lab=dataclasses.replace(config.lab, void_ratio=SMALL_VOID_RATIO))
    path.write_text(cfg.dump(small.replace("sample", void_ratio_tolerance=0.02)))
    small = cfg.load(str(path))
    return small, cal.calibrate(small, folder / "small_run", workers=1), folder / "small_run"


@pytest.mark.slow
def test_with_a_lab_void_ratio_every_sample_is_prepared_to_it(small_calibration):
    """[lab] void_ratio: every evaluation's samples (each curve its own, preparation per_p0) are
    prepared to it within the sample's tolerance, the compaction friction is no parameter, the
    misfit has the curves' terms only, and calibrated.toml prepares its samples alike."""
    config, result, out = small_calibration
    held, settings = cal.prepared_at_lab_void_ratio(config, config.calibrate)
    assert held.sample.target_void_ratio == SMALL_VOID_RATIO
    # the density control it replaces leaves the search, whatever [calibrate] fixed
    assert cal.prepared_at_lab_void_ratio(config, CalibrateSettings())[1].fixed == ("compaction_friction_deg",)
    without = dataclasses.replace(config, lab=dataclasses.replace(config.lab, void_ratio=None))
    assert cal.prepared_at_lab_void_ratio(without, SETTINGS) == (without, SETTINGS)
    lab = cal.read_lab(held, settings)
    evaluator = cal.Evaluator(held, cal.RunStore(out), lab, cs.ParameterBox.from_settings(settings),
                              cal.strain_limit(lab), N)
    with xr.open_dataset(out / cal.SEARCH_FILE) as ds:
        assert schema.check_dataset(ds, "calibration_search") == []
        assert list(ds["term"].values) == ["CD-100kPa", "CD-300kPa"]
        assert list(ds["free_parameter"].values) == ["friction_deg"]
        assert ds.attrs["target_void_ratio"] == SMALL_VOID_RATIO
        prepared = 0
        for k in range(ds.sizes["evaluation"]):
            if ds["failed"].values[k]:
                continue
            seed, params = int(ds["sample_seed"][k]), dict(zip(ds["parameter"].values, ds["value"].values[k]))
            void = []
            for p0 in (100e3, 300e3):
                with xr.open_dataset(out / evaluator.key(params, p0, seed)[0]) as path:
                    void.append(float(path.attrs["sample_void_ratio"]))
            assert np.all(np.abs(np.array(void) - SMALL_VOID_RATIO) <= 0.02), void
            assert ds["sim_void_ratio"].values[k] == pytest.approx(np.mean(void), rel=1e-12)
            prepared += 1
        assert prepared >= 3
    assert len(result.curve_misfit) == 2
    calibrated = cfg.load(str(out / cal.CALIBRATED_FILE))
    assert calibrated.sample.target_void_ratio == SMALL_VOID_RATIO and calibrated.lab.void_ratio == SMALL_VOID_RATIO


@pytest.mark.slow
def test_calibrate_on_a_dask_cluster_gives_the_local_result(small_calibration, tmp_path):
    """The CLI with --scheduler on a Dask LocalCluster: the search, the outputs and the paths it
    runs on the cluster (the local run's stored, but for one designed set and the calibrated
    one, so that tasks of both rounds run remotely) give the local search dataset, identical."""
    distributed = pytest.importorskip("distributed")
    config, result, out = small_calibration
    remote = tmp_path / "remote"
    designed = _paths_of(config, config.calibrate, out, lambda role: role == "design")
    _copy_paths(out, remote, designed[2:])
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        status = cli.main(["calibrate", "--material", config.source, "--out", str(remote), "--quiet",
                           "--scheduler", cluster.scheduler_address])
    assert status == 0
    assert len(list((remote / "calibration").glob("*.nc"))) == len(list((out / "calibration").glob("*.nc")))
    with xr.open_dataset(out / cal.SEARCH_FILE) as a, xr.open_dataset(remote / cal.SEARCH_FILE) as b:
        xr.testing.assert_identical(a.drop_attrs(), b.drop_attrs())
        assert a.attrs["summaries"] == b.attrs["summaries"]
