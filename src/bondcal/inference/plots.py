"""The posterior's corner plot (matplotlib only: the ``corner`` package does not earn a dependency
for one figure).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bondcal.core.errors import ConfigError
from bondcal.inference.loggp import Box
from bondcal.inference.text import factor_label, factor_unit

if TYPE_CHECKING:
    from bondcal.inference.posterior import PosteriorResult


def _tick(v: float, unit: str) -> str:
    """Short tick label: mm for lengths, 3 significant digits, exponent without '+0'."""
    if unit == "m":
        v *= 1e3
    return f"{v:.3g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def corner_plot(result: PosteriorResult, path, truths: Mapping[str, float] | None = None,
                symbols: Mapping[str, str] | None = None, bins: int = 30, *, svg_too: bool = False) -> Path:
    """Corner plot of the posterior (coded axes labelled in natural units); returns the path.

    Diagonal: marginal histograms with the median and the 95 % interval. Below: 2-D histograms of
    each pair. ``truths`` (factor -> SI value) are drawn as lines, for tests on engine-made targets.

    Parameters
    ----------
    result : PosteriorResult
        The posterior (:func:`bondcal.inference.posterior.posterior`).
    path : str or Path
        The figure file: ``.png``, ``.svg`` or ``.pdf``.
    truths : dict, optional
        Factor -> true value (SI), drawn in red.
    symbols : dict, optional
        Factor -> axis label (default X1.. for the paper's keys, else the key).
    bins : int
        Histogram bins over the coded box.
    svg_too : bool
        Write the same figure as ``.svg`` beside ``path`` too (drawn once for both).

    Returns
    -------
    Path
    """
    from matplotlib.figure import Figure

    p = Path(path)
    if p.suffix.lower() not in {".png", ".svg", ".pdf"}:
        raise ConfigError(f"Figure file {p} must end in .png, .svg or .pdf.")
    box = Box.from_dict(result.box)
    S = result.samples_coded
    keys = result.factors
    d = len(keys)
    fig = Figure(figsize=(1.9 * d + 0.6, 1.9 * d + 0.4))
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.1, top=0.95, wspace=0.08, hspace=0.08)
    tu = box.encode([[truths[k] for k in keys]])[0] if truths else None
    edges = np.linspace(0.0, 1.0, bins + 1)
    ticks = [0.15, 0.5, 0.85]
    for i in range(d):
        for j in range(d):
            if j > i:
                continue
            ax = fig.add_subplot(d, d, i * d + j + 1)
            if i == j:
                ax.hist(S[:, i], bins=edges, color="#4c72b0", histtype="stepfilled", alpha=0.7)
                k = keys[i]
                for v, ls in ((result.ci95[k][0], ":"), (result.median[k], "-"), (result.ci95[k][1], ":")):
                    row = box.lo.copy()
                    row[i] = v
                    v = box.encode(row[None, :])[0, i]
                    ax.axvline(v, color="k", lw=1, ls=ls)
                ax.set_yticks([])
                ax.set_title(f"{factor_label(keys[i], symbols)}: {result.status[keys[i]]}", fontsize=7)
            else:
                ax.hist2d(S[:, j], S[:, i], bins=[edges, edges], cmap="Blues")
                if tu is not None:
                    ax.plot(tu[j], tu[i], "r+", ms=8)
                ax.set_ylim(0, 1)
            if tu is not None:
                ax.axvline(tu[j], color="r", lw=1)
            ax.set_xlim(0, 1)
            ax.set_xticks(ticks)
            if i == d - 1:
                u = factor_unit(keys[j], None)
                nat = box.decode(np.tile(np.array(ticks)[:, None], (1, d)))[:, j]
                ax.set_xticklabels([_tick(v, u) for v in nat], fontsize=6)
                unit = "mm" if u == "m" else u
                ax.set_xlabel(f"{factor_label(keys[j], symbols)} ({unit})" if unit else factor_label(keys[j], symbols), fontsize=8)
            else:
                ax.set_xticklabels([])
            if j == 0 and i > 0:
                u = factor_unit(keys[i], None)
                nat = box.decode(np.tile(np.array(ticks)[:, None], (1, d)))[:, i]
                ax.set_yticks(ticks)
                ax.set_yticklabels([_tick(v, u) for v in nat], fontsize=6)
                unit = "mm" if u == "m" else u
                ax.set_ylabel(f"{factor_label(keys[i], symbols)} ({unit})" if unit else factor_label(keys[i], symbols), fontsize=8)
            elif i != j:
                ax.set_yticklabels([])
    fig.suptitle("Posterior of the calibrated parameters (95 % interval dotted, truth red)" if truths
                 else "Posterior of the calibrated parameters (median, 95 % interval dotted)", fontsize=9)
    if svg_too:
        fig.savefig(p.with_suffix(".svg"), dpi=110)
    fig.savefig(p, dpi=110)
    return p
