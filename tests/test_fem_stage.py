"""The fem stage: dataset contract, comparison runs, VTU output, input errors."""
import math

import meshio
import numpy as np
import pytest
import xarray as xr

import criteria as cr
from fem.output import VARIABLES, write_vtu
from fem.settings import FootingSettings
from fem.stage import FootingInputError, footing
from fem.verify import prandtl_nq


def criteria_json(chosen="MC"):
    objs = {"MC": cr.MohrCoulomb(phi_deg=30.0), "DP": cr.DruckerPrager.matched(phi_deg=30.0, variant="plane_strain")}
    return {"chosen": chosen, **objs[chosen].to_dict(), "criteria": {k: v.to_dict() for k, v in objs.items()},
            "elastic": {"E": 30e6, "nu": 0.3}, "dilatancy": {"psi_deg": 10.0}}


@pytest.fixture(scope="module")
def run():
    settings = FootingSettings(gamma=0.0, surcharge=10e3, rough=False, dilatancy="associated", mesh_level=0,
                               compare=("MC", "DP"), K0=0.5)
    return footing(settings, criteria_json("MC"))


def test_dataset_contract(run):
    ds, _ = run
    assert list(ds.criterion.values) == ["MC", "DP"]  # chosen first, MC not repeated
    for name, var in VARIABLES.items():
        assert ds[name].dims == var.dims
        assert ds[name].attrs["units"] == var.units and ds[name].attrs["long_name"] == var.long_name
    assert ds.attrs["chosen"] == "MC" and ds.attrs["flow"] == "associated"
    assert np.all(ds.limit_reached.values == 1)
    q_mc = float(ds.bearing_capacity.sel(criterion="MC"))
    assert q_mc / (10e3 * prandtl_nq(30.0)) - 1 == pytest.approx(0.0, abs=0.05)
    # The plane-strain-matched DP cone gives the MC plane-strain strength with associated flow.
    assert float(ds.bearing_capacity.sel(criterion="DP")) == pytest.approx(q_mc, rel=0.05)
    assert int(ds.dofs) > 0 and int(ds.elements) > 0
    last = ds.newton_residual.sel(criterion="MC").isel(increment=1).dropna("iteration")
    assert last.size >= 1 and float(last[-1]) <= 1e-5


def test_netcdf_round_trip(run, tmp_path):
    ds, _ = run
    path = tmp_path / "footing.nc"
    ds.to_netcdf(path)
    with xr.open_dataset(path) as back:
        xr.testing.assert_allclose(back.load(), ds)


def test_vtu_fields(run, tmp_path):
    _, vtu = run
    path = tmp_path / "footing.vtu"
    write_vtu(vtu, path)
    back = meshio.read(path)
    assert back.points.shape[1] == 3 and "displacement" in back.point_data
    # the collapse mechanism: the last increment's displacement, downward under the footing
    assert np.min(back.point_data["incremental_displacement"][:, 1]) < 0
    for key in ("stress", "plastic_strain", "equivalent_plastic_strain", "plastic_shear_strain_increment",
                "yield_state", "yield_function"):
        assert key in back.cell_data
    assert np.max(back.cell_data["yield_state"][0]) > 0  # a plastic zone
    assert np.min(back.point_data["displacement"][:, 1]) < 0  # the footing went down


def test_missing_comparison_criterion_is_matched_to_the_chosen():
    d = criteria_json("MC")
    d.pop("criteria")
    settings = FootingSettings(gamma=0.0, surcharge=10e3, rough=False, dilatancy="associated", mesh_level=0,
                               compare=("DP",), K0=0.5, max_settlement=0.002, dilatancy_sensitivity=())
    ds, _ = footing(settings, d)
    assert list(ds.criterion.values) == ["MC", "DP"]
    assert "DP" in ds.attrs["comparison_source"]


def test_input_errors_name_the_field():
    settings = FootingSettings(mesh_level=0, dilatancy="dem")
    d = criteria_json()
    d["dilatancy"] = None
    with pytest.raises(FootingInputError, match="dilatancy"):
        footing(settings, d)
    d = criteria_json()
    d["elastic"] = None
    with pytest.raises(FootingInputError, match="young"):
        footing(settings, d)
    assert issubclass(FootingInputError, ValueError)


def _strong_chosen_weak_dp():
    """Chosen MC φ = 45° beside a fitted DP cone M = 1.26 (φ_c ≈ 31.4°): weaker in compression."""
    mc, dp = cr.MohrCoulomb(phi_deg=45.0), cr.DruckerPrager(M=1.26)
    return {"chosen": "MC", **mc.to_dict(), "criteria": {"MC": mc.to_dict(), "DP": dp.to_dict()},
            "elastic": {"E": 50e6, "nu": 0.3}, "dilatancy": {"psi_deg": 10.0}}


