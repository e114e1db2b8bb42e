"""Stage ``factorial``: the full factorial on the range the ascent chose, and its runs (paper Table 5).

Needs the ascent (levels and held values) and reads the simulation settings. Writes
``levels.csv`` (factor, level1..levelN, SI), ``design.csv`` and ``results.csv``. Runs that are not
ok are kept and logged; the surrogate learns from the ok ones. With test series each point runs
on every series (``results.csv``: one row per point, :func:`bondcal.study.responses.simulate`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..stage import Stage, method_is

if TYPE_CHECKING:
    import pandas as pd

    from ..files import StageFolder
    from ..stage import StageContext


@dataclass
class FactorialOutcome:
    """The full factorial of a study.

    Attributes
    ----------
    runs : DataFrame
        Its runs (``results.csv`` columns; from the store, exact, when a stage reads them).
    levels : DataFrame
        ``factor``, ``level1`` ... ``levelN`` (SI), as shown in the paper's Table 5.
    design : DataFrame
        ``run`` + factor columns (SI).
    """

    runs: "pd.DataFrame | None"
    levels: "pd.DataFrame | None"
    design: "pd.DataFrame | None" = None

    @property
    def factors(self) -> list[str]:
        """The varied factors, in the design's order."""
        return [str(f) for f in self.levels["factor"]] if self.levels is not None else []

    def summary(self) -> dict[str, Any]:
        return {"runs": len(self.runs), "ok": int((self.runs["status"] == "ok").sum())}

    @classmethod
    def load(cls, folder: "StageFolder") -> "FactorialOutcome":
        return cls(folder.runs(), folder.csv("levels.csv", columns=("factor",)),
                   folder.csv("design.csv", required=False))


def run(ctx: "StageContext") -> FactorialOutcome:
    import pandas as pd

    from ...core.parameters import PARAMETERS
    from ...doe.designs import Factor, full_factorial

    ascent = ctx.result("ascent")
    levels, held = ascent.levels, ascent.held
    factors = [Factor(k, min(v), max(v), PARAMETERS[k].unit) for k, v in levels.items()]
    design = full_factorial(factors, levels=levels, randomize=False)
    n = max(len(v) for v in levels.values())
    lv = pd.DataFrame([{"factor": k, **{f"level{i + 1}": x for i, x in enumerate(v)}} for k, v in levels.items()])
    lv = lv.reindex(columns=["factor"] + [f"level{i + 1}" for i in range(n)])
    ctx.folder.write_csv("levels.csv", lv)
    ctx.folder.write_csv("design.csv", design.natural)
    from ..responses import simulate

    runs = simulate(ctx, [{**p, **held} for p in design.points()])
    ctx.folder.write_csv("results.csv", runs)
    n_ok = int((runs["status"] == "ok").sum())
    if n_ok < len(runs):
        ctx.note(f"{len(runs) - n_ok} of {len(runs)} runs are not ok; the surrogate learns from the {n_ok} ok runs")
    return FactorialOutcome(runs, lv, design.natural)


def table(folder: "StageFolder") -> "pd.DataFrame":
    """The factorial runs (from the store, pending ones included)."""
    return folder.runs()


STAGE = Stage("factorial", run=run, load=FactorialOutcome.load, needs=("ascent",),
              config=("model", "engine", "series", "target.features"),
              table=table, used=method_is("paper"), doc="full factorial on the ascent's range")
