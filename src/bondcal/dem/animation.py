"""An animation of the crushing, for a person who wants to see the failure, not only the curve.

Each frame has two side views (x-z, the loading axis z vertical) of one :class:`Snapshot`:

* left, the fraction spheres at their true size, coloured by the force on each (the snapshot's
  ``particle_load_N`` when the engine gives it, otherwise the magnitude of the resultant force;
  one logarithmic colour scale for the whole animation), with the platens as dark bars;
* right, the bond network: intact bonds grey, broken bonds red, so the crack planes show.

The title gives the time, the platen travel (from the snapshots' own platen heights, or the
granule's height when they are unknown) and the number of broken bonds.
:func:`render_gif` writes a GIF with pillow; :func:`render_mp4` pipes the same frames to ffmpeg
when it is on the PATH.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..core.errors import EngineError, InputFileError
from .export import Snapshot

__all__ = ["render_gif", "render_mp4", "render_frames", "write_gif", "write_mp4"]

#: Frame size (inches) and resolution: 8 x 4.4 in at 100 dpi = 800 x 440 px.
FIGSIZE = (8.0, 4.4)
DPI = 100


def _particle_force(s: Snapshot) -> np.ndarray:
    """Force shown on each sphere (N): the snapshot's ``particle_load_N`` when it has one,
    otherwise the magnitude of the resultant force."""
    if s.particle_load_N is not None:
        return np.asarray(s.particle_load_N, dtype=float)
    return np.linalg.norm(s.forces, axis=1)


def _force_norm(snapshots: Sequence[Snapshot]):
    """One logarithmic colour scale for the animation: three decades below the 99th percentile
    of every frame's forces (a resultant force spans decades; a linear scale shows one hot spot)."""
    from matplotlib.colors import LogNorm

    mags = np.concatenate([_particle_force(s) for s in snapshots])
    mags = mags[np.isfinite(mags) & (mags > 0)]
    top = float(np.percentile(mags, 99)) if mags.size else 1.0
    return LogNorm(top * 1e-3, top, clip=True)


def render_frames(snapshots: Sequence[Snapshot], *, max_frames: int | None = None):
    """Yield each frame as an RGB uint8 array of shape (height, width, 3).

    The figure is laid out once; each frame only replaces the spheres, bonds and platens.

    Parameters
    ----------
    snapshots : sequence of Snapshot
        In time order.
    max_frames : int, optional
        Keep at most this many frames, evenly spaced, the last one included.
    """
    import matplotlib.pyplot as plt
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.patches import Rectangle

    from .pictures import draw_bonds, draw_spheres

    snaps = list(snapshots)
    if max_frames is not None and len(snaps) > max_frames:
        idx = np.unique(np.linspace(0, len(snaps) - 1, max_frames).round().astype(int))
        snaps = [snaps[i] for i in idx]
    if not snaps:
        return
    norm = _force_norm(snaps)
    cmap = colormaps["YlOrRd"]
    label = "sphere load (N)" if snaps[0].particle_load_N is not None else "|resultant force| (N)"
    # Fixed limits over the animation: the widest extent reached, platens included.
    reach = max(float(np.max(np.abs(s.positions[:, 0]) + s.radii)) for s in snaps) * 1e3
    zs = [s.platens_z() for s in snaps]
    zlo = min(z[0] for z in zs) * 1e3
    zhi = max(z[1] for z in zs) * 1e3
    pad = 0.12 * max(2 * reach, zhi - zlo)
    bar = 0.06 * (zhi - zlo)
    height0 = zs[0][1] - zs[0][0]

    fig, (left, right) = plt.subplots(1, 2, figsize=FIGSIZE, dpi=DPI, layout="constrained")
    try:
        for ax in (left, right):
            ax.set_xlim(-reach - pad, reach + pad)
            ax.set_ylim(zlo - bar - pad / 2, zhi + bar + pad / 2)
            ax.set_aspect("equal")
            ax.set_xlabel("x (mm)")
        left.set_ylabel("z (mm)")
        right.tick_params(labelleft=False)
        left.set_title("spheres, coloured by force", fontsize=9)
        right_title = right.set_title("bonds", fontsize=9)
        title = fig.suptitle(" ", fontsize=10)
        cb = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=left, shrink=0.8, pad=0.01)
        cb.set_label(label, fontsize=8)
        cb.ax.tick_params(labelsize=7)
        fig.canvas.draw()
        fig.set_layout_engine("none")  # freeze the layout: frames only swap artists
        for s, (bottom, top) in zip(snaps, zs):
            artists = [draw_spheres(left, s.positions, s.radii, cmap(norm(_particle_force(s))), shade=False,
                                    edgecolor="#00000055")]
            artists += draw_bonds(right, s.positions, s.bond_pairs, broken=s.bond_broken, alpha=0.45,
                                  linewidth=0.7)
            for ax in (left, right):
                for y in (bottom * 1e3 - bar, top * 1e3):
                    artists.append(ax.add_patch(Rectangle((-reach - pad / 2, y), 2 * reach + pad, bar,
                                                          color="#3c3c3c", zorder=5)))
            right_title.set_text(f"bonds: intact grey, broken red ({s.n_broken}/{len(s.bond_pairs)})")
            travel = s.travel_m if not math.isnan(s.travel_m) else height0 - (top - bottom)
            extra = f", platen force {s.platen_force_N:.3g} N" if not math.isnan(s.platen_force_N) else ""
            title.set_text(f"t = {s.time_s * 1e3:.3f} ms, platen travel {travel * 1e3:.3f} mm{extra}")
            fig.canvas.draw()
            yield np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
            for a in artists:
                a.remove()
    finally:
        plt.close(fig)