def test_default_K0_is_inside_every_criterion_run():
    d = _strong_chosen_weak_dp()
    phi_dp = math.degrees(math.asin(3 * 1.26 / (6 + 1.26)))
    # Jaky of the chosen criterion would already have failed the DP soil at rest.
    k_chosen = 1 - math.sin(math.radians(45.0))
    assert 3 * (1 - k_chosen) / (1 + 2 * k_chosen) > 1.26
    settings = FootingSettings(gamma=18e3, dilatancy="associated", mesh_level=0, compare=("DP",),
                               max_settlement=1e-3, dilatancy_sensitivity=())
    ds, _ = footing(settings, d)
    assert ds.attrs["K0"] == pytest.approx(1 - math.sin(math.radians(phi_dp)), rel=1e-9)
    assert "DP" in ds.attrs["K0_source"]
    assert list(ds.criterion.values) == ["MC", "DP"]


def test_explicit_K0_outside_a_criterion_is_an_error_naming_it():
    settings = FootingSettings(gamma=18e3, dilatancy="associated", mesh_level=0, compare=("DP",), K0=0.29)
    with pytest.raises(FootingInputError, match=r"K0.*DP"):
        footing(settings, _strong_chosen_weak_dp())


def test_negative_dem_dilatancy_is_clamped_to_critical_state(caplog):
    d = criteria_json("MC")
    d["dilatancy"] = {"psi_deg": -4.0}
    settings = FootingSettings(gamma=0.0, surcharge=10e3, rough=False, dilatancy="dem", mesh_level=0,
                               compare=(), K0=0.5, max_settlement=1e-3, dilatancy_sensitivity=())
    with caplog.at_level("WARNING", logger="fem.stage"):
        ds, _ = footing(settings, d)
    assert float(ds.dilatancy_angle[0]) == 0.0
    assert ds.attrs["dilatancy_dem_deg"] == -4.0 and ds.attrs["dilatancy_clamped"] == 1
    assert any("negative" in r.message for r in caplog.records)
    d["dilatancy"] = {"psi_deg": 6.0}
    ds, _ = footing(settings, d)
    assert float(ds.dilatancy_angle[0]) == 6.0 and ds.attrs["dilatancy_clamped"] == 0


def test_a_curve_without_a_limit_load_reports_no_bearing_capacity():
    # stopped long before failure: only a lower bound exists, and it must not pass for q_u
    settings = FootingSettings(gamma=0.0, surcharge=10e3, rough=False, dilatancy="associated", mesh_level=0,
                               compare=(), K0=0.5, max_settlement=0.002, dilatancy_sensitivity=())
    ds, _ = footing(settings, criteria_json("MC"))
    assert int(ds.limit_reached.sel(criterion="MC")) == 0
    assert np.isnan(float(ds.bearing_capacity.sel(criterion="MC")))
    largest = float(ds.largest_pressure.sel(criterion="MC"))
    assert 10e3 < largest < 10e3 * prandtl_nq(30.0)
    assert float(ds.final_settlement.sel(criterion="MC")) == pytest.approx(0.002 * settings.width)


def test_worker_processes_give_the_same_results(run):
    # bit for bit: no step of a run may depend on the process (e.g. on the BLAS threads of a matmul)
    ds, _ = run
    settings = FootingSettings(gamma=0.0, surcharge=10e3, rough=False, dilatancy="associated", mesh_level=0,
                               compare=("MC", "DP"), K0=0.5)
    from pipeline.execute import run_tasks

    def in_processes(fn, items):
        out = {}
        run_tasks(fn, {k: (item,) for k, item in enumerate(items)}, on_done=out.__setitem__, workers=2)
        return [out[k] for k in range(len(items))]

    parallel, vtu = footing(settings, criteria_json("MC"), map_tasks=in_processes)
    for name in ("bearing_capacity", "pressure", "settlement", "newton_iterations", "sensitivity_capacity"):
        xr.testing.assert_identical(parallel[name], ds[name])
    assert vtu.cells[0].data.shape[0] == int(ds.elements)


def test_a_criteria_file_without_elastic_block_takes_young_and_poisson_from_the_settings():
    d = criteria_json("MC")
    d.pop("elastic")
    quick = dict(gamma=0.0, surcharge=10e3, rough=False, dilatancy="associated", mesh_level=0, compare=(),
                 K0=0.5, max_settlement=0.002, dilatancy_sensitivity=())
    with pytest.raises(FootingInputError, match="young"):
        footing(FootingSettings(**quick), d)
    ds, _ = footing(FootingSettings(young=30e6, poisson=0.3, **quick), d)
    assert ds.attrs["young"] == 30e6 and ds.attrs["poisson"] == 0.3


