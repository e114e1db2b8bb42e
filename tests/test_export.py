"""VTK XML export: files parse as XML, with the right counts and values, ascii and binary."""

from __future__ import annotations

import base64
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from bondcal.core.errors import InputFileError
from bondcal.dem.export import Snapshot, write_vtk_series, write_vtp_series

DTYPES = {"Float32": "<f4", "Float64": "<f8", "Int32": "<i4", "Int64": "<i8", "UInt8": "u1"}


def read_array(el: ET.Element) -> np.ndarray:
    """Decode one DataArray (ascii, or inline base64 binary with a UInt64 byte-count header)."""
    dtype = np.dtype(DTYPES[el.get("type")])
    ncomp = int(el.get("NumberOfComponents", "1"))
    if el.get("format") == "ascii":
        values = np.array((el.text or "").split(), dtype=float).astype(dtype)
    else:
        raw = base64.b64decode(el.text or "")
        nbytes = int(np.frombuffer(raw[:8], "<u8")[0])
        assert nbytes == len(raw) - 8
        values = np.frombuffer(raw[8:], dtype)
    return values.reshape(-1, ncomp) if ncomp > 1 else values


def arrays_of(section: ET.Element) -> dict[str, np.ndarray]:
    return {el.get("Name"): read_array(el) for el in section.findall("DataArray")}


def make_snapshots(n=7, b=5, k=3, seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.normal(scale=1e-3, size=(n, 3))
    pairs = np.array([[i, i + 1] for i in range(b)])
    out = []
    for t in range(k):
        out.append(Snapshot(
            time_s=t * 1e-4, positions=pos + t * 1e-5, radii=rng.uniform(2e-4, 3e-4, n),
            velocities=rng.normal(size=(n, 3)), forces=rng.normal(size=(n, 3)),
            bond_pairs=pairs, bond_broken=np.arange(b) < t,
            platen_top_z_m=2e-3 - t * 1e-5, platen_bottom_z_m=-2e-3))
    return out


@pytest.mark.parametrize("binary, dtype, rtol", [(True, "float64", 0), (False, "float64", 0),
                                                 (True, "float32", 1e-6)])
def test_series_parses_with_the_right_counts_and_values(tmp_path, binary, dtype, rtol):
    snaps = make_snapshots()
    pvd = write_vtp_series(snaps, tmp_path / "vtk", binary=binary, dtype=dtype)
    assert pvd.name == "granule.pvd"
    coll = ET.parse(pvd).getroot()
    assert coll.get("type") == "Collection"
    sets = coll.find("Collection").findall("DataSet")
    parts = [d for d in sets if d.get("part") == "0"]
    assert [float(d.get("timestep")) for d in parts] == [s.time_s for s in snaps]
    assert len([d for d in sets if d.get("part") == "1"]) == len(snaps)  # platens
    for d, s in zip(parts, snaps):
        root = ET.parse(pvd.parent / d.get("file")).getroot()
        assert root.get("type") == "PolyData" and root.get("byte_order") == "LittleEndian"
        assert float(root.find("PolyData/FieldData/DataArray").text) == s.time_s
        piece = root.find("PolyData/Piece")
        assert int(piece.get("NumberOfPoints")) == len(s.radii)
        assert int(piece.get("NumberOfLines")) == len(s.bond_pairs)
        assert int(piece.get("NumberOfVerts")) == 0
        pts = read_array(piece.find("Points/DataArray"))
        np.testing.assert_allclose(pts, s.positions, rtol=rtol)
        pd = arrays_of(piece.find("PointData"))
        np.testing.assert_allclose(pd["radius"], s.radii, rtol=rtol)
        np.testing.assert_allclose(pd["velocity"], s.velocities, rtol=rtol)
        np.testing.assert_allclose(pd["force"], s.forces, rtol=rtol)
        np.testing.assert_allclose(pd["force_magnitude"], np.linalg.norm(s.forces, axis=1), rtol=max(rtol, 1e-15))
        assert np.array_equal(pd["id"], np.arange(len(s.radii)))
        cd = arrays_of(piece.find("CellData"))
        assert np.array_equal(cd["intact"].astype(bool), ~s.bond_broken)
        lines = arrays_of(piece.find("Lines"))
        assert np.array_equal(lines["connectivity"].reshape(-1, 2), s.bond_pairs)
        assert np.array_equal(lines["offsets"], 2 * np.arange(1, len(s.bond_pairs) + 1))


def test_platens_are_squares_at_their_heights(tmp_path):
    snaps = make_snapshots(k=2)
    pvd = write_vtp_series(snaps, tmp_path, prefix="run")
    files = [d.get("file") for d in ET.parse(pvd).getroot().iter("DataSet") if d.get("part") == "1"]
    for f, s in zip(files, snaps):
        piece = ET.parse(tmp_path / f).getroot().find("PolyData/Piece")
        assert piece.get("NumberOfPolys") == "2"
        z = read_array(piece.find("Points/DataArray"))[:, 2]
        np.testing.assert_allclose(z, [s.platen_bottom_z_m] * 4 + [s.platen_top_z_m] * 4, rtol=1e-6)


def test_unknown_platens_are_left_out_and_bondless_granule_is_fine(tmp_path):
    s = make_snapshots(k=1)[0]
    s.platen_top_z_m = math.nan
    s.bond_pairs = np.empty((0, 2), np.int64)
    s.bond_broken = np.empty(0, bool)
    pvd = write_vtk_series([s], tmp_path)
    sets = list(ET.parse(pvd).getroot().iter("DataSet"))
    assert len(sets) == 1
    piece = ET.parse(tmp_path / sets[0].get("file")).getroot().find("PolyData/Piece")
    assert piece.get("NumberOfLines") == "0" and piece.find("Lines") is None
    assert s.platens_z()[1] == pytest.approx(np.max(s.positions[:, 2] + s.radii))


def test_unwritable_folder_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputFileError) as info:
        write_vtp_series(make_snapshots(k=1), blocker / "vtk")
    assert "\n" not in str(info.value) and str(blocker / "vtk") in str(info.value)
