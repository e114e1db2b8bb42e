"""Assemble the report of a study folder: sections in the paper's order, then the run log.

Each ``_section_*`` function reads what its stage wrote (through :class:`StudyFolder`), turns it
into :class:`Table` objects and figures, states the stage's decisions, and says what is missing.
A section never stops the report: an exception inside one is shown in that section (a bug still
shows its type and message) and the rest renders. Nothing is written to ``report/report.html``
until the whole page exists in memory; it is then written to a temporary file and renamed.
"""

from __future__ import annotations

import datetime as _dt
import importlib
import json
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import __version__
from ..crushing import detect_crushing
from ..errors import BondcalError
from ..parameters import PAPER_FACTORS, PARAMETERS, RESPONSES, resolve
from . import figures as F
from .data import StudyFolder
from .html import Section, cards_html, decision_html, esc, figure_html, page, problem_html
from ..atomic import atomic_write_text
from .tables import Table, column_label, factor_order, format_cell, unit_text

RESP = list(RESPONSES)  # ["crushing_displacement_m", "crushing_load_N"]
_SYMBOL = {k: s for s, k in PAPER_FACTORS.items()}

#: Section ids in page order (the browser test checks every one is present).
SECTION_IDS = ("summary", "targets", "model", "screening", "ascent", "factorial", "surrogate",
               "inverse", "calibrated", "runlog")


def _optional_module(module: str):
    """The module if installed, else None."""
    try:
        return importlib.import_module(module)
    except ImportError:
        return None


def _optional(module: str, name: str) -> Callable | None:
    """``module.name`` if that analysis module is installed and has it, else None."""
    try:
        mod = importlib.import_module(module)
    except ImportError:
        return None
    return getattr(mod, name, None)


def _call_plot(fn: Callable, *args, **kwargs):
    """Call another module's plot function and get a Figure whether it returns one or an Axes."""
    out = fn(*args, **kwargs)
    if hasattr(out, "savefig"):
        return out
    if hasattr(out, "figure"):
        return out.figure
    if isinstance(out, tuple) and out and hasattr(out[0], "savefig"):
        return out[0]
    raise TypeError(f"{getattr(fn, '__qualname__', fn)} returned {type(out).__name__}, not a Figure")


