"""Faults: SIGKILL during the sample, the paths and the FEM, then rerun; a worker killed mid-path.

The final outputs of an interrupted-and-resumed run must be complete, valid netCDF and equal to
those of an uninterrupted run with the same seed (timings aside).
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import xarray as xr

from pipeline import config as cfg

TIMING = ("wall_time",)
OUTPUTS = ("sample.nc", "meridian.nc", "deviatoric.nc", "criteria.nc", "footing.nc")


def material(folder: Path) -> str:
    config = cfg.load("chende")
    config = config.replace("sample", n_particles=120)
    config = config.replace("loading", max_shear_strain_meridian=0.04, max_shear_strain_deviatoric=0.04,
                            record_interval=0.004)
    # three paths and the two one-parameter criteria keep the four runs of this module short
    config = config.replace("paths", meridian=("CD", "AE"), deviatoric_b=(0.5,), calibration_p0=(300e3,))
    config = config.replace("fit", criteria=("MC", "DP"))
    # ψ = 0 reaches a limit load within a few percent of B (associated flow at these angles runs to the
    # end of the load path without one: 31 against 11 CPU s), and a finite capacity is a sharper comparison
    config = config.replace("fem", mesh_level=0, dilatancy=0.0, compare=("DP",), dilatancy_sensitivity=())
    path = folder / "faults.toml"
    path.write_text(cfg.dump(config))
    return str(path)


def command(mat: str, out: Path) -> list[str]:
    return [sys.executable, "-m", "pipeline.cli", "all", "--material", mat, "--out", str(out), "--workers", "2",
            "--quiet"]


def wait_for_log(proc, log: Path, text: str, timeout: float = 300.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if log.exists() and text in log.read_text():
            return
        if proc.poll() is not None:
            pytest.fail(f"the run ended (status {proc.returncode}) before {text!r} appeared in the log")
        time.sleep(0.05)
    pytest.fail(f"{text!r} did not appear in {log} within {timeout} s")


def children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


def is_worker(pid: int) -> bool:
    try:
        return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def kill_tree(proc) -> None:
    for child in children(proc.pid):
        os.kill(child, signal.SIGKILL)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def assert_same_outputs(a: Path, b: Path) -> None:
    for name in OUTPUTS:
        with xr.open_dataset(a / name) as x, xr.open_dataset(b / name) as y:
            x = x.drop_vars([v for v in TIMING if v in x.variables])
            y = y.drop_vars([v for v in TIMING if v in y.variables])
            if name == "footing.nc":  # Newton statistics and times may differ; the physics may not
                x, y = x[["bearing_capacity", "pressure", "settlement"]], y[["bearing_capacity", "pressure", "settlement"]]
            xr.testing.assert_allclose(x, y, rtol=1e-9, atol=0)
    ja, jb = (json.loads((d / "criteria.json").read_text()) for d in (a, b))
    assert ja["chosen"] == jb["chosen"] and ja["params"] == jb["params"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    folder = tmp_path_factory.mktemp("faults")
    mat = material(folder)
    out = folder / "reference"
    result = subprocess.run(command(mat, out), capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return mat, out


def test_killed_at_three_moments_then_resumed_equals_uninterrupted(reference, tmp_path):
    mat, ref = reference
    out = tmp_path / "killed"
    log = out / "pipeline.log"
    # 1: during the sample; 2: after the first finished path; 3: during the FEM
    for moment in ("consolidating", "path CD done", "fit: chosen"):
        proc = subprocess.Popen(command(mat, out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for_log(proc, log, moment)
        kill_tree(proc)
    result = subprocess.run(command(mat, out), capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "kept from an earlier run" in log.read_text()  # finished paths were not recomputed
    assert_same_outputs(ref, out)
    assert not list(out.rglob("*.tmp")), "temporaries of killed writes are cleaned up"


def test_a_worker_killed_mid_path_is_rerun_and_the_run_finishes(reference, tmp_path):
    mat, ref = reference
    out = tmp_path / "worker"
    log = out / "pipeline.log"
    proc = subprocess.Popen(command(mat, out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wait_for_log(proc, log, "sample: sample.nc done")
    t0 = time.monotonic()
    victims = []
    while not victims and time.monotonic() - t0 < 120:
        victims = [c for c in children(proc.pid) if is_worker(c)]
        time.sleep(0.1)
    assert victims, "no worker process seen"
    time.sleep(1.0)
    os.kill(victims[-1], signal.SIGKILL)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert_same_outputs(ref, out)
