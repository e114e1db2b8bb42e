"""What every section of the report shares: the study's results, and the tables and figures written.

A :class:`ReportContext` wraps :class:`bondcal.study.results.StudyResults` (the only door to the
study: the report reads results, it never fits (the sensitivity table is
:meth:`~bondcal.study.results.StudyResults.sensitivity`'s), simulates or reads study.toml itself), writes each
table's CSV and each figure's PNG/SVG under ``report/``, and turns the problems of a section's
stages into its "missing" box.
"""

from __future__ import annotations

import os
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import BondcalError, shell_word
from ..study.results import StudyResults
from . import figcache
from . import figures as F
from .html import Section, decision_html, figure_html, problem_html
from .tables import Table


class ReportContext:
    """The report being built.

    Attributes
    ----------
    results : StudyResults
    root, out : Path
        The study folder and its ``report/`` folder.
    target : dict or None
        Response -> target (SI), with ``std`` (response -> s.d.) when measured: what the figures mark.
    measured : list of (name, travel_m, force_N)
        The measured curves from first contact (empty without tester curves).
    tables, figures : list
        What has been written so far (a figure kept from the last build included).
    figure_cache : FigureCache
        The last build's figures and this one's (``figures/inputs.json``).
    figure_failures : list of str
        Figures of the current section that could not be drawn.
    """

    def __init__(self, results: StudyResults):
        self.results = results
        self.root = results.root
        self.out = self.root / "report"
        self._root_id = _identity(self.root)
        self.tables: list[Table] = []
        self.figures: list[F.FigureFile] = []
        self.figure_failures: list[str] = []
        self.figure_cache = figcache.FigureCache(self.out / "figures")
        t = results.targets()
        self.target = None if t is None else {**t.values, "source": t.source, "std": t.std, "ci95": t.ci95,
                                              "n_curves": t.n_curves}
        self.measured = from_first_contact(t)

    def check_root(self) -> None:
        """Refuse to write when the study folder is gone (moved or deleted while the report is
        built): each figure and table made its missing folders, so a stray ``report/`` appeared at
        the old place, and the page was written there."""
        if _identity(self.root) != self._root_id:  # gone, or made again at the old place
            raise self.results.folder_gone("report")

    def table(self, t: Table) -> str:
        """Write ``tables/<name>.csv`` and return the table's HTML."""
        self.table_file(t)
        return t.to_html()

    def table_file(self, t: Table) -> Path:
        """Write ``tables/<name>.csv`` of a table the page links to but does not show; it is
        counted as written, so the build keeps it (:func:`bondcal.report.build._drop_stale`)."""
        self.check_root()
        path = t.to_csv(self.out / "tables" / f"{t.name}.csv")
        self.tables.append(t)
        return path

    def figure(self, name: str, make: Callable[..., Any] | None, caption: str, narrow: bool = False,
               external: Callable[..., Any] | None = None, both: bool = False,
               inputs: tuple | None = None) -> str:
        """Draw (``make(*inputs) -> Figure``) or let another module draw (``external(path, *inputs)``)
        a figure.

        With ``inputs`` (what the figure is drawn from; the drawing function then reads nothing
        else: a module function, or a lambda of its arguments) a figure whose inputs, code and
        matplotlib set-up are those of the last build's, and whose files are as that build wrote
        them, is kept instead of drawn again (:mod:`bondcal.report.figcache`); without, it is drawn
        every time from ``make()`` / ``external(path)``.
        A figure that cannot be drawn is shown as a problem in its place (and the section is marked
        incomplete); the section's tables still render.
        """
        self.check_root()
        draw = external if external is not None else make
        key = None if inputs is None else figcache.figure_key(name, _closed(draw), inputs)
        png = self.figure_cache.reuse(name, key)
        if png is not None:
            ff = F.FigureFile(name, self.out / "figures" / f"{name}.png", self.out / "figures" / f"{name}.svg", png)
            self.figures.append(ff)
            return figure_html(ff, caption, narrow)
        args = inputs or ()
        try:
            if external is not None:
                ff = F.save_external(lambda path: external(path, *args), name, self.out / "figures", both=both)
            else:
                ff = F.save_figure(make(*args), name, self.out / "figures")
        except BondcalError as exc:
            return self._figure_failed(name, f"Figure '{name}' not drawn: {exc}")
        except Exception as exc:  # a plotting bug elsewhere must not take the section's tables down
            return self._figure_failed(name, f"Figure '{name}' failed: {type(exc).__name__}: {exc}")
        self.figures.append(ff)
        self.figure_cache.record(name, key, ff.png_bytes, ff.svg.read_bytes())
        return figure_html(ff, caption, narrow)

    def _figure_failed(self, name: str, line: str) -> str:
        """Mark figure ``name`` not drawn: in the section (returned) and in problems.json."""
        self.figure_failures.append(name)
        self.results.note("report", f"report/figures/{name}.png", "failed", line)
        return problem_html([], line)

    def missing(self, sec: Section, stages: tuple[str, ...], until: str | None = None) -> None:
        """Put the problems of ``stages`` at the top of ``sec`` (incomplete unless only rebuilt)."""
        probs = [p for s in stages for p in self.results.problems_of(s)]
        if probs:
            if any(p.kind != "rebuilt" for p in probs):
                sec.complete = False
            hint = (f"Run the study up to this stage: bondcal run {shell_word(self.root / 'study.toml')} --until {until}"
                    if until and any(p.kind == "missing" for p in probs) else "")
            stopped = self.results.stopped_in(stages, until) if hint else None
            if stopped:  # running it again would stop the same way: say why
                hint = f"The last bondcal run stopped in stage '{stopped[0]}': {stopped[1]}"
            sec.blocks.insert(0, problem_html(probs, hint))

    def decisions(self, sec: Section, stage: str) -> None:
        """State the decisions of ``stage`` in ``sec``."""
        for d in self.results.decisions(stage):
            sec.add(decision_html(d))


