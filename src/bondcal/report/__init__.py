"""The study report: every table and figure of the paper, regenerated from a study folder.

``build_report(study_dir)`` writes ``report/report.html`` (one self-contained page, figures
embedded), ``report/tables/*.csv`` and ``report/figures/*.png|svg``. See docs/report.md.
"""

__all__ = ["build_report", "SECTION_IDS"]


def __getattr__(name: str):
    """``build_report`` and ``SECTION_IDS`` on first use: a command that needs only a table module
    of the report (``bondcal export``: :mod:`bondcal.report.calibrated`) does not load matplotlib."""
    if name in __all__:
        from . import build

        return getattr(build, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
