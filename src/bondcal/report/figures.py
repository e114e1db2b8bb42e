"""Report figures (matplotlib, Agg): the plots no analysis module draws, and the saving of all.

Figures drawn elsewhere are called, not redrawn: the granule picture
(:func:`bondcal.dem.pictures.plot_granule`), the Pareto chart and step errors
(:mod:`bondcal.doe.plots`), regression / relative-error / PSO plots (:mod:`bondcal.surrogate.plots`).
This module draws the measured curves with their crushing points (paper Fig. 3), the main-effect
and interaction plots of the factorial, the calibrated curve under the measured repeats and their
mean (with the packing band, :mod:`bondcal.report.curvebands`), and simple
fallbacks used when an analysis module is not installed.

Every function returns a :class:`matplotlib.figure.Figure`; :func:`save_figure` writes it as PNG and
SVG (atomically) and returns the PNG bytes for embedding. Lengths are plotted in mm.
"""

from __future__ import annotations

import io
import itertools
import re
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import matplotlib

from .. import columns
from ..atomic import atomic_write_bytes
from ..plotting import rasterize_dense

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from .tables import column_label, format_cell  # noqa: E402

#: One look for every report figure (sober, print-friendly).
STYLE = {
    "figure.dpi": 100,
    "savefig.dpi": 150,
    "font.size": 8.5,
    "axes.titlesize": 9,
    "axes.labelsize": 8.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.color": "#dddddd",
    "grid.linewidth": 0.6,
    "legend.frameon": False,
    "legend.fontsize": 7.5,
    "svg.fonttype": "none",
    "svg.hashsalt": "bondcal",  # reproducible SVG ids: the same study gives the same files
    "axes.prop_cycle": matplotlib.cycler(color=["#1f5fa8", "#d1495b", "#2e8b57", "#edae49",
                                                "#6c4f9e", "#00798c", "#8c564b", "#7f7f7f"]),
}
MEASURED = "#9aa7b8"
TARGET = "#d1495b"
MODEL = "#1f5fa8"


@contextmanager
def style():
    """Context in which report figures are drawn."""
    with plt.rc_context(STYLE):
        yield


@dataclass(frozen=True)
class FigureFile:
    """A saved figure: ``figures/<name>.png`` and ``.svg``, and the PNG bytes for embedding."""

    name: str
    png: Path
    svg: Path
    png_bytes: bytes




def save_figure(fig: Figure, name: str, directory: Path) -> FigureFile:
    """Write ``fig`` to ``directory/<name>.png`` and ``.svg`` and close it."""
    directory = Path(directory)
    directory.mkdir(exist_ok=True)  # not its parents: a study folder moved meanwhile is not made again
    out = {}
    rasterize_dense(fig)  # a marker per run of a large study: one image in the SVG, not 100,000 elements
    with style():
        for ext in ("png", "svg"):
            buf = io.BytesIO()
            fig.savefig(buf, format=ext, metadata={"Date": None} if ext == "svg" else None)
            out[ext] = buf.getvalue()
            fig.set_layout_engine("none")  # the layout is done once; the SVG reuses it
    plt.close(fig)
    png, svg = directory / f"{name}.png", directory / f"{name}.svg"
    atomic_write_bytes(png, out["png"])
    atomic_write_bytes(svg, out["svg"])
    return FigureFile(name, png, svg, out["png"])


def save_external(plot: "callable", name: str, directory: Path, both: bool = False) -> FigureFile:
    """Save a figure drawn by another module's ``plot(path)``.

    ``plot`` writes PNG or SVG by the suffix of ``path`` (called once per format), or, with
    ``both``, writes ``path`` and the same name with ``.svg`` in one call.
    """
    directory = Path(directory)
    directory.mkdir(exist_ok=True)  # not its parents: a study folder moved meanwhile is not made again
    png, svg = directory / f"{name}.png", directory / f"{name}.svg"
    with tempfile.TemporaryDirectory(prefix=f".{name}.", dir=directory) as tmpdir:  # private to this build
        tmps = {final: Path(tmpdir) / final.name for final in (png, svg)}
        with plt.rc_context({"svg.hashsalt": "bondcal"}):  # reproducible ids, the other module's look kept
            if both:
                plot(tmps[png])
            else:
                for final in (png, svg):
                    plot(tmps[final])
        data = tmps[png].read_bytes()
        text = tmps[svg].read_bytes()  # drop the save time, so the same study gives the same file
        tmps[svg].write_bytes(re.sub(rb"\s*<dc:date>[^<]*</dc:date>", b"", text))
        for final, tmp in tmps.items():
            tmp.replace(final)
    return FigureFile(name, png, svg, data)


