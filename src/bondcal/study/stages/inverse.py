"""Stage ``inverse``: the factor sets for which the surrogate predicts the targets (paper eq. 7,
Table 6's candidates).

Reads ``[inverse]`` and the seed; needs the targets, the ascent (the factorial's box, searched)
and the surrogate (the one chosen for the inverse). Writes ``candidates.csv`` (best first:
factors, predicted responses, errors; :mod:`bondcal.columns`) and ``inverse.txt``. The search's
warnings (targets outside the data, too few distinct candidates) go to the log. With ``[target]
features`` or test series eq. 7 runs over every fitted column with its weight
(:func:`bondcal.study.responses.column_weights`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ... import columns
from ..stage import Stage, method_is

if TYPE_CHECKING:
    import pandas as pd

    from ..files import StageFolder
    from ..stage import StageContext


@dataclass
class InverseOutcome:
    """The inverse search of a study.

    Attributes
    ----------
    candidates : DataFrame
        ``candidate`` (1 = best), factor columns (SI), ``predicted_<response>``,
        ``rel_error_pct_<response>``, ``error_pct`` (eq. 7, %), ``sum_error_pct``.
    """

    candidates: "pd.DataFrame | None"

    def summary(self) -> dict[str, Any]:
        return {"candidates": len(self.candidates)}

    @classmethod
    def load(cls, folder: "StageFolder") -> "InverseOutcome":
        return cls(folder.csv("candidates.csv", columns=("candidate",)))


def run(ctx: "StageContext") -> InverseOutcome:
    import warnings

    from ...inference.calibrate import invert
    from ..responses import column_weights

    inv = ctx.config["inverse"]
    surrogate = ctx.result("surrogate").model()
    bounds = {k: (min(v), max(v)) for k, v in ctx.result("ascent").levels.items()}
    weights = column_weights(ctx.config)
    targets = {r: ctx.result("targets").values[r] for r in weights}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = invert(surrogate, targets, weights=weights, bounds=bounds, n_candidates=inv["candidates"],
                     n_starts=inv["starts"], seed=ctx.config.seed)
    for w in caught:
        ctx.note(str(w.message))
    cands = columns.from_inverse(res.candidates, list(weights))
    ctx.folder.write_csv("candidates.csv", cands)
    ctx.folder.write_text("inverse.txt", res.to_text() + "\n")
    return InverseOutcome(cands)


def table(folder: "StageFolder") -> "pd.DataFrame":
    """The candidates (``candidates.csv``)."""
    return folder.csv("candidates.csv")


STAGE = Stage("inverse", run=run, load=InverseOutcome.load, needs=("targets", "ascent", "surrogate"),
              config=("inverse", "study.seed", "series", "target.features"), table=table, used=method_is("paper"), doc="candidates on the surrogate (eq. 7)")
