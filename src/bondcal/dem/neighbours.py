"""Neighbour search with a cell list: every pair of spheres closer than a multiple of their
radius sum, in O(N). The one search of bondcal: the packing generator, the bond list at
formation and the engine's Verlet list (:func:`build_neighbours`) all use it.

The spheres are binned in a regular grid of cubic cells whose edge is at least the largest
possible search distance, so a sphere's partners lie in its own cell or in one of the 26 around
it. Cells are found by sorting the spheres by cell index (a counting sort), so memory is O(N)
and the work is O(N) at fixed density. Written by hand (rather than ``scipy.spatial.cKDTree``)
because the engine rebuilds its Verlet list from compiled code: :func:`pairs_within_nb` is a
numba function that other numba kernels can call.

Pairs come back as an ``(m, 2)`` int64 array of ``i < j``, sorted by ``i`` then ``j``, so the
result depends only on the input, never on the binning.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["pairs_within", "pairs_within_nb", "count_distance_checks", "build_neighbours", "bonded_pairs"]

#: Upper bound on the number of cells, relative to the number of spheres: a sparse, wide cloud
#: gets larger cells instead of a huge, mostly empty grid.
_MAX_CELLS_PER_SPHERE = 8


@nb.njit(cache=True)
def _bin(positions, cutoff):
    """Cell grid of ``positions`` with cell edge >= ``cutoff``.

    Returns the sorted sphere order, the start of each cell in that order (length ncells + 1),
    each sphere's cell coordinates, and the grid shape.
    """
    n = positions.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = positions[:, k].min()
        hi[k] = positions[:, k].max()
    edge = cutoff
    if edge <= 0.0:
        edge = 1e-300
    # Enlarge the cells until the grid has at most _MAX_CELLS_PER_SPHERE * n + 27 cells.
    while True:
        ncell = 1.0
        for k in range(3):
            ncell *= np.floor((hi[k] - lo[k]) / edge) + 1.0
        if ncell <= _MAX_CELLS_PER_SPHERE * n + 27:
            break
        edge *= 1.5
    shape = np.empty(3, np.int64)
    for k in range(3):
        shape[k] = np.int64(np.floor((hi[k] - lo[k]) / edge)) + 1
    coords = np.empty((n, 3), np.int64)
    cell = np.empty(n, np.int64)
    for i in range(n):
        for k in range(3):
            c = np.int64(np.floor((positions[i, k] - lo[k]) / edge))
            if c >= shape[k]:
                c = shape[k] - 1
            coords[i, k] = c
        cell[i] = (coords[i, 0] * shape[1] + coords[i, 1]) * shape[2] + coords[i, 2]
    ncells = shape[0] * shape[1] * shape[2]
    start = np.zeros(ncells + 1, np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(ncells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):  # counting sort, stable: spheres keep their index order inside a cell
        order[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return order, start, coords, shape


@nb.njit(cache=True)
def _scan(positions, radii, factor, skin, out, count_only, capacity):
    """Visit every candidate pair once; write accepted pairs into ``out`` (its first
    ``capacity`` rows) unless ``count_only``.

    Returns (number of accepted pairs, even beyond ``capacity``; number of distance checks).
    """
    n = positions.shape[0]
    if n < 2:
        return 0, 0
    cutoff = 2.0 * factor * radii.max() + skin
    order, start, coords, shape = _bin(positions, cutoff)
    m = 0
    checks = 0
    for i in range(n):
        cx, cy, cz = coords[i, 0], coords[i, 1], coords[i, 2]
        for dx in range(-1, 2):
            x = cx + dx
            if x < 0 or x >= shape[0]:
                continue
            for dy in range(-1, 2):
                y = cy + dy
                if y < 0 or y >= shape[1]:
                    continue
                for dz in range(-1, 2):
                    z = cz + dz
                    if z < 0 or z >= shape[2]:
                        continue
                    c = (x * shape[1] + y) * shape[2] + z
                    for s in range(start[c], start[c + 1]):
                        j = order[s]
                        if j <= i:
                            continue
                        checks += 1
                        d2 = 0.0
                        for k in range(3):
                            e = positions[i, k] - positions[j, k]
                            d2 += e * e
                        reach = factor * (radii[i] + radii[j]) + skin
                        if d2 <= reach * reach:
                            if not count_only and m < capacity:
                                out[m, 0] = i
                                out[m, 1] = j
                            m += 1
    return m, checks


@nb.njit(cache=True)
def pairs_within_nb(positions, radii, factor, skin):
    """Compiled core of :func:`pairs_within`, callable from other numba functions.

    Parameters
    ----------
    positions : float64 array, shape (n, 3)
    radii : float64 array, shape (n,)
    factor, skin : float

    Returns
    -------
    int64 array, shape (m, 2)
        Pairs ``i < j`` with ``|xi - xj| <= factor * (ri + rj) + skin``, sorted by (i, j).
    """
    n = positions.shape[0]
    # One pass into a generous buffer; a second, exactly sized one only if it overflows.
    out = np.empty((8 * n + 16, 2), np.int64)
    m, _ = _scan(positions, radii, factor, skin, out, False, out.shape[0])
    if m > out.shape[0]:
        out = np.empty((m, 2), np.int64)
        _scan(positions, radii, factor, skin, out, False, m)
    # Rows are grouped by i already (outer loop); insertion-sort each short group by j.
    a = 0
    while a < m:
        b = a + 1
        while b < m and out[b, 0] == out[a, 0]:
            b += 1
        for s in range(a + 1, b):
            v = out[s, 1]
            t = s - 1
            while t >= a and out[t, 1] > v:
                out[t + 1, 1] = out[t, 1]
                t -= 1
            out[t + 1, 1] = v
        a = b
    return out[:m].copy()


def _as_arrays(positions, radii):
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    radii = np.ascontiguousarray(radii, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (n, 3), got {positions.shape}")
    if radii.shape != (positions.shape[0],):
        raise ValueError(f"radii must have shape ({positions.shape[0]},), got {radii.shape}")
    return positions, radii


def pairs_within(positions, radii, factor: float = 1.0, *, skin: float = 0.0) -> np.ndarray:
    """All pairs of spheres whose centres are within ``factor`` times their radius sum.

    Parameters
    ----------
    positions : array_like, shape (n, 3)
        Sphere centres (m).
    radii : array_like, shape (n,)
        Sphere radii (m).
    factor : float
        Multiple of the radius sum; ``1`` finds touching or overlapping spheres, the contact
        radius ratio finds the pairs to bond.
    skin : float, keyword-only
        Extra distance added to every reach (m), for a Verlet list with a skin.

    Returns
    -------
    ndarray of int64, shape (m, 2)
        Pairs ``(i, j)`` with ``i < j`` and ``|xi - xj| <= factor * (ri + rj) + skin``,
        sorted by ``i`` then ``j``.
    """
    positions, radii = _as_arrays(positions, radii)
    return pairs_within_nb(positions, radii, float(factor), float(skin))


def count_distance_checks(positions, radii, factor: float = 1.0, *, skin: float = 0.0) -> int:
    """Number of pair distances :func:`pairs_within` computes for this input.

    It measures the cost of the search without timing it: at fixed density it grows like n.
    """
    positions, radii = _as_arrays(positions, radii)
    if positions.shape[0] < 2:
        return 0
    _, checks = _scan(positions, radii, float(factor), float(skin), np.empty((0, 2), np.int64), True, 0)
    return int(checks)


@nb.njit(cache=True)
def build_neighbours(pos, rad, reach, old_nl, old_hist, n_old):
    """The engine's Verlet list: pairs ``i < j`` with centre distance at most ``r_i + r_j + reach``,
    sorted by ``(i, j)`` (:func:`pairs_within_nb`), with the pair table carried over.

    The pair table row of every pair present in the old list (``old_nl[:n_old]``) is carried over
    by key: all ``old_hist.shape[1]`` columns (the tangential spring, and with contact-lifecycle
    bonds the bond's status and state, :data:`bondcal.dem.bond.PAIR_COLS`), so contact history
    survives a rebuild. Spheres that blew up (non-finite positions) give an empty list.

    Returns
    -------
    nl : int64 (count, 2), hist : float64 (count, old_hist.shape[1]), count : int
    """
    n = pos.shape[0]
    ncol = old_hist.shape[1]
    for i in range(n):
        if not (math.isfinite(pos[i, 0]) and math.isfinite(pos[i, 1]) and math.isfinite(pos[i, 2])):
            return np.zeros((1, 2), np.int64), np.zeros((1, ncol)), 0
    nl = pairs_within_nb(pos, rad, 1.0, reach)
    count = nl.shape[0]
    hist = np.zeros((max(count, 1), ncol))
    p = 0
    for k in range(count):
        key = nl[k, 0] * n + nl[k, 1]
        while p < n_old and old_nl[p, 0] * n + old_nl[p, 1] < key:
            p += 1
        if p < n_old and old_nl[p, 0] * n + old_nl[p, 1] == key:
            for c in range(ncol):
                hist[k, c] = old_hist[p, c]
    if count == 0:
        return np.zeros((1, 2), np.int64), hist, 0
    return nl, hist, count


@nb.njit(cache=True)
def bonded_pairs(pos, rad, ratio):
    """Pairs ``i < j`` whose contact spheres (radius ``ratio * r``) overlap or touch: the bonds
    formed at formation."""
    return pairs_within_nb(pos, rad, ratio, 0.0)


from .cache import tolerate_unwritable_cache  # noqa: E402 (after the kernels it wraps)

tolerate_unwritable_cache(globals())