class _Report:
    def __init__(self, root: Path):
        self.study = StudyFolder(root)
        self.root = self.study.root
        self.out = self.root / "report"
        self.tables: list[Table] = []
        self.figures: list[F.FigureFile] = []
        self.config = self.study.config()
        self.targets = self.study.json("targets", "targets.json", required=False) or self._config_targets()
        self.measured: list[tuple[str, np.ndarray, np.ndarray]] = []
        self._figure_failures: list[str] = []
        self.model = self._model()

    # -- helpers ----------------------------------------------------------------------------
    def _config_targets(self) -> dict | None:
        t = self.config.get("target", {})
        if all(r in t for r in RESP):
            return {r: float(t[r]) for r in RESP} | {"source": "values"}
        return None

    def _model(self) -> dict:
        try:
            return resolve(self.config.get("model", {}), owner="study.toml [model]")
        except BondcalError as exc:
            self.study._note("study", "study.toml", "corrupt", str(exc))
            return resolve({})

    def table(self, t: Table) -> str:
        t.to_csv(self.out / "tables" / f"{t.name}.csv")
        self.tables.append(t)
        return t.to_html()

    def figure(self, name: str, make: Callable[[], Any] | None, caption: str, narrow: bool = False,
               external: Callable[[Path], Any] | None = None, both: bool = False) -> str:
        """Draw (``make() -> Figure``) or let another module draw (``external(path)``) a figure."""
        try:
            if external is not None:
                ff = F.save_external(external, name, self.out / "figures", both=both)
            else:
                ff = F.save_figure(make(), name, self.out / "figures")
        except BondcalError as exc:
            self._figure_failures.append(name)
            return problem_html([], f"Figure '{name}' not drawn: {exc}")
        except Exception as exc:  # a plotting bug elsewhere must not take the section's tables down
            self._figure_failures.append(name)
            return problem_html([], f"Figure '{name}' failed: {type(exc).__name__}: {exc}")
        self.figures.append(ff)
        return figure_html(ff, caption, narrow)

    def missing(self, sec: Section, stages: tuple[str, ...], until: str | None = None) -> None:
        probs = [p for s in stages for p in self.study.problems_of(s)]
        if probs:
            if any(p.kind != "rebuilt" for p in probs):
                sec.complete = False
            hint = (f"Run the study up to this stage: bondcal run {self.root}/study.toml --until {until}"
                    if until and any(p.kind == "missing" for p in probs) else "")
            sec.blocks.insert(0, problem_html(probs, hint))

    def decisions(self, sec: Section, stage: str) -> None:
        for d in self.study.decisions(stage):
            sec.add(decision_html(d))

    def factors_of(self, df: pd.DataFrame) -> list[str]:
        return factor_order(df.columns)

    # -- sections ---------------------------------------------------------------------------
    def s_targets(self) -> Section:
        sec = Section("targets", "Measured curves and the target",
                      "Uniaxial compression of single granules (paper Fig. 3): every measured curve, "
                      "its crushing point from the shared detector, and the target with its spread.")
        curves, result = self._read_measured()
        per = result.per_curve if result is not None else self.study.csv(
            "targets", "per_curve.csv", required=False, columns=("crushing_displacement_m", "crushing_load_N"))
        t = self.targets
        if t is None:
            self.study._note("targets", "stages/targets/targets.json", "missing", "no target yet")
        else:
            std, ci = t.get("std") or {}, t.get("ci95") or {}
            frame = pd.DataFrame({"statistic": ["mean (target)", "standard deviation", "95 % CI half-width"],
                                  **{r: [float(t.get(r)), float(std.get(r, np.nan)), _ci_half(ci.get(r))] for r in RESP}})
            src = t.get("source", "curves" if per is not None else "values")
            n = t.get("n_curves", len(per) if per is not None else None)
            tab = Table("targets", "Target and its spread over the repeats", frame,
                        notes=[f"Source: {src}" + (f", {n} curves" if n else "") + "."])
            sec.add(self.table(tab))
        fig = ""
        caption = "Fig. 3 — measured force-travel curves from first contact, crushing points and target."
        plot_targets = _optional("bondcal.experiment", "plot_targets")
        if result is not None and plot_targets is not None:
            fig = self.figure("measured_curves", None, caption,
                              external=lambda path: plot_targets(result, curves, path))
        elif per is not None:
            fig = self.figure("measured_curves", lambda: F.measured_curves(self.measured, per, t), caption)
        if per is not None:
            cols = [c for c in ("name", "crushing_displacement_m", "crushing_load_N", "outlier") if c in per]
            if "name" in per:  # Specimen 2 before Specimen 10
                per = per.iloc[sorted(range(len(per)), key=lambda i: _natural(str(per["name"].iloc[i])))]
            tab = self.table(Table("per_curve", "Crushing point of each measured curve", per[cols]))
            sec.add(f'<div class="grid2"><div>{fig}</div><div class="small">{tab}</div></div>')
        else:
            sec.add(fig)
        self.decisions(sec, "targets")
        self.missing(sec, ("targets",), "targets")
        return sec

    def _read_measured(self):
        """Measured curves named in study.toml, read and analysed by bondcal.experiment.

        Sets ``self.measured`` (curves from first contact, for the calibrated-curve figure) and
        returns ``(curves, TargetResult)`` or ``([], None)``.
        """
        tconf = self.config.get("target", {})
        files = tconf.get("curves") or []
        if isinstance(files, str):
            files = [files]
        if not files:
            return [], None
        read_curves = _optional("bondcal.experiment", "read_curves")
        compute_targets = _optional("bondcal.experiment", "compute_targets")
        if read_curves is None or compute_targets is None:
            self.study._note("targets", "study.toml [target] curves", "missing",
                             "bondcal.experiment is not installed; curves not drawn")
            return [], None
        paths = []
        for f in files:
            p = Path(f)
            if any(ch in f for ch in "*?["):
                paths += sorted(self.root.glob(f))
            else:
                paths.append(p if p.is_absolute() else self.root / p)
        drop = float(tconf.get("drop_fraction", self.model.get("loading.drop_fraction", 0.3)))
        thr = float(tconf.get("contact_threshold_N", 0.05))
        try:
            if not paths:
                raise BondcalError(f"no file matches {', '.join(files)}")
            curves = read_curves(paths, **(tconf.get("reader") or {}))
            result = compute_targets(curves, drop_fraction=drop, contact_threshold_N=thr)
        except BondcalError as exc:
            self.study._note("targets", "study.toml [target] curves", "corrupt", str(exc))
            return [], None
        for c in curves:
            x, f = np.asarray(c.displacement_m, float), np.asarray(c.force_N, float)
            cp = detect_crushing(x, f, drop_fraction=drop, contact_threshold_N=thr, source=c.name)
            i0 = max(cp.contact_index, 0)
            self.measured.append((c.name, x[i0:] - x[i0], f[i0:]))
        return curves, result

    def s_model(self) -> Section:
        sec = Section("model", "Materials and model parameters",
                      "Table 1 of the paper: material and interaction properties used by every run, "
                      "and the DEM model of the granule (fraction spheres and their bonds).")
        overrides = self.config.get("model", {})
        props = [("poisson_ratio", "Poisson's ratio"), ("density", "density (kg/m^3)"),
                 ("shear_modulus", "shear modulus (Pa)"), ("restitution", "coefficient of restitution"),
                 ("static_friction", "static friction coefficient"),
                 ("rolling_friction", "rolling friction coefficient")]
        t1 = pd.DataFrame({"parameter": [lab for _, lab in props],
                           "granule (fraction spheres)": [float(self.model[f"particle.{k}"]) for k, _ in props],
                           "platen / granule-platen": [float(self.model[f"platen.{k}"]) for k, _ in props]})
        pic = self.figure("granule", self._granule_figure, "Granule model: fraction spheres and bonds at formation.",
                          narrow=True)
        sec.add(f'<div class="grid2"><div>{self.table(Table("table1_materials", "Table 1 — material parameters", t1, notes=["Restitution and friction of the platen column are granule-platen interaction values."]))}</div><div>{pic}</div></div>')
        rows = []
        for key, p in PARAMETERS.items():
            if key.split(".")[0] in ("particle", "platen"):
                continue
            v = self.model[key]
            rows.append({"key": key, "symbol": _SYMBOL.get(key, ""), "value": v if isinstance(v, str) else float(v),
                         "unit": p.unit if p.unit not in ("", "-") else "",
                         "set by": "study.toml" if key in overrides else "default", "description": p.description})
        tab = Table("model_parameters", "Model parameters (SI) — granule, packing, bonds at the centre of the "
                    "screening ranges unless a stage varies them, loading", pd.DataFrame(rows))
        sec.add(self.table(tab))
        self.missing(sec, ("study",))
        return sec

    def _granule_figure(self):
        """The packing of the study's model with the bonds the engine forms on it (B's picture)."""
        plot_granule = _optional("bondcal.report.granule", "plot_granule")
        granule_for = _optional("bondcal.dem.compression", "granule_for")
        if plot_granule is None or granule_for is None:
            raise BondcalError("the DEM packing or the granule-picture module is not installed")
        granule = granule_for(self.model)  # the built-in engine's packing and bonds at formation
        with F.style():
            return _call_plot(plot_granule, granule.packing, granule.bonds)

    def s_screening(self) -> Section:
        sec = Section("screening", "Plackett-Burman screening",
                      "Two levels per factor, dummy columns for the error (Table 2); the Design-Expert "
                      "style ANOVA of each response (Table 3) and the Pareto chart of the effects.")
        res = self.study.csv("screening", "results.csv", columns=("status",))
        if res is not None:
            cols = ["run"] + self.factors_of(res) + [c for c in ("status", *RESP) if c in res]
            sec.add(self.table(Table("table2_plackett_burman", "Table 2 — Plackett-Burman design and results",
                                     res[cols], notes=_status_notes(res))))
        anovas = self._anovas(res)
        for r, (tab, html_block) in anovas.items():
            sec.add(html_block)
        if anovas:
            pareto = _optional("bondcal.doe.plots", "pareto_chart")
            results = list(self._screening_results.values())
            ext = (lambda path: pareto(results, path)) if pareto is not None and len(results) == len(anovas) else None
            sec.add(self.figure("pareto", lambda: F.pareto_from_anova({r: a for r, (a, _) in anovas.items()}),
                                "Pareto chart of standardised effects (|t| of the coded coefficients) with the "
                                "t limit at alpha = 0.05 and the Bonferroni limit.", external=ext))
        self.decisions(sec, "screening")
        self.missing(sec, ("screening",), "screening")
        return sec

    def _anovas(self, res: pd.DataFrame | None) -> dict[str, tuple[pd.DataFrame, str]]:
        out = {}
        self._screening_results = {}
        screening_anova = _optional("bondcal.doe.anova", "screening_anova")
        coded = self.study.csv("screening", "coded.csv", required=False)
        for r in RESP:
            result = None
            if screening_anova is not None and coded is not None and res is not None and r in res:
                dummies = [c for c in coded.columns if c.startswith("D") and c[1:].isdigit()]
                factors = [c for c in coded.columns if c not in dummies and c != "run"]
                try:
                    result = screening_anova(coded, res[r], factors=factors, dummies=dummies, response_name=r)
                except BondcalError:
                    result = None
            if result is not None:
                self._screening_results[r] = result
                t = Table.from_result(f"table3_anova_{r}", f"Table 3 — ANOVA of {column_label(r)}", result)
                out[r] = (t.frame, self.table(t))
                continue
            df = self.study.csv("screening", f"anova_{r}.csv", required=res is not None)
            if df is not None:
                t = Table(f"table3_anova_{r}", f"Table 3 — ANOVA of {column_label(r)}", df)
                out[r] = (df, self.table(t))
        return out

    def s_ascent(self) -> Section:
        sec = Section("ascent", "Steepest ascent",
                      "From the centre of the screening ranges along the path set by the significant "
                      "effects (Table 4); the error to the target falls, then rises again.")
        steps = self.study.csv("ascent", "steps.csv", columns=("step",))
        if steps is None:
            steps = self._rebuild_steps()
        if steps is not None:
            steps = steps[["step"] + self.factors_of(steps) + [c for c in steps.columns if c != "step" and c not in PARAMETERS]]
            best = None
            if "rel_error_weighted" in steps and steps["rel_error_weighted"].notna().any():
                best = int(steps.loc[steps["rel_error_weighted"].astype(float).idxmin(), "step"])
            t = Table("table4_steepest_ascent", "Table 4 — steepest ascent steps, results and relative errors",
                      steps.assign(best=steps["step"] == best) if best is not None else steps,
                      notes=["y1, y2: relative errors (%) to the target; y: their weighted sum, paper eq. 7."],
                      highlight="best" if best is not None else None)
            sec.add(self.table(t))
            if "rel_error_weighted" in steps:
                sec.add(self.figure("ascent_errors", lambda: F.ascent_errors(steps, best),
                                    "Relative error to the target along the ascent path."))
        self.decisions(sec, "ascent")
        self.missing(sec, ("ascent",), "ascent")
        return sec

    def _rebuild_steps(self) -> pd.DataFrame | None:
        """Table 4 from the ascent's stored runs and the target (paper eq. 7), when steps.csv is lost."""
        prob = [p for p in self.study.problems_of("ascent") if p.path.endswith("steps.csv")]
        res = self.study.csv("ascent", "results.csv", required=False, columns=("status",))
        if res is None:
            res = self.study._rebuild("ascent", "results.csv")
        if res is None or not self.targets or not prob:
            return None
        from ..doe.objective import relative_error, weighted_relative_error

        weights = (self.config.get("inverse") or {}).get("weights")
        steps = res[self.factors_of(res) + RESP].copy()
        steps.insert(0, "step", res["run"].to_numpy() if "run" in res else np.arange(1, len(res) + 1))
        tv = [float(self.targets[r]) for r in RESP]
        steps["rel_error_crushing_displacement"] = relative_error(steps[RESP[0]], tv[0])
        steps["rel_error_crushing_load"] = relative_error(steps[RESP[1]], tv[1])
        steps["rel_error_weighted"] = weighted_relative_error(steps[RESP].to_numpy(float), tv, weights)
        self.study.problems.remove(prob[0])
        self.study._note("ascent", prob[0].path, "rebuilt",
                         f"{prob[0].kind} ({prob[0].detail}); rebuilt from the ascent runs and the target (eq. 7)")
        return steps

    def _rebuild_levels(self, res: pd.DataFrame) -> pd.DataFrame | None:
        """Table 5 from the distinct factor values of the factorial runs, when levels.csv is lost."""
        prob = [p for p in self.study.problems_of("factorial") if p.path.endswith("levels.csv")]
        facs = [f for f in self.factors_of(res) if res[f].nunique() > 1]
        if not prob or not facs:
            return None
        vals = {f: sorted(res[f].unique()) for f in facs}
        if len({len(v) for v in vals.values()}) != 1:
            return None
        out = pd.DataFrame([{"factor": f, **{f"level{i + 1}": x for i, x in enumerate(v)}} for f, v in vals.items()])
        self.study.problems.remove(prob[0])
        self.study._note("factorial", prob[0].path, "rebuilt",
                         f"{prob[0].kind} ({prob[0].detail}); rebuilt from the factorial runs")
        return out

    def s_factorial(self) -> Section:
        sec = Section("factorial", "Full factorial",
                      "Every combination of the levels (Table 5) inside the range the ascent bracketed; "
                      "these runs train the surrogate.")
        levels = self.study.csv("factorial", "levels.csv", columns=("factor",))
        res = self.study.csv("factorial", "results.csv", columns=("status",))
        if levels is None and res is not None:
            levels = self._rebuild_levels(res)
        if levels is not None:
            sec.add(self.table(Table("table5_factorial_levels", "Table 5 — factor levels of the full factorial",
                                     _levels_display(levels), row_key="factor",
                                     notes=["CSV in SI (bond radius in m); shown in the unit of each label."])))
        if res is not None:
            facs = [f for f in (list(levels["factor"]) if levels is not None else self.factors_of(res)) if f in res]
            n_ok = int((res["status"] == "ok").sum())
            sec.add(f'<p>{len(res)} runs, {n_ok} ok' + (f', {len(res) - n_ok} not ok (left out of the plots '
                    'and the training)' if n_ok < len(res) else "") + ".</p>")
            if facs and n_ok:
                sec.add(self.figure("main_effects", lambda: F.main_effects(res, facs, RESP, self.targets),
                                    "Main effects: mean response (± 1 s.d.) at each level; target dashed."))
                for r in RESP:
                    sec.add(self.figure(f"interactions_{r}", lambda r=r: F.interactions(res, facs, r, self.targets),
                                        f"Two-factor interactions of {column_label(r)}; target dashed."))
            tab = Table("factorial_results", "Full factorial design and results", res[["run"] + facs + [c for c in ("status", *RESP) if c in res]])
            tab.to_csv(self.out / "tables" / "factorial_results.csv")
            sec.add('<p class="csv">All runs: <code>tables/factorial_results.csv</code></p>')
        self.decisions(sec, "factorial")
        self.missing(sec, ("factorial",), "factorial")
        return sec

    def s_surrogate(self) -> Section:
        sec = Section("surrogate", "Surrogate model (PSO-BP network)",
                      "A one-hidden-layer network (tansig, linear output) initialised by particle swarm "
                      "optimisation and trained by back-propagation on the factorial runs (Fig. 6, Fig. 7), "
                      "compared with baseline surrogates.")
        doc = self.study.json("surrogate", "model.json")
        sur = self._load_surrogate()
        if doc is not None:
            left = self.table(Table("network_structure", "Network structure and training", _structure(doc)))
            right = ""
            per_split = _r_per_split(doc)
            if per_split is not None:
                right = self.table(Table("r_per_split", "Correlation coefficient R per data set (outputs pooled, "
                                         "and per output) and MSE", per_split,
                                         notes=["The paper reports R = 0.98057 (training), 0.95781 (validation), "
                                                "0.96724 (test), 0.97459 (all)."]))
            sec.add(f'<div class="grid2"><div class="small">{left}</div><div class="small">{right}</div></div>')
        trials = self.study.csv("surrogate", "hidden_trials.csv", required=False)
        if trials is None and doc is not None and isinstance((doc.get("state") or {}).get("hidden_trials"), (list, dict)):
            trials = pd.DataFrame(doc["state"]["hidden_trials"])
        if trials is not None and len(trials):
            sec.add(self.table(Table("hidden_trials", "Hidden-layer size trials (paper eq. 4: j = sqrt(i + k) + z)", trials)))
        plots = _optional("bondcal.surrogate", "plots") or _optional_module("bondcal.surrogate.plots")
        pred = self._predictions(doc)
        cap6 = "Fig. 6 — network outputs against targets per data set, fit line and R."
        cap7 = "Fig. 7 — relative error of the network on the validation and test runs."
        if sur is not None and plots is not None:
            sec.add(self.figure("regression", None, cap6,
                                external=lambda p: plots.regression_plot(sur, p, formats=("png", "svg")), both=True))
            sec.add(self.figure("relative_errors", None, cap7,
                                external=lambda p: plots.relative_error_plot(sur, p, formats=("png", "svg")), both=True))
            if getattr(sur, "pso_history_", None) is not None:
                sec.add(self.figure("pso_convergence", None,
                                    "PSO convergence (best training MSE per iteration) and training performance per epoch.",
                                    external=lambda p: plots.convergence_plot(sur, p, formats=("png", "svg")), both=True))
        elif pred is not None:
            sec.add(self.figure("regression", lambda: F.regression_panels(pred, RESP), cap6))
            if {"validation", "test"} & set(pred["split"]):
                sec.add(self.figure("relative_errors", lambda: F.relative_errors(pred, RESP), cap7))
        comp = self.study.csv("surrogate", "comparison.csv")
        if comp is not None:
            hl = "best" if "best" in comp and comp["best"].dtype == bool else None
            sec.add(self.table(Table("surrogate_comparison", "Surrogates compared by k-fold cross-validation "
                                     "(RMSE in the response's SI unit)", comp, highlight=hl)))
        self.decisions(sec, "surrogate")
        self.missing(sec, ("surrogate",), "surrogate")
        return sec

    def _load_surrogate(self):
        load = _optional("bondcal.surrogate.serialize", "load_surrogate")
        p = self.study.path("surrogate", "model.json")
        if load is None or not p.is_file():
            return None
        try:
            return load(p)
        except BondcalError as exc:
            self.study._note("surrogate", self.study.rel(p), "corrupt", str(exc))
            return None

    def _predictions(self, model: dict | None) -> pd.DataFrame | None:
        pred = self.study.csv("surrogate", "predictions.csv", required=False)
        if pred is not None and "split" in pred and all(r in pred and f"predicted_{r}" in pred for r in RESP):
            return pred
        return None

    def s_inverse(self) -> Section:
        sec = Section("inverse", "Inverse calibration and DEM verification",
                      "Parameter sets for which the surrogate predicts the target (paper eq. 7), each "
                      "simulated again by the DEM engine (Table 6).")
        cand = self.study.csv("inverse", "candidates.csv", columns=("candidate",))
        if cand is not None:
            cols = ["candidate"] + self.factors_of(cand) + [c for c in cand.columns if c not in PARAMETERS and c != "candidate"]
            sec.add(self.table(Table("inverse_candidates", "Candidates of the inverse search (surrogate predictions)", cand[cols])))
        ver = self.study.csv("verification", "results.csv", columns=("status",))
        best = self.study.json("verification", "best.json")
        if ver is not None:
            facs = self.factors_of(ver)
            cols = [c for c in ["candidate", *facs, *RESP, "rel_error_crushing_displacement",
                                "rel_error_crushing_load", "rel_error_weighted", "status"] if c in ver]
            t6 = ver[cols].copy()
            hl = None
            if best and "candidate" in t6:
                t6["best"] = t6["candidate"] == best.get("candidate")
                hl = "best"
            sec.add(self.table(Table("table6_verification", "Table 6 — candidates verified by DEM", t6,
                                     notes=["y1, y2: relative errors (%) of the DEM responses to the target; "
                                            "y: their weighted sum, paper eq. 7 (the paper's Table 6 prints the plain sum)."],
                                     highlight=hl)))
        self.decisions(sec, "inverse")
        self.decisions(sec, "verification")
        self.missing(sec, ("inverse", "verification"), "verification")
        return sec

    def s_calibrated(self) -> tuple[Section, dict | None]:
        sec = Section("calibrated", "Calibrated parameters",
                      "The verified candidate closest to the target, and its simulated force-travel curve "
                      "over the measured curves.")
        best = self.study.json("verification", "best.json", required=False)
        if best is None:
            self.study._note("calibrated", "stages/verification/best.json", "missing", "no verified candidate yet")
        else:
            params = best.get("parameters", {})
            rows = [{"key": k, "symbol": _SYMBOL.get(k, ""), "value": float(params[k]),
                     "unit": PARAMETERS[k].unit if k in PARAMETERS else "",
                     "display": f"{format_cell(float(params[k]), k)} {unit_text(k)}".strip()}
                    for k in factor_order(params) + [k for k in params if k not in PARAMETERS]]
            sec.add(self.table(Table("calibrated_parameters", "Calibrated bond parameters (SI; display units on the right)",
                                     pd.DataFrame(rows))))
            resp = best.get("responses", {})
            if resp and self.targets:
                cmp = pd.DataFrame([{"response": r, "label": column_label(r), "target": float(self.targets[r]),
                                     "DEM": float(resp.get(r, np.nan)),
                                     "rel_error": abs(resp.get(r, np.nan) - self.targets[r]) / self.targets[r]}
                                    for r in RESP])
                sec.add(self.table(Table("calibrated_responses", "Calibrated responses against the target",
                                         cmp, row_key="response")))
            curve = self._best_curve(best)
            if curve is None:
                sec.add(problem_html([], "The curve of the verification run is not in curves/; only the crushing point is drawn."))
            sec.add(self.figure("calibrated_curve",
                                lambda: F.calibrated_curve(self.measured, curve, self.targets, resp if resp else None),
                                "Force-travel curve of the calibrated granule over the measured curves."))
        self.missing(sec, ("calibrated",), "verification")
        return sec, best

    def _best_curve(self, best: dict) -> dict | None:
        key = best.get("run_key")
        if not key:
            ver = self.study.csv("verification", "results.csv", required=False)
            if ver is not None and "run_key" in ver:
                sel = ver
                if best.get("run_id") and "run_id" in ver:
                    sel = ver[ver["run_id"] == best["run_id"]]
                elif "candidate" in ver:
                    sel = ver[ver["candidate"] == best.get("candidate")]
                if len(sel):
                    key = sel["run_key"].iloc[0]
        return self.study.curve(key) if isinstance(key, str) else None

    def s_runlog(self) -> Section:
        sec = Section("runlog", "Run log",
                      "Every simulation of the study as the store holds it, and the study's events.")
        runs = self.study.runs()
        if runs is not None and len(runs):
            sec.add(self.table(Table("run_summary", "Runs by engine and status", _run_summary(runs))))
            bad = runs[runs["status"] != "ok"] if "status" in runs else runs.iloc[0:0]
            if len(bad):
                cols = [c for c in ("run_key", "status", "message", "engine", "wall_s") if c in bad]
                sec.add(self.table(Table("failed_runs", f"Runs that did not give a crushing point ({len(bad)})",
                                         bad[cols].head(200))))
        events = self.study.log()
        if events:
            sec.add(self.table(Table("stage_times", "Stages (from log.jsonl)", _stage_times(events))))
        self.missing(sec, ("store",))
        return sec

    # -- page -------------------------------------------------------------------------------
    def build(self) -> Path:
        sections: list[Section] = []
        builders = [self.s_targets, self.s_model, self.s_screening, self.s_ascent, self.s_factorial,
                    self.s_surrogate, self.s_inverse, self.s_calibrated, self.s_runlog]
        best = None
        for b in builders:
            self._figure_failures.clear()
            try:
                out = b()
            except Exception as exc:  # one section's bug must not take the page down; show it
                name = b.__name__[2:]
                out = Section(name, name.capitalize(), complete=False)
                out.add(problem_html([], f"This section failed: {type(exc).__name__}: {exc}"))
                out.add(f"<pre style='font-size:.7rem;overflow:auto'>{esc(traceback.format_exc(limit=4))}</pre>")
            if isinstance(out, tuple):
                out, best = out
            if self._figure_failures:
                out.complete = False
            sections.append(out)
        missing = [s.title for s in sections if not s.complete]
        study_name = self.config.get("study", {}).get("name") or self.root.name
        summary = self._summary(best, missing)
        facts = [("study", str(study_name)), ("profile", str(self.config.get("study", {}).get("profile", "—"))),
                 ("engine", str(self.config.get("engine", {}).get("name", "—"))), ("bondcal", __version__)]
        now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        footer = (f"Generated by bondcal {esc(__version__)} on {now} from <code>{esc(self.root)}</code>. "
                  "Tables as CSV in <code>report/tables/</code>, figures as PNG and SVG in <code>report/figures/</code>.")
        doc = page(f"Calibration report — {study_name}",
                   "Bonded-particle model parameters from uniaxial compression of single granules "
                   "(workflow of Du et al. 2021: Plackett-Burman, steepest ascent, full factorial, PSO-BP, inverse, DEM verification)",
                   facts, summary, sections, footer)
        target = self.out / "report.html"
        atomic_write_text(target, doc)
        atomic_write_text(self.out / "problems.json", json.dumps(
            [p.__dict__ for p in self.study.problems], indent=1))
        return target

    def _summary(self, best: dict | None, missing: list[str]) -> str:
        cards = []
        t = self.targets
        if t:
            cards.append(("target", f"{t['crushing_displacement_m'] * 1e3:.3f} mm · {t['crushing_load_N']:.2f} N",
                          f"source: {t.get('source', '—')}"))
        if best:
            e = best.get("rel_error_weighted")
            cards.append(("calibration error (eq. 7)", f"{100 * e:.2f} %" if isinstance(e, (int, float)) else "—",
                          f"candidate {best.get('candidate', '—')}, verified by DEM"))
            p = best.get("parameters", {})
            if "bond.radius" in p:
                cards.append(("bond radius X5", f"{p['bond.radius'] * 1e3:.3f} mm",
                              ", ".join(f"{_SYMBOL.get(k, k)} {format_cell(float(v), k)}" for k, v in p.items()
                                        if k != "bond.radius")))
        runs = self.study.runs() if (self.root / "store.sqlite").is_file() else None
        if runs is not None:
            nok = int((runs["status"] == "ok").sum()) if "status" in runs else len(runs)
            wall = float(pd.to_numeric(runs.get("wall_s", pd.Series(dtype=float)), errors="coerce").sum())
            cards.append(("simulations", f"{len(runs)}", f"{nok} ok, {len(runs) - nok} not ok; {format_cell(wall)} s engine time"))
        cards.append(("report", "complete" if not missing else f"{len(missing)} part(s) missing",
                      "; ".join(missing) if missing else "every stage present"))
        return f'<section id="summary" data-complete="{str(not missing).lower()}">' + cards_html(cards) + "</section>"


