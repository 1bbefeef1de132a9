"""End-to-end smoke test: `pipeline all` on a tiny sample, short paths and a coarse mesh.

One module-scoped run is shared by the tests: it checks that every output exists and is valid,
that a second run with nothing changed recomputes nothing, that changing a footing option reruns
only the FEM and the report, and that a Dask LocalCluster gives the same path results as local
workers.
"""
import json
import time

import numpy as np
import pytest
import xarray as xr

import schema
from criteria.invariants import mobilised_friction_angle
from pipeline import cli
from pipeline import config as cfg

#: variables that measure the machine, not the physics
TIMING = ("wall_time",)


def tiny_material(folder) -> str:
    config = cfg.load("chende")
    config = config.replace("sample", n_particles=120)
    config = config.replace("loading", max_shear_strain_meridian=0.03, max_shear_strain_deviatoric=0.03,
                            record_interval=0.003)
    config = config.replace("paths", calibration_p0=(300e3,))
    # the ψ-sensitivity footings are tested in test_fem_stage; here they would only add minutes
    config = config.replace("fem", mesh_level=0, dilatancy_sensitivity=())
    path = folder / "tiny.toml"
    path.write_text(cfg.dump(config))
    return str(path)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("e2e")
    material = tiny_material(folder)
    out = folder / "run"
    status = cli.main(["all", "--material", material, "--out", str(out), "--workers", "2", "--quiet"])
    assert status == 0, (out / "pipeline.log").read_text()
    return material, out


def _mtimes(out):
    return {p.relative_to(out).as_posix(): p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}


def test_every_output_is_there_and_valid(run_dir):
    _, out = run_dir
    for name in ("sample.nc", "meridian.nc", "deviatoric.nc", "calibration.nc", "criteria.nc", "footing.nc"):
        with xr.open_dataset(out / name) as ds:
            assert ds.attrs["config_hash"]
    with xr.open_dataset(out / "meridian.nc") as ds:
        assert list(ds["path"].values) == ["CD", "CMS", "LE", "AE", "LC"]
        assert float(ds["eps_q"].max()) >= 0.03 - 0.003
    with xr.open_dataset(out / "deviatoric.nc") as ds:
        assert list(ds["path"].values) == ["b0", "b0.2", "b0.4", "b0.6", "b0.8", "b1"]
    criteria = json.loads((out / "criteria.json").read_text())
    assert set(criteria["criteria"]) == {"MC", "DP", "UST", "VE", "LD", "MN"}  # every criterion fitted
    chosen = criteria["chosen"]
    assert chosen in criteria["criteria"] and criteria["selection"]["by"] != "user"
    with xr.open_dataset(out / "footing.nc") as ds:
        assert list(ds["criterion"].values) == list(dict.fromkeys([chosen, "MC", "DP"]))
        reached = ds["limit_reached"].values.astype(bool)
        # a bearing capacity only where the criterion's own curve reached its limit load, else NaN
        assert np.all(ds["bearing_capacity"].values[reached] > 0)
        assert np.all(np.isnan(ds["bearing_capacity"].values[~reached]))
        assert np.all(ds["largest_pressure"].values > 0)
    assert (out / "footing.vtu").stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "Strip footing" in report and (out / "report.html").exists()
    for figure in ("calibration", "meridian_curves", "deviatoric_curves", "stress_paths", "envelopes_deviatoric",
                   "envelopes_meridian", "footing"):
        assert (out / "figures" / f"{figure}.png").stat().st_size > 1000
    assert not list(out.rglob("*.tmp"))


def test_second_run_with_nothing_changed_recomputes_nothing(run_dir):
    material, out = run_dir
    before = _mtimes(out)
    t0 = time.perf_counter()
    assert cli.main(["all", "--material", material, "--out", str(out), "--quiet"]) == 0
    seconds = time.perf_counter() - t0
    after = _mtimes(out)
    changed = {k for k in before if before[k] != after.get(k)} - {"pipeline.log"}
    assert changed == set(), changed
    assert seconds < 60  # generous: the point is that no stage ran (no output changed)


