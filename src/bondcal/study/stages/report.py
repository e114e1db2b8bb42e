"""Stage ``report``: the study report, written by the report builder the study was given.

The study layer does not import the report (it sits above it): :class:`bondcal.study.Study`
takes ``report=`` (``bondcal run`` passes :func:`bondcal.report.build_report`) and this stage
calls it with the study folder. Without one the stage does not run (``bondcal report DIR``
writes the report at any time). Its inputs are the whole config and every stage before it
(``needs_all``: the pipeline fills in its needs).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..stage import Stage, StageSkipped

if TYPE_CHECKING:
    from ..files import StageFolder
    from ..stage import StageContext

@dataclass
class ReportOutcome:
    """Where the report was written (``DIR/report/report.html``)."""

    path: Path

    def summary(self) -> dict[str, Any]:
        return {"report": str(self.path)}

    @classmethod
    def load(cls, folder: "StageFolder") -> "ReportOutcome":
        return cls(folder.root / "report" / "report.html")


def run(ctx: "StageContext") -> ReportOutcome:
    if ctx.report_builder is None:
        raise StageSkipped("no report builder given to the study; `bondcal report DIR` writes the report")
    return ReportOutcome(Path(ctx.report_builder(ctx.study_dir)))


STAGE = Stage("report", run=run, load=ReportOutcome.load, needs_all=True, config=("*",),
              doc="the report (tables and figures of the paper)")
