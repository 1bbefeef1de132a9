"""O(N) neighbour search: a cell grid feeding a Verlet list with a skin, and its brute-force oracle.

The list is built serially: a rebuild comes every few hundred steps and costs under 1 % of them
(``benchmarks/dem_step_profile.py``), so threads would gain nothing worth a parallel build's
compile time.

The contract: :func:`build_verlet` returns every pair (i < j) whose surfaces are closer than
``skin`` (``d < R_i + R_j + skin``), sorted by (i, j), as a CSR structure (``ptr``, ``pair_j``)
plus the explicit ``pair_i``; the contact history of pairs present in the previous list is copied
over, matched by the particle pair (so history survives rebuilds); new pairs start with zero
history. The list stays valid (no contact can be missed) while, for every particle, the
displacement since the build plus the radius growth since the build is below ``skin / 2``:
:func:`needs_rebuild` tests exactly that.

:func:`transposed_index` gives, for each particle j, the pairs in which it is the second member,
so that forces are gathered per particle without write conflicts between threads.

:func:`brute_force_pairs` is the O(N²) oracle the tests compare against.
"""
from __future__ import annotations

import math

import numpy as np

from .contact import HIST_SIZE, OUT_SIZE
from .jit import inner_jit, jit

#: The grid never has more cells than this multiple of the particle count (memory bound).
MAX_CELLS_PER_PARTICLE = 8