def _fig(w: float = 6.4, h: float = 3.2, nrows: int = 1, ncols: int = 1, **kw):
    with style():
        fig, ax = plt.subplots(nrows, ncols, figsize=(w, h), layout="constrained", squeeze=False, **kw)
    return fig, ax


# -- paper Fig. 3: measured curves, crushing points, target ---------------------------------
def measured_curves(curves: list[tuple[str, np.ndarray, np.ndarray]], points: pd.DataFrame | None,
                    target: dict | None) -> Figure:
    """Every measured force-travel curve, its crushing point, the target with its spread.

    Parameters
    ----------
    curves : list of (name, displacement_m, force_N)
        Travel from first contact (m) and force (N).
    points : DataFrame, optional
        ``crushing_displacement_m``, ``crushing_load_N`` per curve.
    target : dict, optional
        ``crushing_displacement_m``, ``crushing_load_N`` and optional ``std`` dict (SI).
    """
    with style():
        fig, axs = _fig(6.4, 3.4)
        ax = axs[0, 0]
        for i, (_name, x, f) in enumerate(curves):
            ax.plot(np.asarray(x) * 1e3, f, color=MEASURED, lw=0.7, alpha=0.9,
                    label="measured curves" if i == 0 else None)
        if points is not None and len(points):
            ax.plot(points["crushing_displacement_m"] * 1e3, points["crushing_load_N"], "o", ms=3.5,
                    mfc="white", mec="#334", mew=0.8, label="crushing points", zorder=3)
        _finish_force_travel(ax, target)
    return fig


def _finish_force_travel(ax, target: dict | None) -> None:
    """Target marker, axis labels (mm, N), origin and legend of a force-travel plot."""
    _target_marker(ax, target)
    ax.set_xlabel("platen travel from first contact (mm)")
    ax.set_ylabel("force (N)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper left")


def _target_marker(ax, target: dict | None) -> None:
    if not target:
        return
    x = target.get("crushing_displacement_m")
    y = target.get("crushing_load_N")
    if x is None or y is None:
        return
    # an s.d. may be None (one curve): no error bar then
    std = {k: v for k, v in (target.get("std") or {}).items() if v is not None and np.isfinite(v)}
    ax.errorbar([x * 1e3], [y], xerr=[std.get("crushing_displacement_m", 0.0) * 1e3],
                yerr=[std.get("crushing_load_N", 0.0)], fmt="D", color=TARGET, ms=6, capsize=3,
                lw=1.2, label=f"target {x * 1e3:.3f} mm, {y:.3f} N" + (" (± 1 s.d.)" if std else ""),
                zorder=4)


# -- Pareto chart fallback ------------------------------------------------------------------
def pareto_from_anova(anovas: dict[str, pd.DataFrame], alpha: float = 0.05, df_error: int = 6) -> Figure:
    """Pareto chart of standardised effects |t| = sqrt(F) from ANOVA tables (fallback).

    Used only when :mod:`bondcal.doe.plots` is not available.
    """
    from scipy import stats

    n = len(anovas)
    with style():
        fig, axs = _fig(6.4, 2.6, 1, max(n, 1))
        tcrit = stats.t.ppf(1 - alpha / 2, df_error)
        for ax, (resp, tab) in zip(axs[0], anovas.items()):
            t = tab[~tab["source"].isin(["Model", "Residual", "Cor Total", "Lack of Fit", "Pure Error"])]
            t = t.assign(abs_t=np.sqrt(t["F"].astype(float))).sort_values("abs_t")
            ax.barh(t["source"].astype(str), t["abs_t"], color=[MODEL if v > tcrit else MEASURED for v in t["abs_t"]])
            ax.axvline(tcrit, color=TARGET, lw=1, ls="--", label=f"t crit. {tcrit:.3g}")
            ax.set_title(column_label(resp))
            ax.set_xlabel("|t| of effect")
            ax.legend(loc="lower right")
    return fig


