"""Figures of the screening and the ascent (matplotlib, Agg; PNG or SVG by the file's suffix).

- :func:`pareto_chart`: |t| of each coded coefficient, sorted, with the two-sided t limit at
  alpha and the Bonferroni limit (alpha / number of terms), as Design-Expert draws its Pareto chart
  of standardized effects. Bars are coloured by the sign of the effect.
- :func:`ascent_error_plot`: relative error of each response and the eq.-7 error along the
  steepest-descent steps, the best step and the chosen range marked.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from bondcal.errors import ConfigError

from .anova import ScreeningResult
from .ascent import AscentResult

_SUFFIXES = {".png", ".svg", ".pdf"}


def _figure(n_panels: int, width: float = 5.0, height: float = 3.4):
    # The object-oriented API without pyplot: no global figure state, no GUI backend, and a
    # cheaper start than pyplot (these figures are drawn once, straight to a file).
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * n_panels, height))
    fig.subplots_adjust(left=0.1 / n_panels + 0.03, right=0.98, bottom=0.15, top=0.9, wspace=0.25)
    axes = [fig.add_subplot(1, n_panels, i + 1) for i in range(n_panels)]
    return fig, axes


def _save(fig, path) -> Path:
    p = Path(path)
    if p.suffix.lower() not in _SUFFIXES:
        raise ConfigError(f"Figure file {p} must end in .png, .svg or .pdf.")
    fig.savefig(p, dpi=120)
    return p


def pareto_chart(screenings: ScreeningResult | Sequence[ScreeningResult], path) -> Path:
    """Pareto chart of standardized effects (|t|), one panel per response; returns the path."""
    if isinstance(screenings, ScreeningResult):
        screenings = [screenings]
    screenings = list(screenings)
    fig, axes = _figure(len(screenings))
    for ax, s in zip(axes, screenings):
        t = s.t_values.fillna(0.0)
        t = t.reindex(t.abs().sort_values(ascending=False).index)
        colors = ["#d95f02" if v > 0 else "#1b9e77" for v in t]
        tc, tb = s.t_critical(), s.t_critical(bonferroni=True)
        h = t.abs().to_numpy()
        finite = h[np.isfinite(h)]
        cap = 1.5 * max(finite.max() if finite.size else 0.0, tb)  # an exact fit has |t| = inf
        ax.bar(range(len(t)), np.where(np.isfinite(h), h, cap), color=colors)
        for i in np.flatnonzero(~np.isfinite(h)):
            ax.annotate("inf", (i, cap), ha="center", va="bottom", fontsize=8)
        ax.set_xticks(range(len(t)), list(t.index))
        ax.axhline(tc, color="k", lw=1, ls="--", label=f"t limit {tc:.3g} (alpha={s.alpha:g})")
        ax.axhline(tb, color="r", lw=1, ls=":", label=f"Bonferroni {tb:.3g}")
        ax.set_ylabel("|t| of coded effect")
        ax.set_title(f"Pareto chart: {s.response_name}")
        ax.bar([0], [0], color="#d95f02", label="positive")
        ax.bar([0], [0], color="#1b9e77", label="negative")
        ax.legend(fontsize=7, loc="upper right")
    return _save(fig, path)


def ascent_error_plot(result: AscentResult, path, responses: Mapping[str, str] | None = None) -> Path:
    """Error along the steps (percent): one line per response and eq. 7; returns the path."""
    fig, (ax,) = _figure(1)
    t = result.table
    steps = t["step"].to_numpy()
    for c in [c for c in t.columns if c.endswith("_rel_error")]:
        name = c[: -len("_rel_error")]
        ax.plot(steps, 100 * t[c], "o--", lw=1, label=f"{(responses or {}).get(name, name)}")
    ax.plot(steps, 100 * t["error"], "s-", color="k", lw=2, label="eq. 7 (weighted)")
    a, b = result.window
    ax.axvspan(a - 0.1, b + 0.1, color="0.9", zorder=0, label=f"range: steps {a}..{b}")
    ax.axvline(result.best_step, color="r", lw=1, ls=":", label=f"best step {result.best_step}")
    ax.set_xticks(steps)
    ax.set_xlabel("step")
    ax.set_ylabel("relative error (%)")
    ax.set_title("Steepest descent of the calibration error")
    ax.legend(fontsize=7)
    return _save(fig, path)
