"""The one place where Numba is configured for ``fem`` (the package may not import ``dem``, whose
``dem/jit.py`` configures the engine: tests/test_layout.py).

The options are the engine's serial ones: machine code cached on disk (``cache=True``: Numba's own
folder choice, ``NUMBA_CACHE_DIR`` if set, else ``fem/__pycache__`` or the user cache), the GIL
released, no ``fastmath`` (the compiled return must equal its vectorised oracle to round-off) and
numpy's error model (a division by zero gives inf or NaN, which the return tests, rather than an
exception). Compilation is lazy, on the first call: importing any ``fem`` module compiles nothing.
"""
from __future__ import annotations

import numba

#: Options of every compiled function of ``fem``.
OPTIONS = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")


def jit(function=None, **extra):
    """``numba.njit`` with :data:`OPTIONS` (usable bare or with extra options)."""
    options = {**OPTIONS, **extra}
    if function is None:
        return lambda f: numba.njit(**options)(f)
    return numba.njit(**options)(function)