def _natural(text: str) -> list:
    """Sort key that orders embedded numbers by value."""
    import re

    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def _ci_half(ci: Any) -> float:
    if ci is None:
        return np.nan
    if isinstance(ci, (list, tuple)) and len(ci) == 2:
        return (float(ci[1]) - float(ci[0])) / 2
    return float(ci)


def _status_notes(res: pd.DataFrame) -> list[str]:
    if "status" not in res:
        return []
    bad = res[res["status"] != "ok"]
    return [f"Run {r.run}: {r.status}" + (f" ({r.message})" if "message" in res and isinstance(r.message, str) else "")
            for r in bad.itertuples()]


def _levels_display(levels: pd.DataFrame) -> pd.DataFrame:
    """Levels (SI) with the paper's label of each factor (its display unit)."""
    out = levels.copy()
    out.insert(1, "label", [column_label(f) for f in out["factor"]])
    return out


def _structure(model: dict) -> pd.DataFrame:
    """Rows (item, value) describing a saved surrogate (bondcal-surrogate JSON)."""
    params = model.get("params") or {}
    data = model.get("data") or {}
    state = model.get("state") or {}
    n = (model.get("metrics") or {}).get("n") or {}
    rows = [("surrogate kind", model.get("kind")), ("file format", f"{model.get('format', '?')} v{model.get('version', '?')}"),
            ("inputs (factors)", ", ".join(map(str, data.get("factor_names", [])))),
            ("outputs (responses)", ", ".join(map(str, data.get("response_names", [])))),
            ("structure", f"{len(data.get('factor_names', []))} - {state.get('hidden', params.get('hidden', '?'))} - "
                          f"{len(data.get('response_names', []))} (tansig hidden layer, linear output)"
             if model.get("kind") in ("pso-bp", "bp") else None),
            ("scaling", "inputs and outputs mapped to [-1, 1] (mapminmax)" if model.get("kind") in ("pso-bp", "bp") else None),
            ("training runs", data.get("n_samples")),
            ("split (runs)", ", ".join(f"{k} {v}" for k, v in n.items()) if n else None),
            ("seed", model.get("seed"))]
    for k, v in params.items():
        if k in ("seed",):
            continue
        rows.append((k.replace("_", " "), ", ".join(map(str, v)) if isinstance(v, list) else v))
    hist = state.get("train_record") or {}
    for k in ("epochs", "stop", "stop_reason", "best_epoch"):
        if k in hist and not isinstance(hist[k], (list, dict)):
            rows.append((f"training {k.replace('_', ' ')}", hist[k]))
    return pd.DataFrame([{"item": k, "value": str(v)} for k, v in rows if v not in (None, "")])