def test_editing_a_lab_csv_redraws_the_report(run_dir, tmp_path):
    import shutil

    material, out = run_dir
    run = tmp_path / "run"
    shutil.copytree(out, run)
    lab = tmp_path / "cd100.csv"
    lab.write_text("eps_a,q,eps_v\n0.0,0.0,0.0\n0.01,150e3,0.002\n0.02,200e3,0.001\n")
    with_lab = tmp_path / "lab.toml"
    with_lab.write_text(cfg.dump(cfg.load(material).replace(
        "lab", cd_curves=(cfg.LabCurve(p0=300e3, file="cd100.csv"),))))
    command = ["report", "--material", str(with_lab), "--out", str(run), "--quiet"]

    def report_mtime():
        return (run / "report.md").stat().st_mtime_ns

    def outputs():
        return {p.relative_to(run).as_posix(): p.stat().st_mtime_ns for p in run.rglob("*.nc")}

    assert cli.main(command) == 0  # the lab curve is new: the report is redrawn
    assert "with the laboratory curves" in (run / "report.md").read_text()
    drawn, stages_before = report_mtime(), outputs()
    assert cli.main(command) == 0
    assert report_mtime() == drawn  # nothing changed
    lab.write_text("eps_a,q,eps_v\n0.0,0.0,0.0\n0.01,160e3,0.002\n0.02,210e3,0.001\n")  # same name, new content
    assert cli.main(command) == 0
    assert report_mtime() != drawn
    assert outputs() == stages_before  # only the report: no stage upstream of it reran


def test_changing_a_footing_option_reruns_only_fem_and_report(run_dir):
    # the fem hash covers the whole [fem] section: the footing width stands for the mesh level or any
    # other footing option, and keeps the coarsest mesh (level 1 costs twice the FEM of level 0)
    material, out = run_dir
    before = _mtimes(out)
    assert cli.main(["all", "--material", material, "--out", str(out), "--width", "1.5", "--quiet"]) == 0
    after = _mtimes(out)
    # the record (run.json) keeps the new option and how the new outputs were made
    changed = {k for k in before if before[k] != after.get(k)} - {"pipeline.log", "manifest.json", "run.json"}
    assert changed == {"footing.nc", "footing.vtu", "report.md", "report.html"} | {
        k for k in changed if k.startswith("figures/")}
    assert not any(k.startswith(("paths/", "sample", "meridian", "deviatoric", "criteria")) for k in changed)


def test_dask_cluster_gives_the_same_paths_as_local_workers(run_dir, tmp_path):
    distributed = pytest.importorskip("distributed")
    material, out = run_dir
    remote = tmp_path / "remote"
    remote.mkdir()
    (remote / "sample.nc").write_bytes((out / "sample.nc").read_bytes())
    (remote / "manifest.json").write_text(
        json.dumps({"sample.nc": json.loads((out / "manifest.json").read_text())["sample.nc"]}))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        status = cli.main(["meridian", "--material", material, "--out", str(remote), "--quiet",
                           "--scheduler", cluster.scheduler_address])
    assert status == 0
    with xr.open_dataset(out / "meridian.nc") as a, xr.open_dataset(remote / "meridian.nc") as b:
        a, b = a.drop_vars(TIMING, errors="ignore"), b.drop_vars(TIMING, errors="ignore")
        xr.testing.assert_equal(a, b)


def small_material(folder) -> str:
    """The tiny material with three paths and the two one-parameter criteria (for the seeds test)."""
    config = cfg.load(tiny_material(folder))
    config = config.replace("paths", meridian=("CD", "AE"), deviatoric_b=(0.5,))
    config = config.replace("fit", criteria=("MC", "DP"))
    path = folder / "small.toml"
    path.write_text(cfg.dump(config))
    return str(path)


