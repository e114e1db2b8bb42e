"""Stage ``screening``: the Plackett-Burman design (or the ``[screening] design``), its runs and the ANOVA of each response
(paper Tables 2-3), and the significant factors.

With ``[target] features`` or test series (docs/series.md) every fitted column
(:func:`bondcal.study.responses.response_names`) has its ANOVA, and a factor significant for any
of them is carried on.

Reads ``[factors]``, ``[screening]`` and the simulation settings (``[model]``, ``[engine]``).
Writes ``design.csv``, ``coded.csv``, ``results.csv``, ``anova_<response>.csv`` (with a series
``anova_<feature>@<series>.csv``) and ``anova.txt``
(the tables as Design-Expert prints them), ``anova.json`` (the fitted ANOVA, read back by the
ascent and the report: it is fitted once) and ``decision.json`` (``significant_factors``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ...columns import RESPONSE_NAMES, file_stem
from ...core.errors import InputFileError
from ..stage import Stage, method_is

if TYPE_CHECKING:
    import pandas as pd

    from ...doe.anova import ScreeningResult
    from ...doe.designs import Design, Factor
    from ..files import StageFolder
    from ..stage import ConfigView, StageContext

ANOVA = "anova.json"


def factors(config: "ConfigView", keys=None) -> "list[Factor]":
    """The screened factors of ``[factors]`` (config order), as design factors."""
    from ...core.parameters import PARAMETERS
    from ...doe.designs import Factor

    return [Factor(k, lo, hi, PARAMETERS[k].unit) for k, (lo, hi) in config.factors.items()
            if keys is None or k in keys]


def design(config: "ConfigView") -> "Design":
    """The screening design: ``[screening] design`` (a kind of :data:`bondcal.doe.registry.DESIGNS`;
    default Plackett-Burman) of ``[screening] runs``, in standard order (a random design: seed 0)."""
    from ...doe.registry import build_design

    s = config["screening"]
    return build_design(s["design"], factors(config), f"{config.path} [screening] design", runs=s["runs"],
                        seed=None if s["design"] == "pb" else 0, randomize=False)


@dataclass
class ScreeningOutcome:
    """The screening of a study.

    Attributes
    ----------
    runs : DataFrame
        The design's runs (``results.csv`` columns).
    anova : dict
        Response -> :class:`bondcal.doe.anova.ScreeningResult`, as fitted by the stage.
    significant : list of str
        The factors carried on (the decision, automatic or set in the config).
    design, coded : DataFrame
        The design in natural and coded units (``run`` + factors (+ dummies)).
    anova_tables : dict
        Response -> the ANOVA table as CSV (read only when ``anova.json`` is not there: a study
        folder written by an older bondcal).
    """

    runs: "pd.DataFrame | None"
    anova: "dict[str, ScreeningResult] | None"
    significant: list[str] | None
    design: "pd.DataFrame | None" = None
    coded: "pd.DataFrame | None" = None
    anova_tables: "dict[str, pd.DataFrame] | None" = None

    def summary(self) -> dict[str, Any]:
        return {"runs": len(self.runs)}

    @classmethod
    def load(cls, folder: "StageFolder") -> "ScreeningOutcome":
        from ...doe.anova import ScreeningResult

        runs = folder.runs()
        doc = folder.json(ANOVA, required=folder.strict)
        try:
            anova = {r: ScreeningResult.from_dict(v) for r, v in doc.items()} if doc else None
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            anova = folder.corrupt(ANOVA, f"is not an ANOVA written by bondcal ({type(exc).__name__}: {exc})")
        tables = None
        if not anova:
            anova = None
            tables = {r: t for r in RESPONSE_NAMES
                      if (t := folder.csv(f"anova_{r}.csv", required=runs is not None)) is not None}
        dec = folder.decision("significant_factors")
        return cls(runs, anova, list(dec["value"]) if dec else None,
                   folder.csv("design.csv", required=False), folder.csv("coded.csv", required=False), tables)


def run(ctx: "StageContext") -> ScreeningOutcome:
    from ...doe.anova import screening_anova
    from ..responses import response_names, simulate

    c, folder = ctx.config, ctx.folder
    s = c["screening"]
    d = design(c)
    folder.write_csv("design.csv", d.natural)
    folder.write_csv("coded.csv", d.coded)
    runs = simulate(ctx, d.points())
    folder.write_csv("results.csv", runs)
    ctx.require_ok(runs, "the ANOVA")
    names = response_names(c)
    which = "either response" if len(names) == 2 else "any fitted column"
    _require_features(runs, names)
    anova = {r: screening_anova(d, runs[r].to_numpy(float), alpha=s["alpha"], response_name=r) for r in names}
    for r, res in anova.items():
        folder.write_text(f"anova_{file_stem(r)}.csv", res.frame().to_csv(index=False, float_format="%.10g"))
    folder.write_text("anova.txt", "\n\n".join(res.to_text() for res in anova.values()) + "\n")
    folder.write_json(ANOVA, {r: res.to_dict() for r, res in anova.items()})
    sig: list[str] = []
    for res in anova.values():
        sig += [f for f in res.significant_factors if f not in sig]
    auto = [f for f in c.factors if f in sig]
    if s["significant_factors"]:
        chosen = list(s["significant_factors"])
        ctx.decide("significant_factors", chosen, False, "set in the config ([screening] significant_factors)",
                   automatic_value=auto)
    else:
        if not auto:
            raise InputFileError(f"stage 'screening': no factor is significant at alpha = {s['alpha']} for {which}; "
                                 f"widen the ranges or set [screening] significant_factors.")
        chosen = auto
        ctx.decide("significant_factors", auto, True, f"p < {s['alpha']} in the ANOVA of {which}")
    return ScreeningOutcome(runs, anova, chosen, d.natural, d.coded)


def _require_features(runs: "pd.DataFrame", names: list[str]) -> None:
    """Every ok run has every fitted column (a curve feature can be undefined on one curve: its
    ANOVA would be NaN)."""
    import numpy as np

    ok = runs[runs["status"] == "ok"]
    for r in names:
        bad = ok[~np.isfinite(ok[r].to_numpy(float))]
        if len(bad):
            raise InputFileError(f"stage 'screening': run {bad['run_id'].iloc[0]} has no {r} (its curve leaves "
                                 f"it undefined), so its ANOVA cannot be fitted; delete that feature from "
                                 f"[target] features or change [factors].")


def table(folder: "StageFolder") -> "pd.DataFrame":
    """The screening runs (from the store, pending ones included)."""
    return folder.runs()


STAGE = Stage("screening", run=run, load=ScreeningOutcome.load,
              config=("factors", "screening", "model", "engine", "series", "target.features"),
              table=table, used=method_is("paper"), doc="Plackett-Burman design, its runs, the ANOVA and the significant factors")
