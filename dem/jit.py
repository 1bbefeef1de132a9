"""The one place where Numba is configured for the DEM engine.

Every compiled function of ``dem/`` is decorated with :func:`jit` (serial) or :func:`pjit`
(``prange`` loops). Both cache the machine code on disk (``cache=True``) and compile lazily, on
the first call, so importing any ``dem`` module compiles nothing.

``fastmath`` is off except one flag in the two loops that are the step, over the pairs and over
the particles (:data:`FMA`): ``contract``, which lets LLVM fuse a product and a sum into one
fused multiply-add, rounded once instead of twice. Those loops are bound by floating-point
throughput, not by memory, and the fusion takes out an eighth of the pair loop's instructions
(``docs/performance.md``). Results change at round-off (each fused operation is the more
accurate one) but stay deterministic and independent of the thread count; on a CPU without FMA
the compiler does not fuse, so the last bits of a trajectory may differ between machines. The
other flags are not used: ``nnan`` and ``ninf`` would let LLVM drop the tests that stop a run that
blew up, ``nsz`` with them measured no faster, and ``reassoc`` would let the compiler reorder sums,
so that the result would depend on its choices. The neighbour search stays unfused, so that it
agrees with its brute-force oracle on the cut-off to the last bit.

What a cold start compiles, and why the decorators are chosen so (``docs/performance.md``):
a helper marked ``inline="always"`` is inlined by re-running Numba's front end on it at every
call site, and again for each helper it inlines itself; that took about 30 % of the compile.
The scalar pieces of the contact law and of the wall spring are therefore plain compiled
functions, compiled once per signature and inlined by LLVM into the loops that call them (the
same trajectory to the last bit, at the same instruction count). Helpers that take arrays and the
pieces of the total rolling form stay ``inline="always"``: compiled apart, the total form's
products and sums are fused into other FMAs by LLVM and its trajectory changes in the last bits.
Loops that only compiled code calls are compiled without the Python wrapper (:func:`inner_jit`)
and no function gets Numba's C-callable wrapper.

The threading layer is OpenMP when Numba has it: a time step is a few short ``prange`` loops,
and a parallel region costs less to start in OpenMP than in the TBB and workqueue layers. Idle
OpenMP threads wait passively (``OMP_WAIT_POLICY=PASSIVE`` unless the environment says
otherwise): a spinning thread takes a core that, on a machine shared with other processes, the
thread doing the work needs, so two spinning threads on two busy cores run slower than one; a
dedicated machine may gain a little with ``OMP_WAIT_POLICY=ACTIVE``. :func:`set_threads` is the
one way the engine changes the thread count.

Where the machine code goes (:data:`CACHE_DIR`, decided once at import): ``NUMBA_CACHE_DIR`` if
set; else Numba's own choice, ``dem/__pycache__``, when that folder can be written; else
``$XDG_CACHE_HOME/truetriaxial/numba`` (``~/.cache`` without XDG); with neither writable, nothing
is cached (a warning says so: every process compiles again; a shared temporary folder is not
used, since the cache is machine code that would load from wherever another user put it). A
read-only install therefore imports and runs.

Caching caveat (Numba's, not ours): a cached function is invalidated only when ITS source file
changes, yet it embeds the compiled code of the functions it calls (``sphere_contact`` is inlined
into :mod:`dem.kernels`, :mod:`dem.neighbours` is linked into ``advance_kernel``). After editing
``contact.py`` or ``neighbours.py``, delete ``dem/__pycache__/*.nbi`` (or touch ``kernels.py``)
so that the callers are recompiled; a fresh checkout always compiles from scratch.
"""
from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

# read by libgomp when Numba first loads it (lazily, at the first threaded call): set it first
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba  # noqa: E402

PACKAGE = Path(__file__).resolve().parent


