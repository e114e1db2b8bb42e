"""Pictures: the crushing animation (GIF, MP4 when ffmpeg exists) and the report's granule
picture; ``bondcal simulate --gif/--vtk`` end to end on a coarse granule."""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from bondcal.cli import main
from bondcal.core.errors import EngineError, InputFileError
from bondcal.dem.animation import DPI, FIGSIZE, render_frames, render_gif, render_mp4
from bondcal.dem.export import Snapshot
from bondcal.dem.neighbours import pairs_within
from bondcal.dem.packing import generate_packing
from bondcal.dem.pictures import plot_granule, save_granule_picture


@pytest.fixture(scope="module")
def packing():
    return generate_packing(sphere_radius=0.5e-3, seed=2)


def crushing(packing, k=6):
    """Snapshots of a made-up crushing: the granule flattens and bonds break one by one."""
    bonds = pairs_within(packing.positions, packing.radii, 1.1)
    rng = np.random.default_rng(0)
    order = rng.permutation(len(bonds))
    out = []
    for t in range(k):
        squash = np.array([1 + 0.04 * t, 1 + 0.04 * t, 1 - 0.08 * t])
        broken = np.zeros(len(bonds), bool)
        broken[order[: t * len(bonds) // (2 * k)]] = True
        out.append(Snapshot(time_s=t * 1e-3, positions=packing.positions * squash, radii=packing.radii,
                            velocities=np.zeros((packing.n, 3)), forces=rng.exponential(1e-3, (packing.n, 3)),
                            bond_pairs=bonds, bond_broken=broken))
    return out


def red_pixels(rgb: np.ndarray) -> int:
    r, g, b = (rgb[..., c].astype(int) for c in range(3))
    return int(np.count_nonzero((r > 170) & (g < 110) & (b < 110)))


def test_gif_has_every_frame_and_shows_broken_bonds(packing, tmp_path):
    snaps = crushing(packing)
    path = render_gif(snaps, tmp_path / "crush.gif", fps=5)
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == len(snaps)
        assert im.size == (int(FIGSIZE[0] * DPI), int(FIGSIZE[1] * DPI))
        assert im.info["duration"] == 200 and im.info.get("loop") == 0
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB")))
    w = frames[0].shape[1]
    # red (broken bonds) on the bond panel grows as bonds break; none at the start
    reds = [red_pixels(f[:, int(0.58 * w):]) for f in frames]  # right of the colour bar
    assert reds[0] < 20 and reds[-1] > 100 and reds[-1] > reds[len(reds) // 2] > reds[0]
    # the platens (dark bars) move with the granule: frames differ
    assert not np.array_equal(frames[0], frames[-1])


def test_frames_are_thinned_evenly(packing):
    snaps = crushing(packing, k=9)
    frames = list(render_frames(snaps, max_frames=3))
    assert len(frames) == 3 and frames[0].ndim == 3 and frames[0].dtype == np.uint8


def test_bad_targets_are_one_line(packing, tmp_path):
    with pytest.raises(InputFileError, match="no snapshots"):
        render_gif([], tmp_path / "x.gif")
    with pytest.raises(InputFileError, match="does not exist"):
        render_gif(crushing(packing, 1), tmp_path / "missing" / "x.gif")


def test_mp4_needs_ffmpeg(packing, tmp_path, monkeypatch):
    if shutil.which("ffmpeg"):
        path = render_mp4(crushing(packing, 3), tmp_path / "crush.mp4")
        assert path.stat().st_size > 1000
        monkeypatch.setenv("PATH", "")
    else:
        monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(EngineError) as info:
        render_mp4(crushing(packing, 1), tmp_path / "x.mp4")
    assert "ffmpeg is not on the PATH" in str(info.value) and "\n" not in str(info.value)


def test_granule_picture_draws_every_sphere_and_bond(packing, tmp_path):
    bonds = pairs_within(packing.positions, packing.radii, 1.1)
    fig = plot_granule(packing, bonds)
    spheres_ax, bonds_ax = fig.axes
    assert len(spheres_ax.collections[0].get_offsets()) == packing.n
    assert sum(len(c.get_segments()) for c in bonds_ax.collections) == len(bonds)
    lo, hi = spheres_ax.get_ylim()
    assert lo < -1.99 and hi > 1.99  # mm: the whole 3.98 mm granule is in view
    assert len(plot_granule(packing).axes) == 1
    png, svg = save_granule_picture(packing, tmp_path / "granule", bonds)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert ET.parse(svg).getroot().tag.endswith("svg")
    with pytest.raises(InputFileError, match=r"\.png or \.svg"):
        save_granule_picture(packing, tmp_path / "granule.jpg")


def test_simulate_writes_gif_and_vtk(tmp_path, capsys):
    gif, vtk = tmp_path / "crush.gif", tmp_path / "vtk"
    rc = main(["simulate", "--set", "packing.sphere_radius=0.5e-3", "--gif", str(gif), "--vtk", str(vtk),
               "--snapshot-every", "1500", "--json"])
    capsys.readouterr()
    assert rc == 0
    with Image.open(gif) as im:
        assert im.n_frames >= 3
    vtps = sorted(vtk.glob("granule_*.vtp"))
    assert len(vtps) >= 3 and (vtk / "granule.pvd").exists()
    rc = main(["simulate", "--set", "packing.sphere_radius=0.5e-3", "--gif", str(tmp_path / "no" / "x.gif"),
               "--snapshot-every", "4000"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("bondcal simulate: error:") and "does not exist" in err
    assert "\n" not in err
