"""Where the test data shipped with the repository lives."""

from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
#: The paper's tables as CSV (copied from shared/paper/tables).
PAPER_TABLES = DATA / "paper"
#: A 290-sphere packing made by an independent generator (copied from shared/data).
FOREIGN_PACKING = DATA / "packing-290-spheres-r0.25mm.csv"
