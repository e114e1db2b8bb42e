"""The report and ``bondcal export`` against what a lab, an engine program or a full disk gives them:
text that a spreadsheet would run, an export that cannot be finished (docs/report.md)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _copy(finished_study, tmp_path) -> Path:
    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    return d


def _bondcal_with_file_limit(args: list[str], max_bytes: int) -> subprocess.CompletedProcess:
    """``bondcal ARGS`` in a process that may write no file beyond ``max_bytes`` (a full disk:
    a write past it fails with EFBIG)."""
    code = ("import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
            f"resource.setrlimit(resource.RLIMIT_FSIZE, ({max_bytes}, {max_bytes})); "
            "from bondcal.cli import main; sys.exit(main(sys.argv[1:]))")
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=300)


def test_an_export_that_cannot_be_written_leaves_the_earlier_files_whole(finished_study, tmp_path):
    d = _copy(finished_study, tmp_path)
    first = _bondcal_with_file_limit(["export", str(d)], 1 << 30)
    assert first.returncode == 0, first.stderr
    before = {p.name: p.read_bytes() for p in (d / "export").glob("*.csv")}
    size = len(before["runs.csv"])
    out = _bondcal_with_file_limit(["export", str(d)], size // 2)  # the disk fills halfway through runs.csv
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "export" in out.stderr
    assert {p.name: p.read_bytes() for p in (d / "export").glob("*.csv")} == before
    assert not [p for p in (d / "export").iterdir() if p.name not in before]  # no temporary file left