# -- steepest ascent ------------------------------------------------------------------------
def ascent_errors(steps: pd.DataFrame, best_step: int | None = None) -> Figure:
    """Relative error of each response and the weighted error of eq. 7 along the ascent path (%)."""
    with style():
        fig, axs = _fig(6.4, 2.8)
        ax = axs[0, 0]
        labels = {columns.rel_error("crushing_displacement_m"): "Y1 displacement",
                  columns.rel_error("crushing_load_N"): "Y2 load", columns.REL_ERROR_WEIGHTED: "weighted (eq. 7)"}
        for col, lab in labels.items():
            if col in steps:
                ax.plot(steps["step"], 100 * steps[col].astype(float), "o-", ms=4,
                        lw=1.8 if col == columns.REL_ERROR_WEIGHTED else 1.0, label=lab)
        if best_step is not None:
            ax.axvline(best_step, color="#888", lw=0.8, ls=":", label=f"best step {best_step}")
        ax.set_xlabel("ascent step")
        ax.set_ylabel("relative error to target (%)")
        ax.set_xticks(steps["step"])
        ax.set_ylim(bottom=0)
        ax.legend()
    return fig


# -- factorial: main effects and interactions -----------------------------------------------
def _ok(results: pd.DataFrame) -> pd.DataFrame:
    return results[results["status"] == "ok"] if "status" in results else results


def _level_axis(ax, values, name: str) -> None:
    """x axis at level numbers 1..n, ticks labelled with the natural values (display unit)."""
    ax.set_xticks(np.arange(1, len(values) + 1), [format_cell(float(v), name) for v in values],
                  rotation=30 if len(values) > 3 else 0, fontsize=6.5)
    ax.set_xlim(0.6, len(values) + 0.4)


def main_effects(results: pd.DataFrame, factors: list[str], responses: list[str],
                 target: dict | None = None) -> Figure:
    """Mean response (± 1 s.d.) at each level of each factor, one row per response; target dashed."""
    res = _ok(results)
    with style():
        fig, axs = _fig(1.75 * max(len(factors), 1) + 0.6, 1.95 * len(responses), len(responses),
                        max(len(factors), 1), sharey="row")
        for r, resp in enumerate(responses):
            scale = 1e3 if resp.endswith("_m") else 1.0
            for c, fac in enumerate(factors):
                ax = axs[r, c]
                g = res.groupby(fac)[resp].agg(["mean", "std"]).reset_index()
                x = np.arange(1, len(g) + 1)
                ax.errorbar(x, g["mean"] * scale, yerr=g["std"].fillna(0) * scale, fmt="o-", ms=3.5,
                            lw=1.2, capsize=2, color=MODEL)
                if target and resp in target:
                    ax.axhline(target[resp] * scale, color=TARGET, lw=0.9, ls="--")
                _level_axis(ax, g[fac].to_numpy(), fac)
                if r == len(responses) - 1:
                    ax.set_xlabel(column_label(fac), fontsize=7.5)
                if c == 0:
                    ax.set_ylabel(column_label(resp), fontsize=7.5)
                ax.tick_params(axis="y", labelsize=7)
    return fig


