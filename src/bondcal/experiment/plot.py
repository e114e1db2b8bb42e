"""Figure of the targets: every repeat curve with its detected first contact and crushing point,
and the mean with its spread."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..core.crushing import orient
from .readers import Curve
from .targets import TargetResult


def plot_targets(result: TargetResult, curves: Sequence[Curve], path: str | Path, *,
                 dpi: int = 150) -> Path:
    """Draw the curves (mm, N) with their detected points and the targets; save a PNG.

    Each curve is drawn from a little before first contact to a little after the drop, its
    travel counted from the origin the displacement counts from (first contact, or the
    toe-compensated origin), so that the noise before contact shows left of zero. Markers: first
    contact (triangle, at the contact threshold), crushing point (circle; a cross for a flagged
    outlier). A second panel zooms on first contact.

    Parameters
    ----------
    result : TargetResult
        From :func:`bondcal.experiment.compute_targets` on ``curves``.
    curves : sequence of Curve
        The curves the result was computed from (matched by name).
    path : path
        Output file; its suffix picks the format (PNG by default).
    dpi : int
        Resolution of raster output.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    if not path.suffix:
        path = path.with_suffix(".png")
    by_name = {c.name: c for c in curves}
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(9.0, 4.8), layout="constrained",
                                   gridspec_kw={"width_ratios": [3.0, 1.2]})
    lead = 0.08 * float(np.nanmax(result.per_curve["crushing_displacement_m"])) * 1e3
    zoom_top, left = 0.0, -lead
    thr = float(result.settings.get("contact_threshold_N", 0.05))
    for r in result.per_curve.itertuples(index=False):
        c = by_name.get(r.name)
        if c is None:
            continue
        x, f = orient(c.displacement_m, c.force_N)
        offset = float(getattr(r, "offset_N", np.nan))
        if result.settings.get("tare") and np.isfinite(offset):
            f = f - offset  # the points are the tared curve's
        k0, kd = int(r.contact_index), int(r.drop_index)
        origin = getattr(r, "origin_m", np.nan)
        origin = float(x[k0]) if not np.isfinite(origin) else float(origin)
        xr = (x - origin) * 1e3
        # from a little before contact to a little after the drop
        k1 = min(len(x), kd + max(5, (kd - k0) // 10))
        contact = getattr(r, "contact_m", np.nan)
        xc = (float(contact) - origin) * 1e3 if np.isfinite(contact) else float(xr[k0])
        left = min(left, xc - lead)
        ka = int(np.searchsorted(xr[:k1], xc - lead))
        ax.plot(xr[ka:k1], f[ka:k1], lw=0.7, alpha=0.55, color="0.45")
        ax.plot(xc, thr, "^", ms=4, color="tab:green", zorder=3)
        kz = int(np.searchsorted(xr[:k1], max(xc, 0.0) + 2.0 * lead))
        zoom.plot(xr[ka:kz], f[ka:kz], lw=0.7, alpha=0.7, color="0.45")
        zoom.plot(xc, thr, "^", ms=5, color="tab:green", zorder=3)
        if kz > ka:
            zoom_top = max(zoom_top, float(np.percentile(f[ka:kz], 98)))
        ax.plot(r.crushing_displacement_m * 1e3, r.crushing_load_N,
                "x" if r.outlier else "o", ms=5 if r.outlier else 3.5,
                color="tab:red" if r.outlier else "tab:blue", zorder=3)
    ax.errorbar(result.displacement_m * 1e3, result.load_N,
                xerr=np.nan_to_num(result.std_displacement_m * 1e3),
                yerr=np.nan_to_num(result.std_load_N), fmt="D", ms=7, color="black",
                ecolor="black", capsize=4, zorder=5,
                label=f"mean ± SD (n = {result.n}): {result.displacement_m * 1e3:.3f} mm, "
                      f"{result.load_N:.3f} N")
    lo_d, hi_d = result.ci95_displacement_m
    lo_f, hi_f = result.ci95_load_N
    if np.isfinite([lo_d, hi_d, lo_f, hi_f]).all():
        ax.add_patch(matplotlib.patches.Rectangle((lo_d * 1e3, lo_f), (hi_d - lo_d) * 1e3, hi_f - lo_f,
                                                  fill=False, ls="--", color="black", zorder=4,
                                                  label="95 % CI of the mean"))
    toe = bool(result.settings.get("toe_compensation"))
    ax.plot([], [], "^", color="tab:green", ms=4, label="detected first contact")
    ax.plot([], [], "o", color="tab:blue", ms=3.5, label="crushing point of each curve")
    if result.per_curve["outlier"].any():
        ax.plot([], [], "x", color="tab:red", ms=5, label="flagged outlier")
    ax.set_xlabel("displacement from the toe-compensated origin (mm)" if toe
                  else "displacement from first contact (mm)")
    ax.set_ylabel("load (N)")
    ax.set_xlim(left=left)
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper left", fontsize=8, frameon=False)
    ax.grid(alpha=0.3)
    zoom.axvline(0.0, ls=":", lw=0.8, color="black")
    zoom.set_xlim(left, 2.0 * lead)
    zoom.set_ylim(0, max(zoom_top, 1e-3) * 1.15)
    zoom.set_xlabel("displacement (mm)")
    zoom.set_title("first contact", fontsize=9)
    zoom.grid(alpha=0.3)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
