"""Figures of a trained surrogate, as MATLAB users know them.

- :func:`regression_plot`: ``plotregression``'s four panels (training, validation, test, all):
  outputs against targets pooled over the responses, the least-squares fit line, ``Y = T`` and R;
- :func:`relative_error_plot`: the paper's Fig. 7, relative error per sample of the validation and
  test sets, one panel per response;
- :func:`convergence_plot`: the PSO convergence curve (best training MSE per iteration) beside
  ``plotperform``'s training/validation/test MSE per epoch.

Each function writes PNG (and SVG) files and returns their paths. They use matplotlib's
object-oriented API (no pyplot, no global backend change), so they are safe in any process.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from bondcal.core.errors import ConfigError
from bondcal.plotting import rasterize_dense

from .base import pearson_r

#: MATLAB's plotregression colours.
SET_COLOURS = {"train": "tab:blue", "validation": "tab:green", "test": "tab:red", "all": "0.2"}
SET_TITLES = {"train": "Training", "validation": "Validation", "test": "Test", "all": "All"}


def _save(fig: Figure, path, formats: Sequence[str]) -> list[Path]:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rasterize_dense(fig)  # a marker per training run: one image in the SVG, not 100,000 elements
    out = []
    for fmt in formats:
        p = path.with_suffix("." + fmt)
        fig.savefig(p, dpi=150, bbox_inches="tight")
        out.append(p)
    return out


def _data(model, X, Y):
    if X is None:
        X, Y = model.X_train_, model.Y_train_
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float).reshape(len(X), -1)
    return Y, model.predict(X)


def regression_plot(model, path, X=None, Y=None, *, formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """MATLAB-style regression plot of a fitted surrogate.

    Parameters
    ----------
    model : fitted surrogate
    path : path-like
        File name; the suffix is replaced by each of ``formats``.
    X, Y : array_like, optional
        Runs to plot (default: the runs the model was fitted on, with its split).
    formats : sequence of str

    Returns
    -------
    list of Path
    """
    T, P = _data(model, X, Y)
    split = dict(model.split_) if X is None else {"train": np.arange(len(T))}
    sets = [s for s in ("train", "validation", "test") if s in split and len(split[s])] + ["all"]
    split["all"] = np.arange(len(T))
    fig = Figure(figsize=(4.2 * min(len(sets), 2), 4.0 * ((len(sets) + 1) // 2)), layout="constrained")
    for n, s in enumerate(sets):
        ax = fig.add_subplot((len(sets) + 1) // 2, min(len(sets), 2), n + 1)
        t = T[split[s]].T.ravel()
        y = P[split[s]].T.ravel()
        r = pearson_r(t, y)
        m, b = np.polyfit(t, y, 1) if t.size > 1 else (1.0, 0.0)
        lo, hi = float(min(t.min(), y.min())), float(max(t.max(), y.max()))
        ax.plot(t, y, "o", mfc="none", color="0.3", ms=4, label="Data")
        ax.plot([lo, hi], [m * lo + b, m * hi + b], "-", color=SET_COLOURS[s], lw=2, label="Fit")
        ax.plot([lo, hi], [lo, hi], ":", color="0.4", label="Y = T")
        ax.set_xlabel("Target")
        ax.set_ylabel(f"Output ~= {m:.3g}*Target + {b:.3g}")
        ax.set_title(f"{SET_TITLES[s]}: R={r:.5f}" if r is not None else SET_TITLES[s])
        ax.legend(loc="upper left", fontsize="small")
        ax.set_aspect("equal", adjustable="datalim")
    fig.suptitle(f"{model.kind} surrogate: outputs against targets (pooled over {', '.join(model.response_names_)})",
                 fontsize="medium")
    return _save(fig, path, formats)


def relative_error_plot(model, path, X=None, Y=None, *, sets: Sequence[str] = ("validation", "test"),
                        formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Relative error ``(output - target) / target`` in % per sample (the paper's Fig. 7).

    Parameters
    ----------
    sets : sequence of str
        Which sets of ``model.split_`` to show (sets absent from the split are skipped; a model
        without validation/test sets shows its training runs).
    """
    T, P = _data(model, X, Y)
    split = dict(model.split_) if X is None else {"all": np.arange(len(T))}
    shown = [s for s in sets if s in split and len(split[s])] or [next(iter(split))]
    k = T.shape[1]
    fig = Figure(figsize=(7.0, 2.8 * k), layout="constrained")
    for c, name in enumerate(model.response_names_):
        ax = fig.add_subplot(k, 1, c + 1)
        for s in shown:
            idx = split[s]
            with np.errstate(divide="ignore", invalid="ignore"):
                rel = (P[idx, c] - T[idx, c]) / T[idx, c] * 100.0
            ax.plot(np.arange(1, len(idx) + 1), rel, "o-", ms=3, lw=1, color=SET_COLOURS.get(s, "0.2"),
                    label=SET_TITLES.get(s, s))
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"relative error of {name} (%)")
        ax.set_xlabel("sample")
        ax.legend(fontsize="small")
    fig.suptitle(f"{model.kind} surrogate: relative error against the true values", fontsize="medium")
    return _save(fig, path, formats)


def convergence_plot(model, path, *, formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """PSO convergence curve and the training performance per epoch of a network surrogate.

    Raises
    ------
    ConfigError
        For a surrogate without training history (``gp``, ``rsm``).
    """
    hist = getattr(model, "pso_history_", None)
    rec = getattr(model, "train_record_", None)
    if rec is None:
        raise ConfigError(f"A {model.kind} surrogate has no training history to plot.")
    panels = (hist is not None) + 1
    fig = Figure(figsize=(5.0 * panels, 4.0), layout="constrained")
    n = 1
    if hist is not None:
        ax = fig.add_subplot(1, panels, n)
        n += 1
        ax.semilogy(np.arange(len(hist)), np.asarray(hist, dtype=float), "-", color="tab:purple")
        ax.set_xlabel("PSO iteration")
        ax.set_ylabel("best training MSE (scaled)")
        ax.set_title("PSO convergence")
        ax.grid(True, which="both", alpha=0.3)
    ax = fig.add_subplot(1, panels, n)
    for key, s in (("perf", "train"), ("vperf", "validation"), ("tperf", "test")):
        v = np.array([np.nan if x is None else x for x in getattr(rec, key)], dtype=float)
        if np.isfinite(v).any():
            ax.semilogy(np.arange(len(v)), v, color=SET_COLOURS[s], label=SET_TITLES[s])
    ax.axvline(rec.best_epoch, color="0.4", ls=":", label=f"best epoch {rec.best_epoch}")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (scaled)")
    ax.set_title(f"Training ({rec.stop})")
    ax.legend(fontsize="small")
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path, formats)


def plot_all(model, directory, *, formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Every figure that applies to ``model``, written into ``directory``."""
    d = Path(directory)
    out = regression_plot(model, d / "regression", formats=formats)
    out += relative_error_plot(model, d / "relative_error", formats=formats)
    if getattr(model, "train_record_", None) is not None:
        out += convergence_plot(model, d / "convergence", formats=formats)
    return out