def test_seeds_run_every_path_on_independent_samples_and_the_fit_pools_them(tmp_path):
    from criteria.failure import failure_states
    from pipeline import report

    material = small_material(tmp_path)
    out = tmp_path / "run"
    common = ["--material", material, "--out", str(out), "--workers", "2", "--quiet"]
    assert cli.main(["fit", *common]) == 0, (out / "pipeline.log").read_text()
    with xr.open_dataset(out / "meridian.nc") as ds:
        one = ds.load()
    assert list(one["path"].values) == ["CD", "AE"] and "path_name" not in one.coords  # one seed: plain labels
    n_one = json.loads((out / "criteria.json").read_text())["failure_points"]["n_points"]
    before = _mtimes(out)

    assert cli.main(["fit", "--seeds", "2", *common]) == 0, (out / "pipeline.log").read_text()
    after = _mtimes(out)
    # the first sample and its paths are kept; the second sample's are new files
    for name in ("sample.nc", "paths/CD.nc", "paths/AE.nc", "paths/b0.5.nc"):
        assert after[name] == before[name], name
    assert {"sample_s2.nc", "paths/CD_s2.nc", "paths/AE_s2.nc", "paths/b0.5_s2.nc"} <= set(after) - set(before)
    assert "kept from an earlier run: CD, AE" in (out / "pipeline.log").read_text()

    with xr.open_dataset(out / "sample.nc") as a, xr.open_dataset(out / "sample_s2.nc") as b:
        assert (a.attrs["seed"], b.attrs["seed"]) == (1, 2)
        assert a["position"].shape == b["position"].shape
        assert not np.allclose(a["position"].values, b["position"].values)  # independently generated
    with xr.open_dataset(out / "meridian.nc") as m, xr.open_dataset(out / "deviatoric.nc") as d:
        merid, devi = m.load(), d.load()
    assert list(merid["path"].values) == ["CD_s1", "CD_s2", "AE_s1", "AE_s2"]
    assert schema.check_dataset(merid, "path") == [] and schema.check_dataset(devi, "path") == []
    assert list(merid["path_name"].values) == ["CD", "CD", "AE", "AE"]
    assert list(merid["sample_seed"].values) == [1, 2, 1, 2]
    assert list(devi["path"].values) == ["b0.5_s1", "b0.5_s2"]
    # the first sample's CD is the one-seed run's CD; the second sample's is another path
    first = merid.sel(path=["CD_s1"]).drop_vars(["path_name", "sample_seed"]).assign_coords(path=["CD"])
    xr.testing.assert_equal(first.drop_vars(TIMING), one.sel(path=["CD"]).drop_vars(TIMING))
    assert not np.allclose(merid["q"].sel(path="CD_s1").values, merid["q"].sel(path="CD_s2").values,
                           equal_nan=True)

    # the fit sees every path on both samples
    js = json.loads((out / "criteria.json").read_text())
    assert js["failure_points"]["n_points"] == 2 * n_one == 6
    with xr.open_dataset(out / "criteria.nc") as crit:
        labels = set("=".join(str(v) for v in crit["point_label"].values).split("="))
        pooled = failure_states(xr.concat([merid, devi], dim="path"))
        assert np.allclose(np.sort(crit["failure_q"].values), np.sort(pooled.points.q))
    assert labels == {"CD_s1", "CD_s2", "AE_s1", "AE_s2", "b0.5_s1", "b0.5_s2"}
    samples = js["elastic"]["samples"]
    assert [s["path"] for s in samples] == ["CD_s1", "CD_s2"]
    assert js["elastic"]["E"] == pytest.approx(np.mean([s["E"] for s in samples]), rel=1e-12)
    per_path = js["dilatancy"]["per_path"]
    assert js["dilatancy"]["psi_deg"] == pytest.approx(np.mean([per_path[l]["psi_deg"] for l in ("CD_s1", "CD_s2")]))

    # the report's spread table: the two samples' peak angles, their std and std/sqrt(2)
    config = cli.resolve_config(cli.build_parser().parse_args(["report", "--material", material, "--seeds", "2"]))
    blocks = report.replicate_blocks(config, {"meridian": merid, "deviatoric": devi})
    rows = {r[0]: r for r in blocks[-1].rows}
    assert set(rows) == {"CD", "AE", "b0.5"}
    phi = mobilised_friction_angle(failure_states(merid.sel(path=["AE_s1", "AE_s2"])).points.sigma)
    assert rows["AE"][2] == "2"
    # the table gives two significant digits: its cells are those of the independently computed std
    assert rows["AE"][4] == f"{np.std(phi, ddof=1):.2g}"
    assert rows["AE"][5] == f"{np.std(phi, ddof=1) / np.sqrt(2):.2g}"


def test_every_written_dataset_matches_the_schema(run_dir):
    _, out = run_dir
    kinds = {"sample": sorted(out.glob("sample*.nc")),
             "path": sorted(out.glob("paths/*.nc")) + [out / f for f in ("meridian.nc", "deviatoric.nc", "calibration.nc")],
             "criteria": [out / "criteria.nc"], "footing": [out / "footing.nc"]}
    assert len(kinds["sample"]) >= 1 and len(kinds["path"]) >= 3 + 11
    for kind, files in kinds.items():
        for f in files:
            with xr.open_dataset(f) as ds:
                assert schema.check_dataset(ds, kind) == [], f.name
