"""The study report: every table and figure of the paper, regenerated from a study folder.

``build_report(study_dir)`` writes ``report/report.html`` (one self-contained page, figures
embedded), ``report/tables/*.csv`` and ``report/figures/*.png|svg``. See docs/report.md.
"""

from .build import SECTION_IDS, build_report

__all__ = ["build_report", "SECTION_IDS"]
