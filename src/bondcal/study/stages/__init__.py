"""The stages of a study, one module each, and the one registry of them, in pipeline order.

    targets -> screening -> ascent -> factorial -> surrogate -> inverse -> verification
            -> sequential -> uncertainty -> report

``[calibration] method`` picks the calibration: ``paper`` runs screening ... verification,
``sequential`` runs the sequential stage instead (the others are "not used": ``Stage.used``).
The targets, the uncertainty and the report run for both.

Each module defines ``STAGE`` (:class:`bondcal.study.stage.Stage`: what it reads, what it needs,
``run`` and ``load``, its report sections) and its result class. A stage is one
:func:`register_stage` call: the runner's pipeline (:func:`pipeline`), ``--until``/``--from``,
the report stage's inputs (it needs every stage before it), the results reader
(:meth:`bondcal.study.results.StudyResults.result`) and the report's sections
(:func:`bondcal.report.sections.sections`) are derived from the registry.

``PIPELINE``, ``STAGES`` and ``BY_NAME`` are read from the registry when asked for (a stage
registered later is in them).
"""

from __future__ import annotations

from dataclasses import replace

from ..stage import ReportSection, Stage
from . import ascent, factorial, inverse, report, screening, sequential, surrogate, targets, uncertainty, verification

_REGISTERED: list[Stage] = []


def check_pipeline(pipeline: tuple[Stage, ...]) -> tuple[Stage, ...]:
    """``pipeline`` itself, once each stage is seen to come after the stages it needs; a stage with
    ``needs_all`` (the report) gets every stage before it as its needs."""
    seen: list[str] = []
    out = []
    for s in pipeline:
        if s.needs_all:
            s = replace(s, needs=tuple(seen))
        late = [n for n in s.needs if n not in seen]
        if late or s.name in seen:
            raise ValueError(f"stage '{s.name}' needs {late} before it" if late else f"stage '{s.name}' twice")
        seen.append(s.name)
        out.append(s)
    return tuple(out)


def register_stage(stage: Stage, *, before: str | None = None, after: str | None = None,
                   replace_: bool = False) -> Stage:
    """Add ``stage`` to the pipeline and return it.

    Parameters
    ----------
    stage : Stage
        Its name, run, load, config, needs and report sections (:class:`~bondcal.study.stage.Stage`).
    before, after : str, optional
        Where it goes: before or after the named stage (default: before the stages that need
        every stage before them, the report; else last).
    replace_ : bool
        Replace a registered stage of the same name (in its place).

    Raises
    ------
    ValueError
        Its name is registered already (unless ``replace_``), the named neighbour is not
        registered, or a stage it needs does not come before it.
    """
    names = [s.name for s in _REGISTERED]
    new = list(_REGISTERED)
    if stage.name in names:
        if not replace_:
            raise ValueError(f"the stage '{stage.name}' is registered already (replace_=True to replace it)")
        new[names.index(stage.name)] = stage
    else:
        for anchor in (before, after):
            if anchor is not None and anchor not in names:
                raise ValueError(f"no stage '{anchor}' to put '{stage.name}' next to (stages: {', '.join(names)})")
        if before is not None:
            i = names.index(before)
        elif after is not None:
            i = names.index(after) + 1
        else:
            i = next((j for j, s in enumerate(_REGISTERED) if s.needs_all), len(names))
        new.insert(i, stage)
    check_pipeline(tuple(new))
    _REGISTERED[:] = new
    return stage


def unregister_stage(name: str) -> None:
    """Take the stage ``name`` out of the pipeline (a test's toy stage); nothing when it is not there."""
    _REGISTERED[:] = [s for s in _REGISTERED if s.name != name]


def pipeline() -> tuple[Stage, ...]:
    """Every registered stage, each after the stages it needs (the report's needs filled in)."""
    return check_pipeline(tuple(_REGISTERED))


def __getattr__(name: str):
    if name == "PIPELINE":  # every stage, each after the stages it needs
        return pipeline()
    if name == "STAGES":  # stage names in pipeline order
        return tuple(s.name for s in _REGISTERED)
    if name == "BY_NAME":
        return {s.name: s for s in pipeline()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# bondcal's own stages, in pipeline order, with the report sections that show them. The sections'
# builders are named, not imported: the study layer does not import the report.
_R = "bondcal.report.sections."
for _stage, _sections in (
    (targets.STAGE, (ReportSection("targets", "Targets", _R + "targets:section"),)),
    (screening.STAGE, (ReportSection("screening", "Plackett-Burman screening", _R + "screening:section"),)),
    (ascent.STAGE, (ReportSection("ascent", "Steepest ascent", _R + "ascent:section"),)),
    (factorial.STAGE, (ReportSection("factorial", "Full factorial", _R + "factorial:section"),)),
    (surrogate.STAGE, (ReportSection("surrogate", "Surrogate model (PSO-BP network)", _R + "surrogate:section"),)),
    (inverse.STAGE, (ReportSection("inverse", "Inverse calibration and DEM verification", _R + "inverse:section",
                                   stages=("inverse", "verification")),)),
    (verification.STAGE, ()),
    (sequential.STAGE, (ReportSection("sequential", "Sequential calibration", _R + "sequential:section"),)),
    (uncertainty.STAGE, (ReportSection("uncertainty", "Uncertainty", _R + "uncertainty:section"),)),
    (report.STAGE, ()),
):
    register_stage(replace(_stage, sections=_sections) if _sections else _stage)
del _stage, _sections
