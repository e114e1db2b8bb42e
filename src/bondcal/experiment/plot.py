"""Figure of the targets: every repeat curve, its crushing point, and the mean with its spread."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .readers import Curve
from .targets import TargetResult


def plot_targets(result: TargetResult, curves: Sequence[Curve], path: str | Path, *,
                 dpi: int = 150) -> Path:
    """Draw the curves from first contact (mm, N) with their crushing points; save a PNG.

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
    fig, ax = plt.subplots(figsize=(7.0, 4.8), layout="constrained")
    for r in result.per_curve.itertuples(index=False):
        c = by_name.get(r.name)
        if c is None:
            continue
        k0 = int(r.contact_index)
        # the curve from contact to a little after the drop
        k1 = min(len(c.displacement_m), int(r.drop_index) + max(5, (int(r.drop_index) - k0) // 10))
        x = (c.displacement_m[k0:k1] - c.displacement_m[k0]) * 1e3
        ax.plot(x, c.force_N[k0:k1], lw=0.7, alpha=0.55, color="0.45")
        ax.plot(r.crushing_displacement_m * 1e3, r.crushing_load_N,
                "x" if r.outlier else "o", ms=5 if r.outlier else 3.5,
                color="tab:red" if r.outlier else "tab:blue")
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
    ax.plot([], [], "o", color="tab:blue", ms=3.5, label="crushing point of each curve")
    if result.per_curve["outlier"].any():
        ax.plot([], [], "x", color="tab:red", ms=5, label="flagged outlier")
    ax.set_xlabel("displacement from first contact (mm)")
    ax.set_ylabel("load (N)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper left", fontsize=8, frameon=False)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
