"""The granule as fraction spheres: a dense packing inside a sphere or an ellipsoid.

A :class:`Packing` is the sphere centres and radii (m) of one granule, centred at the origin
with the loading axis along z. It is either generated (:func:`generate_packing`, reproducible bit
for bit from its seed) or loaded from a CSV file ``x,y,z,r`` in metres
(:func:`load_packing_csv`), e.g. one exported from another DEM program. Its
:attr:`Packing.sha256` hashes the exact float64 values, so the same packing written with
:func:`save_packing_csv` and read back has the same hash; engines put that hash in their
settings key.

Overlap tolerance. Packings may contain tiny overlaps left by the generator or by the program
that wrote the file: two spheres may overlap by at most :data:`OVERLAP_TOLERANCE` times the mean
radius (1e-3, i.e. 0.25 um for the paper's 0.25 mm spheres, far below the overlaps a compression
produces); a sphere may cross the container wall by as much. A file with larger overlaps is
refused, naming the pair.

The generator
-------------
1. The number of spheres is chosen from a target solid fraction, by default just below the
   jamming fraction of the container (:func:`expected_fraction`: 0.56 for the paper's granule of
   0.25 mm spheres, about 0.61 for 32,000 spheres).
2. Radii are drawn uniformly in ``r (1 +/- polydispersity)``; centres uniformly in the container.
3. The overlaps are removed by minimising the elastic energy of soft spheres
   ``sum 1/2 overlap^2`` (pairs and wall) with FIRE (Bitzek et al. 2006), a "force-biased"
   packing in the sense of Mościński & Bargieł, using a cell-list Verlet list with a skin.
   The spheres are slightly inflated during the minimisation so that, once at rest, the true
   spheres are separated or touch within the tolerance.
4. If the minimisation stalls (the target was above the jamming density), the most overlapped
   spheres are removed and the minimisation resumes; the container is never resized.
Everything runs in numba (serial, no fast-math) from one ``numpy.random.PCG64`` stream, so the
same parameters and seed give the same bytes on every run.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np

from ..core.errors import ConfigError, InputFileError, check_number
from .budget import check_granule_geometry, check_sphere_count
from .neighbours import pairs_within, pairs_within_nb

__all__ = [
    "OVERLAP_TOLERANCE",
    "Packing",
    "generate_packing",
    "packing_from_model",
    "save_packing_csv",
    "load_packing_csv",
    "solid_fraction",
    "container_volume",
    "z_extent",
    "check_packing",
]

#: Largest allowed overlap between two spheres, and of a sphere across the wall, as a fraction
#: of the mean radius.
OVERLAP_TOLERANCE = 1e-3

_COLUMNS = ("x", "y", "z", "r")


@dataclass(frozen=True, eq=False)
class Packing:
    """Fraction spheres of one granule.

    Attributes
    ----------
    positions : ndarray of float64, shape (n, 3)
        Sphere centres (m); the granule is centred at the origin, loading axis z.
    radii : ndarray of float64, shape (n,)
        Sphere radii (m).
    source : str
        Where it came from: ``"generated: ..."`` with the parameters, or the CSV path.
    shape : str
        ``"sphere"``, ``"ellipsoid"`` or ``"file"``.
    axes : tuple of float
        Container lengths along x, y, z (m) for generated packings (the diameter three times for
        a sphere); for a file, the bounding box of the spheres.
    """

    positions: np.ndarray
    radii: np.ndarray
    source: str = ""
    shape: str = "file"
    axes: tuple[float, float, float] = field(default=(math.nan, math.nan, math.nan))

    def __post_init__(self) -> None:
        pos = np.ascontiguousarray(self.positions, dtype=np.float64)
        rad = np.ascontiguousarray(self.radii, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions must have shape (n, 3), got {pos.shape}")
        if rad.shape != (pos.shape[0],):
            raise ValueError(f"radii must have shape ({pos.shape[0]},), got {rad.shape}")
        pos.setflags(write=False)
        rad.setflags(write=False)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "radii", rad)
        object.__setattr__(self, "axes", tuple(float(a) for a in self.axes))

    @property
    def n(self) -> int:
        """Number of spheres."""
        return int(self.radii.shape[0])

    @property
    def sha256(self) -> str:
        """SHA-256 of the exact float64 bytes of ``x, y, z, r`` (little endian, row by row)."""
        data = np.column_stack([self.positions, self.radii]).astype("<f8")
        return hashlib.sha256(np.ascontiguousarray(data).tobytes()).hexdigest()

    @property
    def mean_radius(self) -> float:
        """Mean sphere radius (m)."""
        return float(self.radii.mean()) if self.n else math.nan

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Packing):
            return NotImplemented
        return self.sha256 == other.sha256

    def __hash__(self) -> int:
        return hash(self.sha256)


# --- geometry --------------------------------------------------------------------------------


def container_volume(packing: Packing) -> float:
    """Volume of the container (m^3): the sphere or ellipsoid it was generated in.

    For a packing loaded from a file the container is unknown; the volume of the smallest
    origin-centred sphere that holds every fraction sphere is used.
    """
    if packing.shape in ("sphere", "ellipsoid"):
        ax, ay, az = packing.axes
        return math.pi / 6.0 * ax * ay * az
    if packing.n == 0:
        return math.nan
    reach = float(np.max(np.linalg.norm(packing.positions, axis=1) + packing.radii))
    return 4.0 / 3.0 * math.pi * reach**3


def solid_fraction(packing: Packing, volume_m3: float | None = None) -> float:
    """Volume of the spheres over the container volume (overlaps counted twice; they are tiny).

    Parameters
    ----------
    packing : Packing
    volume_m3 : float, optional
        Container volume (m^3); default :func:`container_volume`.
    """
    volume = container_volume(packing) if volume_m3 is None else volume_m3
    return float(4.0 / 3.0 * math.pi * np.sum(packing.radii**3) / volume)


def z_extent(packing: Packing) -> tuple[float, float]:
    """Lowest and highest point of the granule along the loading axis z (m).

    The platens start just outside these: the bottom one touching ``z_min``, the top one at
    ``z_max`` plus the initial gap.
    """
    z = packing.positions[:, 2]
    return float(np.min(z - packing.radii)), float(np.max(z + packing.radii))


# --- validation ------------------------------------------------------------------------------


def largest_overlap(positions: np.ndarray, radii: np.ndarray) -> tuple[float, int, int]:
    """Largest overlap ``ri + rj - |xi - xj|`` (m) and its pair; ``(0, -1, -1)`` if none."""
    pairs = pairs_within(positions, radii, 1.0)
    if len(pairs) == 0:
        return 0.0, -1, -1
    i, j = pairs[:, 0], pairs[:, 1]
    overlap = radii[i] + radii[j] - np.linalg.norm(positions[i] - positions[j], axis=1)
    k = int(np.argmax(overlap))
    return float(overlap[k]), int(i[k]), int(j[k])


def check_packing(packing: Packing, where: str | None = None, line_numbers=None) -> None:
    """Refuse a packing whose spheres overlap by more than the tolerance.

    Parameters
    ----------
    where : str, optional
        Name of the packing for the message (default its source).
    line_numbers : sequence of int, optional
        File line of each sphere, for the message (default: sphere indices).

    Raises
    ------
    InputFileError
        Naming the pair and the overlap.
    """
    where = where or packing.source or "the packing"
    if packing.n == 0:
        raise InputFileError(f"{where}: the packing has no spheres.")
    tol = OVERLAP_TOLERANCE * packing.mean_radius
    overlap, i, j = largest_overlap(packing.positions, packing.radii)
    if overlap > tol:
        pair = (f"spheres on lines {line_numbers[i]} and {line_numbers[j]}" if line_numbers is not None
                else f"spheres {i} and {j}")
        raise InputFileError(
            f"{where}: {pair} overlap by {overlap:.3g} m "
            f"({overlap / packing.mean_radius:.3g} of the mean radius); at most "
            f"{OVERLAP_TOLERANCE:g} of the mean radius ({tol:.3g} m) is allowed."
        )


# --- CSV -------------------------------------------------------------------------------------


def save_packing_csv(packing: Packing, path: str | os.PathLike) -> Path:
    """Write ``x,y,z,r`` (m), one sphere a row, with 17 significant digits.

    17 digits round-trip float64 exactly, so :func:`load_packing_csv` gives back the same
    :attr:`Packing.sha256`.

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    data = np.column_stack([packing.positions, packing.radii])
    tmp = path.with_name(path.name + ".tmp")
    np.savetxt(tmp, data, fmt="%.17g", delimiter=",", header=",".join(_COLUMNS), comments="")
    os.replace(tmp, path)
    return path