def _r_per_split(model: dict) -> pd.DataFrame | None:
    """R per data set (pooled and per output) and MSE per output, from the model's metrics."""
    m = model.get("metrics") or {}
    r = m.get("R") or {}
    if not isinstance(r, dict) or not r:
        return None
    by_out = m.get("R_by_output") or {}
    mse = m.get("MSE") or m.get("mse") or {}
    n = m.get("n") or {}
    rows = []
    for k in ("train", "validation", "test", "all"):
        if k not in r:
            continue
        row = {"data set": k, "runs": n.get(k, np.nan), "R": float(r[k])}
        for resp, v in (by_out.get(k) or {}).items():
            row[f"R {column_label(resp).split(' (')[0]}"] = float(v)
        for resp, v in (mse.get(k) or {}).items() if isinstance(mse.get(k), dict) else []:
            name = column_label(resp).split(" (")[0]
            row[f"MSE {name} ({'m²' if resp.endswith('_m') else 'N²'})"] = float(v)  # SI, as in the CSV
        rows.append(row)
    out = pd.DataFrame(rows)
    if "runs" in out:
        out["runs"] = out["runs"].astype("Int64")
    return out


def _run_summary(runs: pd.DataFrame) -> pd.DataFrame:
    r = runs.copy()
    for c in ("engine", "engine_version", "status"):
        if c not in r:
            r[c] = "—"
    r["wall_s"] = pd.to_numeric(r.get("wall_s", np.nan), errors="coerce")
    g = r.groupby(["engine", "engine_version", "status"], dropna=False)
    out = g.agg(runs=("status", "size"), wall_s=("wall_s", "sum"), mean_wall_s=("wall_s", "mean")).reset_index()
    total = pd.DataFrame([{"engine": "all", "engine_version": "", "status": "all", "runs": len(r),
                           "wall_s": float(r["wall_s"].sum()), "mean_wall_s": float(r["wall_s"].mean())}])
    return pd.concat([out, total], ignore_index=True)


