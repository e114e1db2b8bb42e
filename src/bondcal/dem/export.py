"""Snapshots of a compression test and their export to ParaView (VTK XML PolyData).

A :class:`Snapshot` is the state of the granule at one instant: particles, bonds and platens.
:func:`write_vtp_series` writes one ``.vtp`` file per snapshot and a ``.pvd`` collection that
ParaView opens as a time series:

* ``PREFIX_NNNN.vtp`` - the particles as points with the point arrays ``radius`` (m),
  ``velocity`` (m/s), ``force`` (N, resultant on the particle), ``force_magnitude`` (N),
  ``id`` and, when the engine gives it, ``load`` (N); the bonds as lines (one cell per bond)
  with the cell arrays ``intact`` (1 intact, 0 broken) and ``bond_id``. There are no vertex cells, so the cell arrays are exactly the bonds.
  In ParaView show the particles with the *Point Gaussian* representation (or a *Glyph* filter,
  sphere glyphs scaled by ``radius``) and the bonds with *Threshold* on ``intact``.
* ``PREFIX_platens_NNNN.vtp`` - the two platens as squares, when the snapshot knows where they
  are.
Every file carries its time in the ``TimeValue`` field array as well.

The format is small and documented (VTK "XML file formats"), so it is written here by hand
rather than pulling in the ``vtk`` package (hundreds of MB) for it. Arrays are inline base64
binary (``header_type="UInt64"``, little endian) or ASCII.
"""

from __future__ import annotations

import base64
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_text
from ..core.errors import InputFileError

__all__ = ["Snapshot", "write_vtp_series", "write_vtk_series", "write_vtp"]


@dataclass
class Snapshot:
    """The granule at one instant of a compression test.

    Attributes
    ----------
    time_s : float
        Simulated time (s).
    positions : ndarray, shape (n, 3)
        Particle centres (m).
    radii : ndarray, shape (n,)
        Particle radii (m).
    velocities : ndarray, shape (n, 3)
        Particle velocities (m/s).
    forces : ndarray, shape (n, 3)
        Resultant force on each particle (N).
    bond_pairs : ndarray of int, shape (b, 2)
        Particle indices of every bond formed (broken ones included, never deleted).
    bond_broken : ndarray of bool, shape (b,)
        True where the bond has broken.
    platen_top_z_m, platen_bottom_z_m : float
        Height of the top platen's lower face and of the bottom platen's upper face (m);
        NaN when unknown (the pictures then put them at the granule's extent).
    platen_force_N : float
        Compressive force on the top platen (N), NaN when unknown.
    travel_m : float
        Platen travel from first contact (m), NaN when unknown.
    particle_load_N : ndarray, shape (n,), optional
        How loaded each particle is (N), e.g. the sum of the magnitudes of its contact and bond
        forces; the animation colours by it when given (the resultant force otherwise).
    """

    time_s: float
    positions: np.ndarray
    radii: np.ndarray
    velocities: np.ndarray
    forces: np.ndarray
    bond_pairs: np.ndarray
    bond_broken: np.ndarray
    platen_top_z_m: float = math.nan
    platen_bottom_z_m: float = math.nan
    platen_force_N: float = math.nan
    travel_m: float = math.nan
    particle_load_N: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        n = len(self.positions)
        self.radii = np.asarray(self.radii, dtype=np.float64).reshape(n)
        self.velocities = np.asarray(self.velocities, dtype=np.float64).reshape(n, 3)
        self.forces = np.asarray(self.forces, dtype=np.float64).reshape(n, 3)
        self.bond_pairs = np.asarray(self.bond_pairs, dtype=np.int64).reshape(-1, 2)
        self.bond_broken = np.asarray(self.bond_broken, dtype=bool).reshape(len(self.bond_pairs))
        if self.particle_load_N is not None:
            self.particle_load_N = np.asarray(self.particle_load_N, dtype=np.float64).reshape(n)

    @property
    def n_broken(self) -> int:
        """Number of broken bonds."""
        return int(np.count_nonzero(self.bond_broken))

    def platens_z(self) -> tuple[float, float]:
        """(bottom, top) platen heights (m); the granule's extent where they are unknown."""
        lo = float(np.min(self.positions[:, 2] - self.radii)) if len(self.radii) else 0.0
        hi = float(np.max(self.positions[:, 2] + self.radii)) if len(self.radii) else 0.0
        bottom = lo if math.isnan(self.platen_bottom_z_m) else float(self.platen_bottom_z_m)
        top = hi if math.isnan(self.platen_top_z_m) else float(self.platen_top_z_m)
        return bottom, top