_HEADER_CELL = re.compile(r"^\s*([a-z]+)\s*(?:[\(\[]\s*([a-zµ]+)\s*[\)\]]|_([a-zµ]+))?\s*$")
_NAMES = {"x": "x", "y": "y", "z": "z", "r": "r", "radius": "r", "rad": "r", "d": "d", "diameter": "d"}
_UNITS = {"": 1.0, "m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6}
#: Largest granule extent accepted (m): a bigger one is almost surely a file in mm.
_MAX_EXTENT_M = 1.0


def _split(line: str, delimiter: str | None) -> list[str]:
    if delimiter is None:
        return line.split()
    return next(csv.reader([line], delimiter=delimiter))


def _parse_header(cells: list[str], path: Path) -> dict[str, tuple[int, float]]:
    """Column name -> (index, metres per file unit), for x, y, z and r (or d)."""
    found: dict[str, tuple[int, float]] = {}
    for idx, cell in enumerate(cells):
        m = _HEADER_CELL.match(cell.strip().lower())
        if not m or m.group(1) not in _NAMES:
            continue
        unit = m.group(2) or m.group(3) or ""
        if unit not in _UNITS:
            raise InputFileError(f"{path}: unknown unit '{unit}' in header cell {cell.strip()!r}; "
                                 f"use m, mm or um.")
        found.setdefault(_NAMES[m.group(1)], (idx, _UNITS[unit]))
    if "r" not in found and "d" in found:
        idx, scale = found["d"]
        found["r"] = (idx, scale / 2.0)
    missing = [c for c in _COLUMNS if c not in found]
    if missing:
        raise InputFileError(
            f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} in the "
            f"header (found: {', '.join(c.strip() for c in cells) or 'nothing'}); expected x,y,z,r in "
            f"metres (or units in the header, e.g. 'x (mm)')."
        )
    return {c: found[c] for c in _COLUMNS}