@pytest.mark.parametrize("option, value", [("--young", "-5"), ("--young", "soft"), ("--poisson", "0.7")])
def test_bad_elastic_options_are_refused_in_one_line(option, value, tmp_path, capsys):
    from pipeline import cli

    path = tmp_path / "criteria.json"
    d = criteria_json("MC")
    d.pop("elastic")
    path.write_text(__import__("json").dumps(d))
    status = cli.main(["fem", "--material", "chende", "--criterion", str(path), option, value,
                       "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert status == 2 and option in err and len(err.splitlines()) == 1
    assert not (tmp_path / "run" / "footing.nc").exists()


def test_dilatancy_sensitivity_of_the_chosen_criterion(run):
    """Davis's rule: the capacity rises with ψ up to associated flow; the DEM's ψ (10° here) and
    ψ = 10° share one run, and the associated flow is the main run's."""
    import schema

    ds, _ = run
    assert schema.check_dataset(ds, "footing") == []
    assert list(ds.dilatancy_case.values) == ["ψ = 0°", "DEM ψ", "ψ = 10°", "associated"]
    q = ds.sensitivity_capacity.values
    assert np.all(np.isfinite(q)) and q[0] < q[1] < q[3]
    assert q[1] == q[2] and float(ds.sensitivity_wall_time[1]) == float(ds.sensitivity_wall_time[2])
    assert q[3] == float(ds.bearing_capacity.sel(criterion="MC"))
    # ψ = 0: Davis's tan φ* = cos φ tan φ = sin φ for MC, and weightless q0·N_q(φ*)
    phi_star = math.degrees(math.atan(math.sin(math.radians(30.0))))
    assert float(ds.sensitivity_friction_angle[0]) == pytest.approx(phi_star, abs=1e-6)
    assert q[0] == pytest.approx(10e3 * prandtl_nq(phi_star), rel=0.05)
    assert np.isnan(float(ds.sensitivity_dilatancy_angle[3]))


def test_a_flow_that_cannot_be_resolved_is_nan_with_its_reason():
    d = criteria_json("MC")
    d.pop("dilatancy")
    settings = FootingSettings(gamma=0.0, surcharge=10e3, rough=False, dilatancy="associated", mesh_level=0,
                               compare=(), K0=0.5, max_settlement=0.002, dilatancy_sensitivity=("dem", "associated"))
    ds, _ = footing(settings, d)
    assert np.isnan(float(ds.sensitivity_capacity[0]))
    assert "not run" in str(ds.sensitivity_reason[0].values) and "psi_deg" in str(ds.sensitivity_reason[0].values)
    assert "sensitivity_capacity" not in footing(
        FootingSettings(gamma=0.0, surcharge=10e3, rough=False, dilatancy="associated", mesh_level=0, compare=(),
                        K0=0.5, max_settlement=0.002, dilatancy_sensitivity=()), d)[0]


def test_the_sensitivity_runs_on_its_own_mesh_level():
    # main runs at level 1, the flows at level 0: the associated flow is then its own run, not the main one's
    tasks = []

    def recording(fn, items):
        tasks.extend(items)
        return [fn(item) for item in items]

    settings = FootingSettings(gamma=0.0, surcharge=10e3, rough=False, dilatancy="associated", mesh_level=1,
                               compare=(), K0=0.5, max_settlement=0.002, dilatancy_sensitivity=("associated",),
                               sensitivity_mesh_level=0)
    ds, _ = footing(settings, criteria_json("MC"), map_tasks=recording)
    (main,) = [t for t in tasks if t[1] == "own"]
    (flow,) = [t for t in tasks if t[1] == "sensitivity"]
    assert (main[6]["mesh_level"], flow[6]["mesh_level"]) == (1, 0) and flow[5] > main[5]  # h_edge
    assert ds.attrs["sensitivity_mesh_level"] == 0 and ds.attrs["mesh_level"] == 1
    assert float(ds.sensitivity_wall_time[0]) != float(ds.wall_time.sel(criterion="MC"))


@pytest.mark.parametrize("value", [-1, 9, 1.5, True])
def test_a_bad_sensitivity_mesh_level_names_the_field(value):
    from fem.settings import SettingsError

    with pytest.raises(SettingsError, match="sensitivity_mesh_level"):
        FootingSettings(sensitivity_mesh_level=value)