# --- VTK XML writing -------------------------------------------------------------------------

_VTK_TYPES = {
    np.dtype("float32"): "Float32",
    np.dtype("float64"): "Float64",
    np.dtype("int32"): "Int32",
    np.dtype("int64"): "Int64",
    np.dtype("uint8"): "UInt8",
}


def _data_array(name: str, values: np.ndarray, binary: bool, components: int = 1) -> str:
    values = np.ascontiguousarray(values)
    values = values.astype(values.dtype.newbyteorder("<"), copy=False)
    vtype = _VTK_TYPES[values.dtype.newbyteorder("=")]
    comp = f' NumberOfComponents="{components}"' if components > 1 else ""
    if binary:
        raw = values.tobytes()
        body = base64.b64encode(np.uint64(len(raw)).astype("<u8").tobytes() + raw).decode("ascii")
        fmt = "binary"
    else:
        flat = values.ravel()
        if values.dtype.kind == "f":
            body = " ".join(repr(float(v)) for v in flat)
        else:
            body = " ".join(str(int(v)) for v in flat)
        fmt = "ascii"
    return f'<DataArray type="{vtype}" Name="{name}"{comp} format="{fmt}">{body}</DataArray>'


def _piece(points: np.ndarray, point_data: str, lines: np.ndarray, cell_data: str, polys: np.ndarray,
           time_s: float, binary: bool, dtype) -> str:
    n = len(points)
    parts = [
        '<?xml version="1.0"?>',
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
        "<PolyData>",
        "<FieldData>",
        f'<DataArray type="Float64" Name="TimeValue" NumberOfTuples="1" format="ascii">{time_s!r}</DataArray>',
        "</FieldData>",
        f'<Piece NumberOfPoints="{n}" NumberOfVerts="0" NumberOfLines="{len(lines)}" '
        f'NumberOfStrips="0" NumberOfPolys="{len(polys)}">',
        f"<PointData>{point_data}</PointData>",
        f"<CellData>{cell_data}</CellData>",
        f"<Points>{_data_array('Points', points.astype(dtype), binary, 3)}</Points>",
    ]
    for tag, cells in (("Lines", lines), ("Polys", polys)):
        if len(cells):
            width = cells.shape[1]
            parts.append(
                f"<{tag}>{_data_array('connectivity', cells.astype(np.int64).ravel(), binary)}"
                f"{_data_array('offsets', np.arange(1, len(cells) + 1, dtype=np.int64) * width, binary)}</{tag}>"
            )
    parts += ["</Piece>", "</PolyData>", "</VTKFile>", ""]
    return "\n".join(parts)


def _write_text(path: Path, text: str) -> None:
    try:
        atomic_write_text(path, text, encoding="ascii")
    except OSError as exc:
        raise InputFileError(f"{path}: cannot write the VTK file ({exc.strerror or exc}).") from None