def load_packing_csv(path: str | os.PathLike, *, check_overlaps: bool = True) -> Packing:
    """Read a packing from a CSV file with columns ``x, y, z, r`` in metres.

    For files written by other programs: the delimiter may be a comma, semicolon, tab or
    spaces; lines starting with ``#`` are comments; column names are matched without case, may
    carry a unit (``x (mm)``, ``r [um]``, ``x_mm``; metres by default), ``radius`` may stand for
    ``r`` and a ``d``/``diameter`` column for it; other columns are ignored. The spheres are kept
    where the file puts them (the engine places the platens from :func:`z_extent`).

    Raises
    ------
    InputFileError
        One line naming the file, the line (the header's number included) and the value, for a
        missing file or column, an empty file, a cell that is not a number, NaN or infinity, a
        radius that is not positive, a granule larger than 1 m (a file in mm read as metres), or
        two spheres overlapping by more than the tolerance.
    """
    from ..limits import read_input_text

    path = Path(path)
    try:  # a regular file of at most max_data_bytes
        text = read_input_text(path, "packing file", encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputFileError(f"{path}: packing file not found.") from None
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputFileError(f"{path}: the packing file is empty; expected a header x,y,z,r.")
    header_line = lines[0][1]
    delimiter = next((d for d in (",", ";", "\t") if d in header_line), None)
    columns = _parse_header(_split(header_line, delimiter), path)
    body = lines[1:]
    if not body:
        raise InputFileError(f"{path}: the packing file has a header but no spheres.")
    data = np.empty((len(body), 4))
    for n, (lineno, line) in enumerate(body):
        row = _split(line, delimiter)
        for k, col in enumerate(_COLUMNS):
            idx, scale = columns[col]
            cell = row[idx].strip() if idx < len(row) else ""
            try:
                value = float(cell)
            except ValueError:
                shown = repr(cell) if cell else "an empty cell"
                raise InputFileError(f"{path}, line {lineno}, column '{col}': {shown} is not a number.") from None
            if not math.isfinite(value):
                raise InputFileError(f"{path}, line {lineno}, column '{col}': value {cell} is not finite.")
            if col == "r" and value <= 0.0:
                raise InputFileError(f"{path}, line {lineno}, column 'r': radius {cell} must be positive.")
            data[n, k] = value * scale
    lo = data[:, :3] - data[:, 3:]
    hi = data[:, :3] + data[:, 3:]
    extent = hi.max(axis=0) - lo.min(axis=0)
    if extent.max() > _MAX_EXTENT_M:
        raise InputFileError(
            f"{path}: the granule is {extent.max():.4g} m across; values are read as metres, so give "
            f"the unit in the header if they are not (e.g. 'x (mm)')."
        )
    packing = Packing(data[:, :3], data[:, 3], source=str(path), shape="file", axes=tuple(float(v) for v in extent))
    if check_overlaps:
        check_packing(packing, str(path), line_numbers=[ln for ln, _ in body])
    return packing


# --- generator -------------------------------------------------------------------------------

#: Changes whenever the generator would give other bytes for the same parameters (cache key).
GENERATOR_VERSION = 1
#: Random close packing of slightly polydisperse spheres, far from any wall.
BULK_FRACTION = 0.64
#: Loss of jamming fraction per unit of (container surface x mean radius / volume); measured.
WALL_DILUTION = 0.28
#: How far below the estimated jamming fraction the generator aims.
JAMMING_MARGIN = 0.012
#: Inflation of the radii during the minimisation (relative): the true spheres end separated.
_INFLATION = 1e-3


@nb.njit(cache=True)
def _ellipsoid_surface_point(y, semi):
    """Signed distance from ``y`` to the ellipsoid ``sum (q/semi)^2 = 1`` (positive inside) and
    the outward normal at the closest point ``q``.

    Solves ``F(t) = sum (semi_k y_k / (t + semi_k^2))^2 - 1 = 0`` for the Lagrange multiplier
    ``t`` (Eberly, "Distance from a point to an ellipse, an ellipsoid, or a hyperellipsoid"),
    Newton's method kept inside a bisection bracket. ``F`` decreases on ``t > -min(semi)^2``;
    the root is unique there for the points near the surface that are asked for.
    """
    amin2 = semi.min() ** 2
    amax2 = semi.max() ** 2
    g = 0.0
    ynorm = 0.0
    for k in range(3):
        g += (y[k] / semi[k]) ** 2
        ynorm += y[k] * y[k]
    g = math.sqrt(g)
    if g < 1.0:
        lo = -amin2 * (1.0 - 1e-15)
        hi = 0.0
    else:
        lo = 0.0
        hi = semi.max() * math.sqrt(ynorm) + 1e-300
    t = (g - 1.0) * amin2  # exact for a sphere
    if t <= lo or t >= hi:
        t = 0.5 * (lo + hi)
    for _ in range(100):
        f = -1.0
        df = 0.0
        for k in range(3):
            u = semi[k] * y[k] / (t + semi[k] ** 2)
            f += u * u
            df -= 2.0 * u * u / (t + semi[k] ** 2)
        if f > 0.0:
            lo = t
        else:
            hi = t
        tn = t - f / df if df < 0.0 else 0.5 * (lo + hi)
        if not (lo < tn < hi):
            tn = 0.5 * (lo + hi)
        done = abs(tn - t) <= 1e-15 * amax2
        t = tn
        if done or hi - lo <= 1e-15 * amax2:
            break
    # Signed distance along the outward normal n at the closest point q: (q - y) . n.
    q0 = semi[0] ** 2 * y[0] / (t + semi[0] ** 2)
    q1 = semi[1] ** 2 * y[1] / (t + semi[1] ** 2)
    q2 = semi[2] ** 2 * y[2] / (t + semi[2] ** 2)
    n0 = q0 / semi[0] ** 2
    n1 = q1 / semi[1] ** 2
    n2 = q2 / semi[2] ** 2
    s = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    n0 /= s
    n1 /= s
    n2 /= s
    depth = (q0 - y[0]) * n0 + (q1 - y[1]) * n1 + (q2 - y[2]) * n2
    return depth, n0, n1, n2


@nb.njit(cache=True)
def _wall_gap(x, r, semi, is_sphere):
    """Signed distance from the sphere's surface to the wall (negative: it crosses the wall)
    and the outward wall normal (nx, ny, nz)."""
    if is_sphere:
        d = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
        if d > 0.0:
            return semi[0] - d - r, x[0] / d, x[1] / d, x[2] / d
        return semi[0] - r, 0.0, 0.0, 1.0
    g = 0.0
    for k in range(3):
        g += (x[k] / semi[k]) ** 2
    g = math.sqrt(g)
    lower = (1.0 - g) * semi.min()  # the distance to the surface is at least this (inside)
    if lower > r:
        return lower - r, 0.0, 0.0, 1.0  # clear of the wall: only the sign is used
    depth, n0, n1, n2 = _ellipsoid_surface_point(x, semi)
    return depth - r, n0, n1, n2


@nb.njit(cache=True, inline="always")
def _pair_overlap(pos, rad, pairs, p):
    """Spheres ``i, j`` of the pair ``pairs[p]``, their centre distance ``d`` and radii's sum
    (units of the caller, here the mean radius); ``d`` is -1 when they do not overlap."""
    i = pairs[p, 0]
    j = pairs[p, 1]
    d2 = 0.0
    for k in range(3):
        d2 += (pos[i, k] - pos[j, k]) ** 2
    reach = rad[i] + rad[j]
    if d2 >= reach * reach:
        return i, j, -1.0, reach
    return i, j, math.sqrt(d2), reach


@nb.njit(cache=True)
def _forces(pos, rad, pairs, semi, is_sphere, force, per_sphere):
    """Soft-sphere forces (stiffness 1) into ``force``; overlap per sphere into ``per_sphere``.

    Returns the largest pair overlap or wall crossing.
    """
    n = pos.shape[0]
    force[:] = 0.0
    per_sphere[:] = 0.0
    worst = 0.0
    for p in range(pairs.shape[0]):
        i, j, d, reach = _pair_overlap(pos, rad, pairs, p)
        if d < 0.0:
            continue
        delta = reach - d
        if delta > worst:
            worst = delta
        per_sphere[i] += delta
        per_sphere[j] += delta
        if d > 0.0:
            for k in range(3):
                f = delta * (pos[i, k] - pos[j, k]) / d
                force[i, k] += f
                force[j, k] -= f
        else:  # coincident centres: separate along z, deterministically
            force[i, 2] += delta
            force[j, 2] -= delta
    for i in range(n):
        gap, n0, n1, n2 = _wall_gap(pos[i], rad[i], semi, is_sphere)
        if gap < 0.0:  # pushed inward, along minus the outward normal
            if -gap > worst:
                worst = -gap
            per_sphere[i] -= gap
            force[i, 0] += gap * n0
            force[i, 1] += gap * n1
            force[i, 2] += gap * n2
    return worst


@nb.njit(cache=True, inline="always")
def _fire_step(pos, vel, force, ref, dt, dtmax, dtmin, alpha, alpha0, npos, skin):
    """One FIRE step (Bitzek et al. 2006) on the forces ``force`` of the current positions: the
    velocity mixing and time-step adaptation, then an explicit Euler step (unit masses) of
    ``vel`` and ``pos`` in place. Shared by :func:`_fire` and :func:`_hertz_mould_fire`.

    Parameters
    ----------
    pos, vel, force, ref : ndarray of float64, shape (n, 3)
        Positions, velocities and forces (units of the caller: lengths in the mean radius), and
        the positions at the last Verlet-list build.
    dt, dtmax, dtmin : float
        Current, largest and smallest time step; ``dt`` grows by 1.1 after five steps downhill
        (at most ``dtmax``) and halves on an uphill step (at least ``dtmin``; 0: no floor).
    alpha, alpha0 : float
        Current and initial FIRE mixing factor.
    npos : int
        Steps downhill in a row.
    skin : float
        Verlet skin: the list is stale once a sphere moved more than half of it.

    Returns
    -------
    dt, alpha, npos
        The updated step state.
    stale : bool
        Whether a sphere moved more than ``skin / 2`` since ``ref`` (rebuild the list).
    """
    n = pos.shape[0]
    power = 0.0
    vn = 0.0
    fn = 0.0
    for i in range(n):
        for k in range(3):
            power += force[i, k] * vel[i, k]
            vn += vel[i, k] ** 2
            fn += force[i, k] ** 2
    if power > 0.0:
        vn = math.sqrt(vn)
        fn = math.sqrt(fn)
        scale = alpha * vn / fn if fn > 0.0 else 0.0
        for i in range(n):
            for k in range(3):
                vel[i, k] = (1.0 - alpha) * vel[i, k] + scale * force[i, k]
        npos += 1
        if npos > 5:
            dt = min(dt * 1.1, dtmax)
            alpha *= 0.99
    else:
        npos = 0
        dt *= 0.5
        if dt < dtmin:
            dt = dtmin
        alpha = alpha0
        for i in range(n):
            for k in range(3):
                pos[i, k] -= 0.5 * dt * vel[i, k]
                vel[i, k] = 0.0
    moved = 0.0
    for i in range(n):
        d2 = 0.0
        for k in range(3):
            vel[i, k] += dt * force[i, k]
            pos[i, k] += dt * vel[i, k]
            d2 += (pos[i, k] - ref[i, k]) ** 2
        if d2 > moved:
            moved = d2
    return dt, alpha, npos, math.sqrt(moved) > 0.5 * skin


@nb.njit(cache=True)
def _fire(pos, rad, semi, is_sphere, tol, max_steps, skin):
    """Minimise the soft-sphere energy with FIRE until every overlap is below ``tol``.

    Lengths are in units of the mean radius, mass and stiffness 1. Returns
    (converged, steps, largest overlap, overlap per sphere, Verlet-list rebuilds).
    """
    n = pos.shape[0]
    vel = np.zeros((n, 3))
    force = np.zeros((n, 3))
    per_sphere = np.zeros(n)
    pairs = pairs_within_nb(pos, rad, 1.0, skin)
    ref = pos.copy()
    worst = _forces(pos, rad, pairs, semi, is_sphere, force, per_sphere)
    dt0 = 0.05
    dtmax = 0.5
    dt = dt0
    alpha0 = 0.1
    alpha = alpha0
    npos = 0
    rebuilds = 1
    for step in range(max_steps):
        if worst < tol:
            return True, step, worst, per_sphere, rebuilds
        dt, alpha, npos, stale = _fire_step(pos, vel, force, ref, dt, dtmax, 1e-3 * dt0, alpha, alpha0,
                                            npos, skin)
        if stale:
            pairs = pairs_within_nb(pos, rad, 1.0, skin)
            ref[:] = pos
            rebuilds += 1
        worst = _forces(pos, rad, pairs, semi, is_sphere, force, per_sphere)
    return worst < tol, max_steps, worst, per_sphere, rebuilds


def _uniform_in_container(rng, n, semi_inner):
    """``n`` points uniform in the ellipsoid of semi-axes ``semi_inner`` (rejection sampling)."""
    out = np.empty((0, 3))
    while len(out) < n:
        u = rng.uniform(-1.0, 1.0, size=(2 * (n - len(out)) + 8, 3))
        u = u[np.einsum("ij,ij->i", u, u) <= 1.0]
        out = np.vstack([out, u])
    return out[:n] * semi_inner


def expected_fraction(semi_axes_m, mean_radius_m: float) -> float:
    """Solid fraction the generator aims at: just below the jamming density in the container.

    Spheres cannot fill the wall's dimples, so a container jams below the bulk random close
    packing (0.64). Measured with this generator (spheres of the paper's polydispersity 0.1 in
    spheres of 8 and 16 sphere diameters), the jamming fraction follows
    ``0.64 (1 - 0.28 S r / V)``, S the container's surface area, V its volume and r the mean
    radius (0.572 for the paper's granule of 0.25 mm spheres, 0.606 for 0.125 mm). The target
    is :data:`JAMMING_MARGIN` below it, which keeps the minimisation short.
    """
    a, b, c = semi_axes_m
    p = 1.6075  # Knud Thomsen's approximation of an ellipsoid's area (within 1.1%)
    area = 4 * math.pi * (((a * b) ** p + (a * c) ** p + (b * c) ** p) / 3) ** (1 / p)
    volume = 4 / 3 * math.pi * a * b * c
    x = min(1.0, area * mean_radius_m / volume)
    return BULK_FRACTION * (1.0 - WALL_DILUTION * x) - JAMMING_MARGIN


def generate_packing(
    shape: str = "sphere",
    diameter: float = 3.98e-3,
    axes: tuple[float, float, float] = (4.08e-3, 3.97e-3, 3.89e-3),
    sphere_radius: float = 0.25e-3,
    polydispersity: float = 0.1,
    seed: int = 1,
    *,
    target_fraction: float | None = None,
    max_steps: int = 10000,
    cache_dir: str | os.PathLike | None = None,
) -> Packing:
    """A dense random packing of fraction spheres inside a sphere or an ellipsoid.

    Parameters
    ----------
    shape : {"sphere", "ellipsoid"}
        Outer shape of the granule.
    diameter : float
        Diameter of the sphere (m), for ``shape="sphere"``.
    axes : tuple of 3 floats
        Ellipsoid lengths (full axes, m) along x, y, z; z is the loading axis.
    sphere_radius : float
        Mean radius of the fraction spheres (m).
    polydispersity : float
        Radii are uniform in ``sphere_radius * (1 +/- polydispersity)``; 0 <= p <= 0.5.
    seed : int
        Seed of the generator (>= 0); the same parameters and seed give the same bytes.
    target_fraction : float, optional
        Solid fraction to aim at; default :func:`expected_fraction`. Above the jamming density
        the generator removes spheres until the rest fit.
    max_steps : int
        FIRE steps before spheres are removed.
    cache_dir : path, optional
        Folder of generated packings (NPZ, keyed by the parameters and the generator version,
        checked against their stored hash on reading; never pickle). A cached packing is the
        same bytes the generator makes.

    Returns
    -------
    Packing
        Centred at the origin (the container's centre), spheres ordered along a cell grid (so
        that neighbours are near in memory), overlaps and wall crossings below
        :data:`OVERLAP_TOLERANCE` of the mean radius.
    """
    owner = "generate_packing"
    if shape not in ("sphere", "ellipsoid"):
        raise ConfigError(f"The 'granule.shape' parameter of {owner} must be one of 'sphere', "
                          f"'ellipsoid'. Got {shape!r} instead.")
    r = check_number(sphere_radius, "packing.sphere_radius", owner, lo=0.0, unit="m")
    p = check_number(polydispersity, "packing.polydispersity", owner, lo=0.0, hi=0.5, lo_closed=True, hi_closed=True)
    seed = check_number(seed, "packing.seed", owner, lo=0, lo_closed=True, integer=True)
    if shape == "sphere":
        d = check_number(diameter, "granule.diameter", owner, lo=0.0, unit="m")
        full = (d, d, d)
    else:
        full = tuple(check_number(a, f"granule.axis_{c}", owner, lo=0.0, unit="m") for a, c in zip(axes, "xyz"))
    semi = np.array(full, dtype=np.float64) / 2.0
    check_granule_geometry({"granule.shape": shape, "granule.diameter": full[0], "granule.axis_x": full[0],
                            "granule.axis_y": full[1], "granule.axis_z": full[2], "packing.sphere_radius": r,
                            "packing.polydispersity": p}, owner)
    phi = expected_fraction(semi, r) if target_fraction is None else check_number(
        target_fraction, "target_fraction", owner, lo=0.0, hi=0.74)
    check_sphere_count(shape, full, r, p, owner)  # before anything is drawn
    key = {"generator": GENERATOR_VERSION, "shape": shape, "axes_m": [float(a) for a in full],
           "sphere_radius_m": float(r), "polydispersity": float(p), "seed": int(seed),
           "target_fraction": float(phi), "max_steps": int(max_steps)}
    if cache_dir is not None:
        cached = _cache_read(cache_dir, key)
        if cached is not None:
            return cached
    packing = _generate(shape, full, semi, r, p, seed, phi, max_steps)
    if cache_dir is not None:
        _cache_write(cache_dir, key, packing)
    return packing


def _generate(shape, full, semi, r, p, seed, phi, max_steps) -> Packing:
    """The generator proper (see the module docstring); arguments already validated."""
    volume = 4 / 3 * math.pi * float(np.prod(semi))
    mean_cube = r**3 * (1.0 + p * p)  # E[r^3] for r uniform in r(1 +/- p)
    n_guess = int(phi * volume / (4 / 3 * math.pi * mean_cube))

    rng = np.random.Generator(np.random.PCG64(seed))
    # Draw radii until their volume reaches the target, so the fraction does not vary with
    # the sample (drawn in one block: the stream, hence the result, depends only on the seed).
    radii = r * (1.0 + p * rng.uniform(-1.0, 1.0, size=int(1.2 * n_guess) + 16))
    filled = np.cumsum(4 / 3 * math.pi * radii**3)
    n = max(1, int(np.searchsorted(filled, phi * volume)) + 1)
    radii = radii[:n]
    positions = _uniform_in_container(rng, n, np.maximum(semi - r, 0.0))

    # Minimise in units of the mean radius, with inflated radii (see the module docstring).
    pos = np.ascontiguousarray(positions / r)
    rad = radii / r
    semi_u = semi / r
    tol = _INFLATION * float(rad.min())
    rad_inflated = rad * (1.0 + _INFLATION)
    is_sphere = shape == "sphere"
    keep = np.arange(n)
    from . import announce_compilation

    announce_compilation(_fire)  # one line on stderr when numba compiles (a fresh clone)
    while True:
        ok, _, worst, per_sphere, _ = _fire(pos, rad_inflated, semi_u, is_sphere, tol, max_steps, 0.3)
        if ok:
            break
        # Jammed above the tolerance: drop the most overlapped spheres (ties: the lower index).
        drop = max(1, int(math.ceil(0.01 * len(keep))))
        worst_first = np.lexsort((np.arange(len(keep)), -per_sphere))[:drop]
        mask = np.ones(len(keep), bool)
        mask[worst_first] = False
        keep, pos, rad, rad_inflated = keep[mask], np.ascontiguousarray(pos[mask]), rad[mask], rad_inflated[mask]
        tol = _INFLATION * float(rad.min())

    positions = pos * r
    radii = radii[keep]
    # Order the spheres along a cell grid (x, then y, then z) for memory locality in the engine.
    cell = np.floor((positions + semi) / (2.0 * r)).astype(np.int64)
    order = np.lexsort((cell[:, 2], cell[:, 1], cell[:, 0]))
    source = (
        f"generated: shape={shape}, axes_m={tuple(float(a) for a in full)}, sphere_radius_m={r:g}, "
        f"polydispersity={p:g}, seed={seed}, removed={n - len(keep)}"
    )
    return Packing(positions[order], radii[order], source=source, shape=shape, axes=full)


def _cache_path(cache_dir, key) -> Path:
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:24]
    return Path(cache_dir) / f"packing-{digest}.npz"