def _writable(folder: Path) -> bool:
    """True when ``folder`` exists or can be made, and a file can be created in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def cache_location(environ=os.environ, package: Path = PACKAGE):
    """Where the engine's compiled code is cached: ``"numba"`` (Numba decides: NUMBA_CACHE_DIR, or
    the package's ``__pycache__``), a folder (:class:`~pathlib.Path`) of ours, or None (no
    writable place: nothing is cached)."""
    if environ.get("NUMBA_CACHE_DIR") or _writable(package / "__pycache__"):
        return "numba"
    user_cache = environ.get("XDG_CACHE_HOME") or (os.path.join(environ["HOME"], ".cache") if environ.get("HOME")
                                                   else None)
    if user_cache and _writable(Path(user_cache) / "truetriaxial" / "numba"):
        return Path(user_cache) / "truetriaxial" / "numba"
    return None


CACHE_DIR = cache_location()
if CACHE_DIR is None:
    warnings.warn(f"dem: no writable folder for Numba's cache ({PACKAGE / '__pycache__'} nor the user cache): the "
                  f"engine compiles again in every process; set NUMBA_CACHE_DIR to a writable folder",
                  RuntimeWarning, stacklevel=2)

#: Options shared by every compiled function of the engine. No function is handed to C as a
#: function pointer, so none needs the C-callable wrapper Numba builds besides the Python one
#: (``no_cfunc_wrapper``: a wrapper less to lower, optimise and emit per function).
OPTIONS = dict(cache=CACHE_DIR is not None, nogil=True, fastmath=False, error_model="numpy",
               no_cfunc_wrapper=True)
#: ``fastmath`` of the pair and particle loops: products and sums fused into FMAs, nothing else
FMA = {"contract"}

try:  # prefer OpenMP; Numba falls back on its own if the layer cannot be loaded
    from numba.np.ufunc import omppool  # noqa: F401

    numba.config.THREADING_LAYER = "omp"
except ImportError:  # pragma: no cover - depends on the Numba build
    pass


def _compiled(function, options):
    """``numba.njit(**options)(function)``, its cache in :data:`CACHE_DIR` when that is ours (Numba
    reads its cache folder when the function is decorated, so the setting is scoped to ours)."""
    if not isinstance(CACHE_DIR, Path) or not options.get("cache"):
        return numba.njit(**options)(function)
    previous = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(CACHE_DIR)
    try:
        return numba.njit(**options)(function)
    finally:
        numba.config.CACHE_DIR = previous


def jit(function=None, **extra):
    """Compile ``function`` serially with the engine's options (usable bare or with options)."""
    options = {**OPTIONS, **extra}
    if function is None:
        return lambda f: _compiled(f, options)
    return _compiled(function, options)


def loop_jit(function=None, **extra):
    """:func:`jit` without Numba's reference counting, for a loop over plain arrays that
    allocates nothing: otherwise every array argument of an inlined helper with a branch costs an
    atomic incref and decref per call (they pair up across blocks, where Numba cannot prune them),
    which made up a third of the pair loop's instructions."""
    return jit(function, _nrt=False, **extra)


def inner_jit(function=None, **extra):
    """:func:`loop_jit` for a loop that only compiled code calls: no Python wrapper is built
    (for the named tuples of arrays these loops take it is the dearest part of their compile).
    Called from Python, such a function crashes the interpreter, so its name is private and it
    is never handed to Python code."""
    return loop_jit(function, no_cpython_wrapper=True, **extra)


def pjit(function=None, **extra):
    """Compile ``function`` with ``parallel=True`` so that its ``prange`` loops run threaded."""
    return jit(function, parallel=True, **extra)


prange = numba.prange


@jit(inline="always")
def chunk(c, n_chunks, n):
    """Bounds ``[lo, hi)`` of chunk ``c`` when ``n`` items are split into ``n_chunks`` nearly equal
    consecutive chunks (the work of one thread)."""
    return c * n // n_chunks, (c + 1) * n // n_chunks


def set_threads(n_threads: int | None) -> int:
    """Set the number of threads of the ``prange`` loops (None: all); return the number in use."""
    if n_threads is not None:
        if int(n_threads) < 1 or int(n_threads) > numba.config.NUMBA_NUM_THREADS:
            raise ValueError(f"threads: must be in 1..{numba.config.NUMBA_NUM_THREADS}, got {n_threads!r}")
        numba.set_num_threads(int(n_threads))
    return numba.get_num_threads()
