"""A study folder on a read-only mount (or ``chmod -R a-w``): ``status`` and ``export --out`` read it
as it is, the commands that write into it refuse in one line before any work, and nothing in it changes."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import bondcal

SRC = str(Path(bondcal.__file__).resolve().parents[1])  # the bondcal under test, in the subprocess too


def _bondcal_read_only(d: Path, *argv: str) -> subprocess.CompletedProcess:
    """``bondcal ARGV`` with the folder ``d`` read-only: ``chmod -R a-w`` for a user, a read-only bind
    mount in a private mount namespace for root (whom permissions do not stop); skipped when neither
    can be had."""
    cmd = [sys.executable, "-m", "bondcal", *argv]
    env = {**os.environ, "PYTHONPATH": SRC}
    if os.geteuid() != 0:
        modes = {p: p.stat().st_mode for p in [d, *d.rglob("*")]}
        for p in modes:
            p.chmod(modes[p] & ~0o222)
        try:
            return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
        finally:
            for p, m in modes.items():
                p.chmod(m)
    if shutil.which("unshare") is None:
        pytest.skip("root without unshare: no read-only folder to be had")
    script = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" "$0" && exec "$@"'
    probe = subprocess.run(["unshare", "-m", "sh", "-c", script, str(d), "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"no read-only bind mount here ({probe.stderr.decode(errors='replace').strip()})")
    return subprocess.run(["unshare", "-m", "sh", "-c", script, str(d), *cmd], capture_output=True, text=True,
                          env=env, timeout=300)


def _contents(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).digest() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("report_folder", [True, False])
def test_report_of_a_read_only_study_is_one_line_naming_the_folder_before_any_work(uncertain_study, tmp_path, report_folder):
    """`bondcal report` on a read-only study failed every section, then named a temporary file
    (`report/.report.html.x1y2.tmp: cannot be written`); now one line names the folder and says
    what to do, before any section is built."""
    d = tmp_path / "s"
    shutil.copytree(uncertain_study, d)
    if report_folder:
        (d / "report").mkdir()
    before = _contents(d)
    r = _bondcal_read_only(d, "report", str(d))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    folder = d / "report" if report_folder else d
    assert f"{folder}: read-only" in lines[0] and ".tmp" not in lines[0] and "copy" in lines[0]
    assert _contents(d) == before


def test_status_and_export_elsewhere_read_a_read_only_study(uncertain_study, tmp_path):
    d = tmp_path / "s"
    shutil.copytree(uncertain_study, d)
    before = _contents(d)
    r = _bondcal_read_only(d, "status", str(d))
    assert r.returncode == 0 and "uncertainty" in r.stdout, r.stderr
    r = _bondcal_read_only(d, "export", str(d), "--out", str(tmp_path / "out"))
    assert r.returncode == 0 and (tmp_path / "out" / "runs.csv").is_file(), r.stderr
    r = _bondcal_read_only(d, "run", str(d / "study.toml"), "--no-progress")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "read-only" in r.stderr, r.stderr
    assert _contents(d) == before