def _cache_read(cache_dir, key) -> Packing | None:
    """The cached packing for ``key``, or None (absent, unreadable, or not matching its hash)."""
    path = _cache_path(cache_dir, key)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            packing = Packing(z["positions"], z["radii"], source=meta["source"], shape=meta["shape"],
                              axes=tuple(meta["axes"]))
    except (OSError, KeyError, ValueError, TypeError):
        return None
    if meta.get("key") != key or meta.get("sha256") != packing.sha256:
        return None
    return packing


def _cache_write(cache_dir, key, packing: Packing) -> None:
    """Store ``packing`` under ``key`` (atomically; a cache that cannot be written is skipped)."""
    path = _cache_path(cache_dir, key)
    meta = {"key": key, "sha256": packing.sha256, "source": packing.source, "shape": packing.shape,
            "axes": list(packing.axes)}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
        np.savez(tmp, positions=packing.positions, radii=packing.radii, meta=np.array(json.dumps(meta)))
        os.replace(tmp, path)
    except OSError:
        pass


def packing_from_model(model: dict[str, Any], *, cache_dir: str | os.PathLike | None = None) -> Packing:
    """The packing a model describes: ``packing.file`` when set, otherwise a generated one.

    Parameters
    ----------
    model : dict
        Parameter dict as from :func:`bondcal.core.parameters.resolve` (missing keys take their
        defaults); uses the ``granule.*`` and ``packing.*`` keys.
    cache_dir : path, optional
        Folder for generated packings (see :func:`generate_packing`).
    """
    from ..core.parameters import PARAMETERS

    def get(key):
        return model.get(key, PARAMETERS[key].default)

    path = get("packing.file")
    if path:
        return load_packing_csv(path)
    return generate_packing(
        shape=get("granule.shape"),
        diameter=get("granule.diameter"),
        axes=(get("granule.axis_x"), get("granule.axis_y"), get("granule.axis_z")),
        sphere_radius=get("packing.sphere_radius"),
        polydispersity=get("packing.polydispersity"),
        seed=get("packing.seed"),
        cache_dir=cache_dir,
    )


