"""Figures of the screening and the ascent (matplotlib, Agg; PNG or SVG by the file's suffix).

- :func:`pareto_chart`: |t| of each coded coefficient, sorted, with the two-sided t limit at
  alpha and the Bonferroni limit (alpha / number of terms), as Design-Expert draws its Pareto chart
  of standardized effects. Bars are coloured by the sign of the effect. Bars are labelled by the
  paper's symbols (X1..X5 for its parameter keys, X6.. for other long names, in the order of the
  factors), with a legend under the chart that maps each symbol to its name, as the tables do.
- :func:`ascent_error_plot`: relative error of each response and the eq.-7 error along the
  steepest-descent steps, the best step and the chosen range marked.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from bondcal.core.errors import ConfigError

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


def factor_symbols(names: Sequence[str], symbols: Mapping[str, str] | None = None) -> dict[str, str]:
    """Short label of each factor: ``symbols`` where given, the paper's X1..X5 for its parameter
    keys, the name itself when it is short (<= 4 characters), else the next free ``X<n>``."""
    from bondcal.core.parameters import PAPER_FACTORS

    paper = {v: k for k, v in PAPER_FACTORS.items()}
    out: dict[str, str] = {}
    for name in names:
        if symbols and name in symbols:
            out[name] = str(symbols[name])
        elif name in paper:
            out[name] = paper[name]
        elif len(name) <= 4:
            out[name] = name
    n = 1
    for name in names:
        if name not in out:
            while f"X{n}" in out.values():
                n += 1
            out[name] = f"X{n}"
    return out


def pareto_chart(screenings: ScreeningResult | Sequence[ScreeningResult], path,
                 symbols: Mapping[str, str] | None = None, *, svg_too: bool = False) -> Path:
    """Pareto chart of standardized effects (|t|), one panel per response; returns the path.

    ``symbols`` (factor -> label) overrides the automatic labels of :func:`factor_symbols`;
    ``svg_too`` writes the same figure as ``.svg`` beside ``path`` too (drawn once for both).
    """
    if isinstance(screenings, ScreeningResult):
        screenings = [screenings]
    screenings = list(screenings)
    names: list[str] = []
    for s in screenings:
        for f in list(s.factors) + list(s.t_values.index):
            if f not in names:
                names.append(f)
    labels = factor_symbols(names, symbols)
    legend = [f"{labels[n]} = {n}" for n in names if labels[n] != n]
    fig, axes = _figure(len(screenings))
    if legend:
        per = 2 if len(screenings) == 1 else 3
        rows = ["   ".join(legend[i:i + per]) for i in range(0, len(legend), per)]
        extra = 0.15 * len(rows) + 0.1
        h = fig.get_figheight()
        fig.set_figheight(h + extra)
        fig.subplots_adjust(bottom=(0.15 * h + extra) / (h + extra), top=1 - 0.1 * h / (h + extra))
        fig.text(0.5, 0.01, "\n".join(rows), ha="center", va="bottom", fontsize=7)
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
        ax.set_xticks(range(len(t)), [labels.get(n, n) for n in t.index])
        ax.axhline(tc, color="k", lw=1, ls="--", label=f"t limit {tc:.3g} (alpha={s.alpha:g})")
        ax.axhline(tb, color="r", lw=1, ls=":", label=f"Bonferroni {tb:.3g}")
        ax.set_ylabel("|t| of coded effect")
        ax.set_title(f"Pareto chart: {s.response_name}")
        ax.bar([0], [0], color="#d95f02", label="positive")
        ax.bar([0], [0], color="#1b9e77", label="negative")
        ax.legend(fontsize=7, loc="upper right")
    if svg_too:
        _save(fig, Path(path).with_suffix(".svg"))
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
