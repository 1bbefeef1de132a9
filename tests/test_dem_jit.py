"""dem.jit: what the kernels rely on in Numba, and where the compiled code is cached."""
import os
import subprocess
import sys
from collections import namedtuple
from pathlib import Path

import numpy as np
import pytest

from dem.jit import jit, pjit, prange, set_threads

Pair = namedtuple("Pair", "a b")


def _by_attribute(t):
    total = 0.0
    for i in prange(t.a.shape[0]):
        t.a[i] = i
        t.b[i] = 2.0 * i
        total += t.b[i]
    return total


@jit
def _write_row(i, t):
    t.a[i] = i
    t.b[i] = 2.0 * i
    return t.b[i]


def _through_a_call(t):
    total = 0.0
    for i in prange(t.a.shape[0]):
        total += _write_row(i, t)
    return total


by_attribute = pjit(_by_attribute, cache=False)
through_a_call = pjit(_through_a_call, cache=False)


def _run(kernel, threads):
    n = 1000
    before = set_threads(None)
    try:
        set_threads(min(threads, before))
        t = Pair(np.zeros(n), np.zeros(n))
        return kernel(t), t
    finally:
        set_threads(before)


@pytest.mark.parametrize("threads", [1, 2])
def test_named_tuples_handed_to_a_call_in_a_prange_body_keep_their_writes(threads):
    """How the threaded kernels may take named tuples: the loop body hands them to a compiled
    function, which writes their arrays; the reduction over its results holds."""
    total, t = _run(through_a_call, threads)
    assert total == 2.0 * np.arange(1000).sum()
    np.testing.assert_array_equal(t.a, np.arange(1000))
    np.testing.assert_array_equal(t.b, 2.0 * np.arange(1000))


@pytest.mark.xfail(reason="Numba 0.68 loses writes to arrays read from a named tuple by "
                          "attribute in a prange body itself, and the reduction with them: why a threaded kernel "
                          "takes its arrays one by one or hands the tuples to a call. An XPASS means a Numba "
                          "release fixed it.", strict=False)
@pytest.mark.parametrize("threads", [1, 2])
def test_named_tuple_attributes_in_a_prange_body_itself(threads):
    total, t = _run(by_attribute, threads)
    assert total == 2.0 * np.arange(1000).sum()
    np.testing.assert_array_equal(t.b, 2.0 * np.arange(1000))


PROBE = """
import warnings, numpy as np
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    from dem import jit, kernels
print(repr(str(jit.CACHE_DIR)), [str(w.message) for w in caught])
print(kernels.wall_areas(np.array([0.0, 1.0, 0.0, 2.0, 0.0, 3.0])).tolist())
"""


def _read_only_copy_of_dem(tmp_path):
    """A copy of the ``dem`` package whose ``__pycache__`` cannot be made (a file is in the way,
    which stops root as well as a user without write permission)."""
    import shutil

    import dem

    root = tmp_path / "site"
    shutil.copytree(Path(dem.__file__).parent, root / "dem", ignore=shutil.ignore_patterns("__pycache__"))
    (root / "dem" / "__pycache__").write_text("")
    return root


def _import_dem(root, xdg):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=str(root), XDG_CACHE_HOME=str(xdg))
    res = subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=root, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout.splitlines()


def test_without_a_writable_package_folder_the_cache_goes_to_the_user_cache(tmp_path):
    root = _read_only_copy_of_dem(tmp_path)
    where, areas = _import_dem(root, tmp_path / "xdg")
    assert where.startswith(repr(str(tmp_path / "xdg" / "truetriaxial" / "numba")))
    assert areas == "[6.0, 3.0, 2.0]"
    cached = list((tmp_path / "xdg" / "truetriaxial" / "numba").rglob("kernels.wall_areas-*.nbi"))
    assert len(cached) == 1


def test_with_no_writable_cache_folder_dem_still_imports_and_runs_uncached(tmp_path):
    root = _read_only_copy_of_dem(tmp_path)
    (tmp_path / "xdg").write_text("")  # the user cache cannot be made either
    where, areas = _import_dem(root, tmp_path / "xdg")
    assert where.startswith("'None'") and "no writable folder for Numba's cache" in where
    assert areas == "[6.0, 3.0, 2.0]"
    assert not list(tmp_path.rglob("*.nbi"))


def test_only_private_loops_lack_the_python_wrapper():
    """A function compiled by ``inner_jit`` has no Python wrapper: called from Python it crashes the
    interpreter. Such functions must be private and never the compiled entry points Python calls."""
    from numba.core.registry import CPUDispatcher

    from dem import kernels, neighbours

    inner = {name for module in (kernels, neighbours) for name, d in vars(module).items()
             if isinstance(d, CPUDispatcher) and d.targetoptions.get("no_cpython_wrapper")}
    assert inner >= {"_pair_range", "_move_range", "_energy_range", "_scan_pairs", "_carry_history"}
    assert all(name.startswith("_") for name in inner)
    # Python calls these: the engine, the tests (each_chunk.py_func calls _chunk_task), the profile
    called_from_python = {"advance_kernel", "each_chunk", "_chunk_task", "_rebuilt", "build_verlet",
                          "transposed_index", "cell_grid", "needs_rebuild", "contact_elastic_energy",
                          "servo_wall_velocity", "wall_areas"}
    for name in called_from_python:
        d = getattr(kernels, name, None) or getattr(neighbours, name)
        assert not d.targetoptions.get("no_cpython_wrapper"), name