# --- formation under load: radii grown in the mould -------------------------------------------


@nb.njit(cache=True)
def _hertz_forces(pos, rad, pairs, semi, is_sphere, force):
    """Hertz forces ``sqrt(R*) d^(3/2)`` (modulus 1, lengths in the mean radius) of the
    overlapping pairs and of the container wall (ten times stiffer) into ``force``.

    Returns
    -------
    fsum : float
        Sum of the pair forces.
    nc : int
        Number of overlapping pairs.
    kmax : float
        Largest contact stiffness ``dF/dd`` (at least 1e-30), for the stable time step.
    """
    n = pos.shape[0]
    force[:] = 0.0
    fsum = 0.0
    nc = 0
    kmax = 1e-30
    for p in range(pairs.shape[0]):
        i, j, d, rs = _pair_overlap(pos, rad, pairs, p)
        if d < 0.0:
            continue
        ov = rs - d
        rstar = rad[i] * rad[j] / rs
        sq = math.sqrt(rstar * ov)
        fn = sq * ov
        kmax = max(kmax, 1.5 * sq)
        fsum += fn
        nc += 1
        if d > 0.0:
            for k in range(3):
                f = fn * (pos[j, k] - pos[i, k]) / d
                force[i, k] -= f
                force[j, k] += f
    for i in range(n):
        gap, n0, n1, n2 = _wall_gap(pos[i], rad[i], semi, is_sphere)
        if gap < 0.0:
            sq = math.sqrt(rad[i] * -gap)
            fn = 10.0 * sq * -gap
            kmax = max(kmax, 15.0 * sq)
            force[i, 0] -= fn * n0
            force[i, 1] -= fn * n1
            force[i, 2] -= fn * n2
    return fsum, nc, kmax