@jit
def cell_grid(pos, cell_size):
    """Bin particles into a regular grid of cells at least ``cell_size`` wide.

    Returns
    -------
    lo : (3,) float64, m, lower corner of the grid (the particles' bounding box)
    width : (3,) float64, m, cell widths (≥ ``cell_size`` unless an axis has one cell)
    nc : (3,) int64, cells per axis
    cell_of : (N,) int64, linear cell index of each particle
    cell_start : (n_cells + 1,) int64 and cell_list : (N,) int64, particles of each cell (CSR)
    """
    n = pos.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = pos[0, a]
        hi[a] = pos[0, a]
    for p in range(n):
        for a in range(3):
            x = pos[p, a]
            if not math.isfinite(x):
                raise ValueError("pos: non-finite particle position (the simulation blew up)")
            if x < lo[a]:
                lo[a] = x
            if x > hi[a]:
                hi[a] = x
    nc = np.empty(3, dtype=np.int64)
    width = np.empty(3)
    for a in range(3):
        span = hi[a] - lo[a]
        nc[a] = max(1, int(min(span / cell_size, 1e6)))  # escaped particles must not overflow
    while nc[0] * nc[1] * nc[2] > MAX_CELLS_PER_PARTICLE * n + 27:
        for a in range(3):
            nc[a] = max(1, nc[a] // 2)
    for a in range(3):
        span = hi[a] - lo[a]
        width[a] = span / nc[a] if span > 0.0 else 1.0
    n_cells = nc[0] * nc[1] * nc[2]
    cell_of = np.empty(n, dtype=np.int64)
    counts = np.zeros(n_cells + 1, dtype=np.int64)
    for p in range(n):
        cx = min(int((pos[p, 0] - lo[0]) / width[0]), nc[0] - 1)
        cy = min(int((pos[p, 1] - lo[1]) / width[1]), nc[1] - 1)
        cz = min(int((pos[p, 2] - lo[2]) / width[2]), nc[2] - 1)
        c = (cx * nc[1] + cy) * nc[2] + cz
        cell_of[p] = c
        counts[c + 1] += 1
    for c in range(n_cells):
        counts[c + 1] += counts[c]
    cell_start = counts.copy()
    fill = counts[:-1].copy()
    cell_list = np.empty(n, dtype=np.int64)
    for p in range(n):
        c = cell_of[p]
        cell_list[fill[c]] = p
        fill[c] += 1
    return lo, width, nc, cell_of, cell_start, cell_list


@inner_jit
def _scan_pairs(pos, radius, skin, nc, cell_of, cell_start, cell_list, ptr, pair_j, count_only):
    """Count (count_only) or fill the neighbours j > i of every i from the 27 surrounding cells."""
    n = pos.shape[0]
    for i in range(n):
        c = cell_of[i]
        cz = c % nc[2]
        cy = (c // nc[2]) % nc[1]
        cx = c // (nc[1] * nc[2])
        ri = radius[i]
        xi = pos[i, 0]
        yi = pos[i, 1]
        zi = pos[i, 2]
        slot = ptr[i]
        found = 0
        for ax in range(max(cx - 1, 0), min(cx + 2, nc[0])):
            for ay in range(max(cy - 1, 0), min(cy + 2, nc[1])):
                for az in range(max(cz - 1, 0), min(cz + 2, nc[2])):
                    cc = (ax * nc[1] + ay) * nc[2] + az
                    for q in range(cell_start[cc], cell_start[cc + 1]):
                        j = cell_list[q]
                        if j <= i:
                            continue
                        cut = ri + radius[j] + skin
                        dx = pos[j, 0] - xi
                        dy = pos[j, 1] - yi
                        dz = pos[j, 2] - zi
                        if dx * dx + dy * dy + dz * dz < cut * cut:
                            if not count_only:
                                pair_j[slot + found] = j
                            found += 1
        if count_only:
            ptr[i + 1] = found
        else:
            # insertion sort of the short segment: pairs sorted by (i, j) make the list canonical
            for a in range(slot + 1, slot + found):
                v = pair_j[a]
                b = a - 1
                while b >= slot and pair_j[b] > v:
                    pair_j[b + 1] = pair_j[b]
                    b -= 1
                pair_j[b + 1] = v


@inner_jit
def _carry_history(ptr, pair_j, old_ptr, old_j, old_hist, pair_i, hist):
    """Copy the history of each pair (i, j) found in the old list; zero for new pairs."""
    n = ptr.shape[0] - 1
    for i in range(n):
        start = old_ptr[i]
        stop = old_ptr[i + 1]
        for k in range(ptr[i], ptr[i + 1]):
            pair_i[k] = i
            j = pair_j[k]
            found = -1
            for q in range(start, stop):  # both segments sorted: a forward scan suffices
                if old_j[q] == j:
                    found = q
                    start = q + 1
                    break
                if old_j[q] > j:
                    start = q
                    break
            if found >= 0:
                for h in range(HIST_SIZE):
                    hist[k, h] = old_hist[found, h]
            else:
                for h in range(HIST_SIZE):
                    hist[k, h] = 0.0


@jit
def build_verlet(pos, radius, skin, old_ptr, old_j, old_hist):
    """Build the Verlet list of pairs closer than ``skin`` and carry the contact history over.

    Parameters
    ----------
    pos : (N, 3) float64, m
    radius : (N,) float64, m
    skin : float, m, extra distance kept in the list
    old_ptr : (N + 1,) int64, old_j : (M_old,) int64, old_hist : (M_old, 10) float64
        The previous list and history (``old_ptr`` all zero for none).

    Returns
    -------
    ptr : (N + 1,) int64, pair_i, pair_j : (M,) int64, hist : (M, 10) float64,
    out : (M, 9) float64 (zero)
    """
    n = pos.shape[0]
    r_max = 0.0
    for p in range(n):
        r_max = max(r_max, radius[p])
    lo, width, nc, cell_of, cell_start, cell_list = cell_grid(pos, 2.0 * r_max + skin)
    ptr = np.zeros(n + 1, dtype=np.int64)
    dummy = np.empty(0, dtype=np.int64)
    # np.bool_: a literal True/False would compile _scan_pairs twice
    _scan_pairs(pos, radius, skin, nc, cell_of, cell_start, cell_list, ptr, dummy, np.bool_(True))
    for p in range(n):
        ptr[p + 1] += ptr[p]
    m = ptr[n]
    pair_j = np.empty(m, dtype=np.int64)
    pair_i = np.empty(m, dtype=np.int64)
    hist = np.empty((m, HIST_SIZE))
    _scan_pairs(pos, radius, skin, nc, cell_of, cell_start, cell_list, ptr, pair_j, np.bool_(False))
    _carry_history(ptr, pair_j, old_ptr, old_j, old_hist, pair_i, hist)
    out = np.zeros((m, OUT_SIZE))
    return ptr, pair_i, pair_j, hist, out


@jit
def transposed_index(pair_j, n):
    """For each particle, the pairs in which it is the second member (CSR: ``jptr``, ``jlist``),
    in increasing pair order."""
    m = pair_j.shape[0]
    jptr = np.zeros(n + 1, dtype=np.int64)
    for k in range(m):
        jptr[pair_j[k] + 1] += 1
    for p in range(n):
        jptr[p + 1] += jptr[p]
    fill = jptr[:-1].copy()
    jlist = np.empty(m, dtype=np.int64)
    for k in range(m):
        j = pair_j[k]
        jlist[fill[j]] = k
        fill[j] += 1
    return jptr, jlist


@jit(inline="always")
def moved_too_far(p, pos, radius, pos_built, radius_built, half_skin):
    """True when particle p moved plus grew by half the skin or more since the list was built
    (or its position is NaN)."""
    grow = radius[p] - radius_built[p]
    dx = pos[p, 0] - pos_built[p, 0]
    dy = pos[p, 1] - pos_built[p, 1]
    dz = pos[p, 2] - pos_built[p, 2]
    reach = half_skin - max(grow, 0.0)
    return reach <= 0.0 or not dx * dx + dy * dy + dz * dz < reach * reach


@jit
def needs_rebuild(pos, radius, pos_built, radius_built, skin):
    """True when some particle moved (plus grew) by half the skin or more since the build."""
    half = 0.5 * skin
    for p in range(pos.shape[0]):
        if moved_too_far(p, pos, radius, pos_built, radius_built, half):
            return True
    return False


def brute_force_pairs(pos: np.ndarray, radius: np.ndarray, skin: float) -> np.ndarray:
    """Oracle: all pairs (i < j) with d < R_i + R_j + skin by the O(N²) search, shape (M, 2), sorted."""
    pos = np.asarray(pos, dtype=float)
    radius = np.asarray(radius, dtype=float)
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    cut = radius[:, None] + radius[None, :] + skin
    i, j = np.nonzero(np.triu(d < cut, k=1))
    return np.stack([i, j], axis=1)
