"""Force-travel curves on a common travel grid: the mean of the measured repeats, and the packing
band of a run from its ensemble members' curves.

The grid runs from 0 to the shortest curve's last travel (every curve covers all of it), in
:data:`GRID_SAMPLES` equal steps; each curve is interpolated linearly onto it, its travel made
non-decreasing first (the running maximum: a tester's jitter never runs the platen back). The
measured curves come from first contact (the detector's), so the mean is the mean force at the same
travel from contact. A run's members are stored in its NPZ as ``member_travel_m_<k>`` and
``member_force_top_N_<k>`` (k = 0, 1, ...); the band is their minimum and maximum at each travel.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

import numpy as np

#: Points of the common travel grid.
GRID_SAMPLES = 400
_MEMBER = re.compile(r"member_travel_m_(\d+)$")


def common_grid_m(travels_m: Sequence[np.ndarray], n: int = GRID_SAMPLES) -> np.ndarray | None:
    """Travel grid (m) from 0 to the least last travel of ``travels_m``; None when that is not > 0."""
    ends = [float(np.max(np.asarray(x, float))) for x in travels_m if np.size(x)]
    if not ends or len(ends) < len(travels_m) or min(ends) <= 0 or not np.isfinite(min(ends)):
        return None
    return np.linspace(0.0, min(ends), n)


def on_grid(travel_m: np.ndarray, force_N: np.ndarray, grid_m: np.ndarray) -> np.ndarray:
    """Force (N) of one curve at the travels ``grid_m`` (linear; travel as its running maximum)."""
    x = np.maximum.accumulate(np.asarray(travel_m, float))
    return np.interp(grid_m, x, np.asarray(force_N, float))


def mean_curve(curves: Sequence[tuple[np.ndarray, np.ndarray]],
               n: int = GRID_SAMPLES) -> tuple[np.ndarray, np.ndarray] | None:
    """Mean force of the curves ``(travel_m, force_N)`` on their common grid: ``(grid_m, mean_N)``.

    None without curves or when one of them has no travel past 0.
    """
    grid = common_grid_m([c[0] for c in curves], n)
    if grid is None:
        return None
    return grid, np.mean([on_grid(x, f, grid) for x, f in curves], axis=0)


def member_curves(stored: Mapping[str, np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The ensemble members' curves ``(travel_m, force_top_N)`` of a run's NPZ arrays, by member index."""
    ks = sorted(int(m.group(1)) for m in map(_MEMBER.match, stored) if m)
    return [(np.asarray(stored[f"member_travel_m_{k}"], float), np.asarray(stored[f"member_force_top_N_{k}"], float))
            for k in ks if f"member_force_top_N_{k}" in stored]


def packing_band(stored: Mapping[str, np.ndarray],
                 n: int = GRID_SAMPLES) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """Minimum and maximum force over a run's ensemble members: ``(grid_m, low_N, high_N, members)``.

    None when the NPZ holds fewer than two members (a single packing has no band).
    """
    members = member_curves(stored)
    grid = common_grid_m([x for x, _ in members], n) if len(members) >= 2 else None
    if grid is None:
        return None
    f = np.array([on_grid(x, y, grid) for x, y in members])
    return grid, f.min(axis=0), f.max(axis=0), len(members)