def _closed(draw: Callable) -> Callable:
    """``draw``, checked to read nothing but its arguments: a closure over a value (a lambda that
    uses a section's variable) would draw from what the figure's key does not hold. The modules
    and functions it names (imported inside the section) are code, which the key holds."""
    if not _code_only(draw):
        names = ", ".join(draw.__code__.co_freevars)
        raise ValueError(f"{draw.__qualname__} reads {names} besides its inputs; pass them as inputs")
    return draw


def _code_only(fn: Any) -> bool:
    """Whether ``fn`` closes over nothing but modules and functions that do the same."""
    return all(isinstance(c.cell_contents, types.ModuleType)
               or (isinstance(c.cell_contents, types.FunctionType) and _code_only(c.cell_contents))
               for c in getattr(fn, "__closure__", None) or ())


def _identity(folder: Path) -> tuple[int, int] | None:
    """``(device, inode)`` of ``folder``, or None when it is not there."""
    try:
        st = os.stat(folder)
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


def from_first_contact(t) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Each measured curve of targets ``t`` (a study's, or one test series') from its first contact
    (the detector's, as the targets stage found it): (name, travel_m, force_N)."""
    if t is None or not t.curves or t.detail is None:
        return []
    contact = dict(zip(t.detail.per_curve["name"].astype(str), t.detail.per_curve["contact_index"]))
    out = []
    for c in t.curves:
        x, f = np.asarray(c.displacement_m, float), np.asarray(c.force_N, float)
        i0 = max(int(contact.get(c.name, 0)), 0)
        out.append((c.name, x[i0:] - x[i0], f[i0:]))
    return out


def call_plot(fn: Callable, *args, **kwargs):
    """Call another module's plot function and get a Figure whether it returns one or an Axes."""
    out = fn(*args, **kwargs)
    if hasattr(out, "savefig"):
        return out
    if hasattr(out, "figure"):
        return out.figure
    if isinstance(out, tuple) and out and hasattr(out[0], "savefig"):
        return out[0]
    raise TypeError(f"{getattr(fn, '__qualname__', fn)} returned {type(out).__name__}, not a Figure")