def _stage_times(events: list[dict]) -> pd.DataFrame:
    starts: dict[str, str] = {}
    rows = []
    for e in events:
        st, ev, tm = e.get("stage"), e.get("event"), e.get("time")
        if not st:
            continue
        if ev == "stage-start":
            starts[st] = tm
        elif ev == "stage-done":
            dur = e.get("wall_s")
            if not isinstance(dur, (int, float)):
                try:
                    dur = (_dt.datetime.fromisoformat(tm) - _dt.datetime.fromisoformat(starts.get(st, tm))).total_seconds()
                except (TypeError, ValueError):
                    dur = np.nan
            rows.append({"stage": st, "started": starts.get(st, ""), "finished": tm, "wall_s": dur,
                         "runs": e.get("runs", e.get("n_runs", ""))})
    if not rows:
        rows = [{"stage": e.get("stage", ""), "event": e.get("event", ""), "time": e.get("time", "")} for e in events[-50:]]
    df = pd.DataFrame(rows)
    return df[[c for c in df.columns if not (df[c].astype(str) == "").all()]]


def build_report(study_dir: str | Path) -> Path:
    """Write ``report/report.html`` (+ ``tables/*.csv``, ``figures/*.png|svg``) of a study folder.

    Parameters
    ----------
    study_dir : path
        The study folder (see docs/layout.md).

    Returns
    -------
    Path
        ``<study_dir>/report/report.html``.

    Raises
    ------
    BondcalError
        ``InputFileError`` when the folder is not a study; ``StoreError`` when its store is of
        another schema version. Missing or damaged stage files do not raise: the report says
        what is missing and renders the rest.
    """
    return _Report(Path(study_dir)).build()