def _check_target(path: Path) -> None:
    if not path.parent.exists():
        raise InputFileError(f"{path}: folder {path.parent} does not exist.")


def render_gif(snapshots: Sequence[Snapshot], path: str | os.PathLike, fps: float = 10, *,
               max_frames: int = 200) -> Path:
    """Write the crushing as an animated GIF (loops; the last frame held for a second).

    Parameters
    ----------
    snapshots : sequence of Snapshot
        In time order (at least one).
    path : path
        GIF file to write.
    fps : float
        Frames per second.
    max_frames : int
        At most this many frames (evenly spaced over the snapshots).

    Returns
    -------
    Path

    Raises
    ------
    InputFileError
        No snapshots, or the file cannot be written (one line).
    """
    from PIL import Image

    path = Path(path)
    _check_target(path)
    if fps <= 0:
        raise InputFileError(f"{path}: frames per second must be positive, got {fps}.")
    frames = [Image.fromarray(f) for f in render_frames(snapshots, max_frames=max_frames)]
    if not frames:
        raise InputFileError(f"{path}: no snapshots to animate (the run kept none).")
    # One palette for every frame (built from the first, middle and last) so colours do not
    # flicker between frames.
    picks = [frames[0], frames[len(frames) // 2], frames[-1]]
    w, h = frames[0].size
    sheet = Image.new("RGB", (w, h * len(picks)))
    for k, im in enumerate(picks):
        sheet.paste(im, (0, k * h))
    palette = sheet.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    indexed = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in frames]
    durations = [int(round(1000 / fps))] * len(indexed)
    durations[-1] = max(durations[-1], 1000)
    tmp = path.with_name(path.name + ".tmp")
    try:
        indexed[0].save(tmp, format="GIF", save_all=True, append_images=indexed[1:], duration=durations,
                        loop=0, optimize=False)
        os.replace(tmp, path)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot write the animation ({exc.strerror or exc}).") from None
    return path


def render_mp4(snapshots: Sequence[Snapshot], path: str | os.PathLike, fps: float = 10, *,
               max_frames: int = 1000) -> Path:
    """Write the crushing as an H.264 MP4 through ffmpeg (which must be on the PATH).

    Raises
    ------
    EngineError
        ffmpeg is not installed, or it failed (one line, with its last message).
    InputFileError
        No snapshots, or the folder does not exist.
    """
    path = Path(path)
    _check_target(path)
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        raise EngineError(f"{path}: ffmpeg is not on the PATH; install it (Debian: apt-get install ffmpeg) "
                          "or write a GIF instead (--gif).")
    frames = render_frames(snapshots, max_frames=max_frames)
    first = next(frames, None)
    if first is None:
        raise InputFileError(f"{path}: no snapshots to animate (the run kept none).")
    h, w, _ = first.shape
    # H.264 with yuv420p needs even sizes: crop the odd row or column.
    h2, w2 = h - h % 2, w - w % 2
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w2}x{h2}",
           "-r", f"{fps:g}", "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p", str(path)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        for f in (first, *frames):
            proc.stdin.write(np.ascontiguousarray(f[:h2, :w2]).tobytes())
        proc.stdin.close()
    except BrokenPipeError:
        pass
    err = proc.stderr.read().decode(errors="replace").strip().splitlines()
    if proc.wait() != 0:
        raise EngineError(f"{path}: ffmpeg failed ({err[-1] if err else 'no message'}).")
    return path


#: The names ``bondcal simulate --gif`` / ``--mp4`` call.
write_gif = render_gif
write_mp4 = render_mp4
