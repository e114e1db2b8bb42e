"""The sections of the report, one module each, in the paper's order.

Each ``section(ctx)`` (``calibrated(ctx)`` for the calibrated parameters) reads what its stages
left through :class:`bondcal.report.context.ReportContext`, adds tables and figures, states the
stage's decisions and says what is missing.

The sections of the stages are declared with the stages (``Stage.sections``, registered by
:func:`bondcal.study.stages.register_stage`) and follow the pipeline's order; the report's own
sections (:data:`OWN`: the model, the calibrated parameters, the run log) sit next to the stage
sections they follow. :func:`sections` and :func:`method_sections` read the registry when the
report is built; ``SECTIONS`` and ``METHOD_SECTIONS`` are read from it when asked for.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module

from . import inverse, model, runlog

#: The report's own sections (no stage of their own): id -> (builder, the section id it follows;
#: None: last).
OWN: dict[str, tuple[Callable, str | None]] = {
    "model": (model.section, "targets"),
    "calibrated": (inverse.calibrated, "sequential"),
    "runlog": (runlog.section, None),
}


def _builder(ref) -> Callable:
    if callable(ref):
        return ref
    module, _, attr = str(ref).partition(":")
    return getattr(import_module(module), attr)


def _stage_sections() -> list[tuple[str, object, str, tuple[str, ...], bool]]:
    """(id, builder, title, stages, whether a stage of it depends on the method) of every stage's sections."""
    from ...study.results import StudyResults  # the report's only door to the study

    return [(sec.id, sec.builder, sec.title, shown, conditional)
            for sec, shown, conditional in StudyResults.stage_sections()]


def sections() -> tuple[tuple[str, Callable], ...]:
    """(section id, builder) in page order; the summary comes before them."""
    out: list[tuple[str, Callable]] = []
    for sid, ref, *_ in _stage_sections():
        out.append((sid, _builder(ref)))
        out += [(own, build) for own, (build, follows) in OWN.items() if follows == sid]
    return tuple(out) + tuple((own, build) for own, (build, follows) in OWN.items() if follows is None)


def method_sections() -> dict[str, tuple[str, tuple[str, ...]]]:
    """Sections of the stages of one ``[calibration] method``: id -> (title, stages). A section whose
    stages the study's method does not use says so instead (and is complete)."""
    return {sid: (title, shown) for sid, _, title, shown, conditional in _stage_sections() if conditional}


def __getattr__(name: str):
    if name == "SECTIONS":
        return sections()
    if name == "METHOD_SECTIONS":
        return method_sections()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