@nb.njit(cache=True)
def _hertz_mould_fire(pos, rad, semi, is_sphere, max_steps, ftol, skin):
    """FIRE minimisation of the Hertz energy ``sum 8/15 sqrt(R*) d^(5/2)`` of overlapping spheres
    in a rigid container (its wall ten times stiffer): the static equilibrium of spheres squeezed
    in a mould. Hertz forces are homogeneous in the modulus, so the equilibrium does not depend
    on it (units: lengths in the mean radius, modulus 1). Returns (steps, largest residual force
    over the mean contact force)."""
    n = pos.shape[0]
    vel = np.zeros((n, 3))
    force = np.zeros((n, 3))
    pairs = pairs_within_nb(pos, rad, 1.0, skin)
    ref = pos.copy()
    dt = 0.0
    alpha0 = 0.1
    alpha = alpha0
    npos = 0
    res = np.inf
    for it in range(max_steps):
        fsum, nc, kmax = _hertz_forces(pos, rad, pairs, semi, is_sphere, force)
        fmax = 0.0
        for i in range(n):
            fmax = max(fmax, force[i, 0] ** 2 + force[i, 1] ** 2 + force[i, 2] ** 2)
        res = math.sqrt(fmax) / max(fsum / max(nc, 1), 1e-300)
        if it > 10 and res < ftol:
            return it, res
        dtmax = 0.5 / math.sqrt(kmax)
        if dt == 0.0:
            dt = 0.2 * dtmax
        dt, alpha, npos, stale = _fire_step(pos, vel, force, ref, dt, dtmax, 0.0, alpha, alpha0, npos, skin)
        if stale:
            pairs = pairs_within_nb(pos, rad, 1.0, skin)
            ref[:] = pos
    return max_steps, res