def interactions(results: pd.DataFrame, factors: list[str], response: str,
                 target: dict | None = None) -> Figure:
    """Two-factor interaction plots: mean response against the levels of A, one line per level of B."""
    res = _ok(results)
    pairs = list(itertools.combinations(factors, 2))
    ncols = min(3, max(len(pairs), 1))
    nrows = max(1, -(-len(pairs) // ncols))
    scale = 1e3 if response.endswith("_m") else 1.0
    cmap = plt.get_cmap("viridis")
    with style():
        fig, axs = _fig(2.2 * ncols, 2.15 * nrows, nrows, ncols, sharey=True)
        for k, (a, b) in enumerate(pairs):
            ax = axs[k // ncols, k % ncols]
            g = res.groupby([a, b])[response].mean().unstack(b)
            x = np.arange(1, len(g.index) + 1)
            for j, lev in enumerate(g.columns):
                ax.plot(x, g[lev] * scale, "o-", ms=2.5, lw=1,
                        color=cmap(0.9 * j / max(len(g.columns) - 1, 1)), label=format_cell(float(lev), b))
            if target and response in target:
                ax.axhline(target[response] * scale, color=TARGET, lw=0.8, ls="--")
            _level_axis(ax, g.index.to_numpy(), a)
            ax.set_xlabel(column_label(a), fontsize=7)
            ax.tick_params(axis="y", labelsize=6.5)
            ax.legend(title=f"lines: {column_label(b)}", fontsize=5.8, title_fontsize=6, loc="lower center",
                      bbox_to_anchor=(0.5, 1.0), ncol=min(len(g.columns), 4), handlelength=1.0,
                      columnspacing=0.6, borderaxespad=0.2, handletextpad=0.3)
            if k % ncols == 0:
                ax.set_ylabel(column_label(response), fontsize=7)
        for k in range(len(pairs), nrows * ncols):
            axs[k // ncols, k % ncols].set_visible(False)
    return fig


# -- surrogate fallbacks --------------------------------------------------------------------
def regression_panels(pred: pd.DataFrame, responses: list[str]) -> Figure:
    """MATLAB plotregression-style panels (outputs against targets per split, R), fallback.

    ``pred`` has ``split`` and, per response, the true column and ``predicted_<response>``;
    values are scaled to [-1, 1] per response so both outputs pool on one axis as MATLAB does.
    """
    splits = [s for s in ("train", "validation", "test") if s in set(pred["split"])] + ["all"]
    with style():
        fig, axs = _fig(6.4, 1.75 * 2 + 0.3, 2, 2)
        t_all, y_all = _pooled(pred, responses)
        for ax, s in zip(axs.ravel(), splits):
            m = np.ones(len(pred), bool) if s == "all" else (pred["split"] == s).to_numpy()
            t, y = t_all[np.tile(m, len(responses))], y_all[np.tile(m, len(responses))]
            r = np.corrcoef(t, y)[0, 1] if len(t) > 1 else np.nan
            ax.plot(t, y, "o", ms=2.5, mfc="none", mec=MODEL, mew=0.6)
            a, b = np.polyfit(t, y, 1) if len(t) > 1 else (1.0, 0.0)
            ax.plot([-1, 1], [-1, 1], color="#999", lw=0.8, ls=":", label="Y = T")
            ax.plot([-1, 1], [a * -1 + b, a + b], color=TARGET, lw=1, label="fit")
            ax.set_title(f"{s}: R = {r:.5f}")
            ax.set_xlabel("target (scaled)")
            ax.set_ylabel("output (scaled)")
            ax.set_aspect("equal", adjustable="box")
            ax.legend(loc="upper left")
    return fig


def _pooled(pred: pd.DataFrame, responses: list[str]) -> tuple[np.ndarray, np.ndarray]:
    ts, ys = [], []
    for r in responses:
        t = pred[r].to_numpy(float)
        y = pred[columns.predicted(r)].to_numpy(float)
        lo, hi = np.nanmin(t), np.nanmax(t)
        span = hi - lo if hi > lo else 1.0
        ts.append(2 * (t - lo) / span - 1)
        ys.append(2 * (y - lo) / span - 1)
    return np.concatenate(ts), np.concatenate(ys)


def relative_errors(pred: pd.DataFrame, responses: list[str]) -> Figure:
    """Relative error (%) of the surrogate on the validation and test samples (paper Fig. 7), fallback."""
    sel = pred[pred["split"].isin(["validation", "test"])] if "split" in pred else pred
    with style():
        fig, axs = _fig(6.4, 2.6, 1, len(responses))
        for ax, r in zip(axs[0], responses):
            for s, mk in (("validation", "o"), ("test", "s")):
                p = sel[sel["split"] == s]
                e = 100 * (p[columns.predicted(r)] - p[r]) / p[r]
                ax.plot(np.arange(1, len(p) + 1), e, mk + "-", ms=3, lw=0.7, label=s)
            ax.axhline(0, color="#666", lw=0.7)
            ax.set_title(column_label(r))
            ax.set_xlabel("sample")
            ax.set_ylabel("relative error (%)")
            ax.legend()
    return fig


# -- the calibrated curve -------------------------------------------------------------------
def calibrated_curve(measured: list[tuple[str, np.ndarray, np.ndarray]],
                     calibrated: dict[str, np.ndarray] | None, target: dict | None,
                     calibrated_point: dict | None = None, title: str | None = None) -> Figure:
    """The DEM curve of the calibrated parameters under the measured repeats and their mean.

    Parameters
    ----------
    measured : list of (name, travel_m, force_N)
        The measured repeats from first contact (m, N): drawn faint, their mean
        (:func:`bondcal.report.curvebands.mean_curve`, on the travel every repeat covers) bold.
    calibrated : dict, optional
        The calibrated run's stored arrays (``travel_m``, ``force_top_N``, optional
        ``force_bottom_N`` and the ensemble members' ``member_*_<k>``): the curve, and the packing
        band (min-max over the members, :func:`~bondcal.report.curvebands.packing_band`) when
        the members are stored.
    target, calibrated_point : dict, optional
        The target (with ``std``) and the run's crushing point (SI).
    title : str, optional
        Axes title (a test series' name).
    """
    from .curvebands import mean_curve, packing_band

    with style():
        fig, axs = _fig(6.4, 3.4)
        ax = axs[0, 0]
        for i, (_n, x, f) in enumerate(measured):
            ax.plot(np.asarray(x) * 1e3, f, color=MEASURED, lw=0.6, alpha=0.55,
                    label=f"measured ({len(measured)} repeats)" if i == 0 else None)
        mean = mean_curve([(x, f) for _n, x, f in measured]) if len(measured) > 1 else None
        if mean is not None:
            ax.plot(mean[0] * 1e3, mean[1], color="#333a45", lw=2.0, label="measured mean")
        band = packing_band(calibrated) if calibrated is not None else None
        if calibrated is not None:
            if band is not None:
                ax.fill_between(band[0] * 1e3, band[1], band[2], color=MODEL, alpha=0.18, lw=0,
                                label=f"DEM packing band (min-max of {band[3]} packings)")
            x = np.asarray(calibrated.get("travel_m", []))
            f = np.asarray(calibrated.get("force_top_N", []))
            # an ensemble stores its first packing's curve and the members' mean crushing point
            which = f"packing 1 of {band[3]}, " if band is not None else ""
            ax.plot(x * 1e3, f, color=MODEL, lw=1.8, label=f"DEM, calibrated parameters ({which}top platen)")
            if "force_bottom_N" in calibrated:
                ax.plot(x * 1e3, calibrated["force_bottom_N"], color=MODEL, lw=0.8, ls="--",
                        alpha=0.7, label="DEM, bottom platen")
        if calibrated_point:
            ax.plot([calibrated_point["crushing_displacement_m"] * 1e3], [calibrated_point["crushing_load_N"]],
                    "o", color=MODEL, ms=6, mfc="white", mew=1.5, zorder=5,
                    label=f"DEM crushing point (mean of {band[3]} packings)" if band is not None else "DEM crushing point")
        if title:
            ax.set_title(title)
        _finish_force_travel(ax, target)
    return fig


# -- convergence: the best verified error against the run count -----------------------------
def convergence(conv: pd.DataFrame, tolerance: float | None = None) -> Figure:
    """Eq. 7 error of every run (dots, by stage) and the best verified error so far (step line)
    against the number of runs, log scale, with the tolerance dashed."""
    with style():
        fig, axs = _fig(6.4, 3.0)
        ax = axs[0, 0]
        n = conv["run"].to_numpy(float)
        e = 100 * pd.to_numeric(conv[columns.REL_ERROR_WEIGHTED], errors="coerce").to_numpy(float)
        best = 100 * pd.to_numeric(conv["best_rel_error_weighted"], errors="coerce").to_numpy(float)
        stages = conv["stage"].astype(str).to_numpy() if "stage" in conv else np.array(["runs"] * len(conv))
        for st in dict.fromkeys(stages):  # stages in the order they ran
            m = (stages == st) & np.isfinite(e) & (e > 0)
            ax.plot(n[m], e[m], "o", ms=3, alpha=0.55, label=f"{st} runs")
        ok = np.isfinite(best) & (best > 0)
        ax.step(n[ok], best[ok], where="post", color="k", lw=1.6, label="best verified error")
        if tolerance:
            ax.axhline(100 * tolerance, color=TARGET, lw=1, ls="--", label=f"tolerance {100 * tolerance:.3g} %")
        if ok.any() or tolerance:
            ax.set_yscale("log")
        ax.set_xlabel("DEM runs (distinct, in the order planned)")
        ax.set_ylabel("eq. 7 error (%)")
        ax.set_xlim(0, max(float(n.max()) if len(n) else 1.0, 1.0) + 1)
        ax.legend(fontsize=6.5, ncol=2)
    return fig


def message_figure(text: str) -> Figure:
    """A small placeholder figure carrying a message (used when a called plot fails)."""
    with style():
        fig, axs = _fig(5, 1.2)
        axs[0, 0].axis("off")
        axs[0, 0].text(0.5, 0.5, text, ha="center", va="center", wrap=True)
    return fig