def write_vtp(snapshot: Snapshot, path: str | os.PathLike, *, binary: bool = True,
              dtype: str = "float32") -> Path:
    """Write the particles and bonds of one snapshot as a ``.vtp`` file (see the module doc).

    Parameters
    ----------
    snapshot : Snapshot
    path : path
        File to write.
    binary : bool
        Inline base64 binary arrays (default) or ASCII.
    dtype : {"float32", "float64"}
        Precision of the real arrays.
    """
    s = snapshot
    dt = np.dtype(dtype)
    fmag = np.linalg.norm(s.forces, axis=1)
    point_data = "".join([
        _data_array("radius", s.radii.astype(dt), binary),
        _data_array("velocity", s.velocities.astype(dt), binary, 3),
        _data_array("force", s.forces.astype(dt), binary, 3),
        _data_array("force_magnitude", fmag.astype(dt), binary),
        _data_array("id", np.arange(len(s.radii), dtype=np.int64), binary),
    ])
    if s.particle_load_N is not None:
        point_data += _data_array("load", s.particle_load_N.astype(dt), binary)
    cell_data = ""
    if len(s.bond_pairs):
        cell_data = (_data_array("intact", (~s.bond_broken).astype(np.uint8), binary)
                     + _data_array("bond_id", np.arange(len(s.bond_pairs), dtype=np.int64), binary))
    path = Path(path)
    _write_text(path, _piece(s.positions, point_data, s.bond_pairs, cell_data, np.empty((0, 4)),
                             float(s.time_s), binary, dt))
    return path


def _horizontal_reach(s: Snapshot) -> float:
    """Largest distance of a particle's edge from the z axis (m)."""
    return float(np.max(np.linalg.norm(s.positions[:, :2], axis=1) + s.radii)) if len(s.radii) else 1e-3


def _platens_vtp(snapshot: Snapshot, path: Path, binary: bool, dt, half_width: float) -> Path:
    """Two squares of half-width ``half_width`` (m) at the platen heights."""
    s = snapshot
    bottom, top = s.platens_z()
    h = half_width
    corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    pts = np.vstack([np.column_stack([corners, np.full(4, z)]) for z in (bottom, top)])
    polys = np.array([[0, 1, 2, 3], [4, 5, 6, 7]])
    cell = _data_array("platen", np.array([0, 1], dtype=np.uint8), binary)  # 0 bottom, 1 top
    _write_text(path, _piece(pts, "", np.empty((0, 2)), cell, polys, float(s.time_s), binary, dt))
    return path


def write_vtp_series(snapshots: Sequence[Snapshot] | Iterable[Snapshot], directory: str | os.PathLike,
                     prefix: str = "granule", *, binary: bool = True, dtype: str = "float32",
                     platens: bool = True) -> Path:
    """Write every snapshot as ``.vtp`` files and a ``PREFIX.pvd`` time collection.

    Parameters
    ----------
    snapshots : sequence of Snapshot
        In time order.
    directory : path
        Folder to write into (created if needed).
    prefix : str
        Start of every file name.
    binary, dtype
        As for :func:`write_vtp`.
    platens : bool
        Also write the platens (part 1 of the collection) for snapshots that know where they are.

    Returns
    -------
    Path
        The ``.pvd`` file; open it in ParaView.

    Raises
    ------
    InputFileError
        When the folder or a file cannot be written (one line).
    """
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputFileError(f"{directory}: cannot create the VTK folder ({exc.strerror or exc}).") from None
    snapshots = list(snapshots)
    width = max(4, len(str(max(len(snapshots) - 1, 0))))
    dt = np.dtype(dtype)
    half_width = 1.2 * max((_horizontal_reach(s) for s in snapshots), default=1e-3)
    entries = []
    for k, snap in enumerate(snapshots):
        name = f"{prefix}_{k:0{width}d}.vtp"
        write_vtp(snap, directory / name, binary=binary, dtype=dtype)
        entries.append(f'<DataSet timestep="{float(snap.time_s)!r}" group="" part="0" file="{name}"/>')
        if platens and not (math.isnan(snap.platen_top_z_m) or math.isnan(snap.platen_bottom_z_m)):
            pname = f"{prefix}_platens_{k:0{width}d}.vtp"
            _platens_vtp(snap, directory / pname, binary, dt, half_width)
            entries.append(f'<DataSet timestep="{float(snap.time_s)!r}" group="" part="1" file="{pname}"/>')
    pvd = directory / f"{prefix}.pvd"
    _write_text(pvd, "\n".join([
        '<?xml version="1.0"?>',
        '<VTKFile type="Collection" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
        "<Collection>", *entries, "</Collection>", "</VTKFile>", "",
    ]))
    return pvd


#: The name ``bondcal simulate --vtk`` calls.
write_vtk_series = write_vtp_series