def compact_packing(packing: Packing, solid_fraction_target: float, *, max_steps: int = 200_000,
                    force_tolerance: float = 1e-3) -> Packing:
    """The packing squeezed in its mould: every radius grown by the same factor until the spheres
    fill ``solid_fraction_target`` of the container, then moved to the Hertz equilibrium of their
    overlaps with the container wall holding them in (``packing.formation = "compacted"``).

    This is the state bonds form in when a granule is compacted before bonding (EDEM: the
    fraction spheres settled or pressed in the granule's contour, bonds formed at the formation
    time, the contour then removed). The equilibrium is geometric (Hertz forces are homogeneous
    in the modulus), so it depends only on the packing and the target. The engine then releases
    and settles the bonded granule before loading.

    Parameters
    ----------
    packing : Packing
        A generated (sphere or ellipsoid) packing.
    solid_fraction_target : float
        Solid fraction of the grown spheres in the container (overlaps counted twice); at most
        0.74. A target at or below the packing's own fraction returns the packing unchanged.
    max_steps : int
        FIRE steps allowed.
    force_tolerance : float
        Converged when the largest residual force is below this fraction of the mean contact force.

    Raises
    ------
    ConfigError
        For a packing loaded from a file (its container is not known) or a target above 0.74.
    """
    if packing.shape not in ("sphere", "ellipsoid"):
        raise ConfigError("The 'packing.formation' parameter cannot be 'compacted' for a packing loaded "
                          "from a file (its mould is not known). Got 'compacted' instead.")
    target = check_number(solid_fraction_target, "packing.compacted_fraction", "compact_packing",
                          lo=0.0, hi=0.74, hi_closed=True)
    phi0 = solid_fraction(packing)
    if target <= phi0:
        return packing
    grow = (target / phi0) ** (1.0 / 3.0)
    r = packing.mean_radius
    pos = np.ascontiguousarray(packing.positions / r)
    rad = np.ascontiguousarray(packing.radii * grow / r)
    semi = np.array(packing.axes, dtype=np.float64) / 2.0 / r
    _hertz_mould_fire(pos, rad, semi, packing.shape == "sphere", int(max_steps), float(force_tolerance), 0.3)
    source = f"{packing.source}; compacted to solid fraction {target:g} (radii x {grow:.6g})"
    return Packing(pos * r, rad * r, source=source, shape=packing.shape, axes=packing.axes)


from .cache import tolerate_unwritable_cache  # noqa: E402 (after the kernels it wraps)

tolerate_unwritable_cache(globals())
