"""The report in a real browser: headless Debian chromium opens report.html of a study run end to
end by the pipeline (analytic engine, seconds), and the page is checked from the DOM it built:
every section present, every image decoded (``naturalWidth > 0``), no script error logged.
A screenshot is written for a person; set ``BONDCAL_REPORT_SCREENSHOT=docs/report-screenshot.png``
to refresh the one in the docs.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bondcal.report import SECTION_IDS, build_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = [
    pytest.mark.chromium,
    pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium is not installed "
                       "(apt-get install chromium; .ci/run installs it)"),
]

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
         "--enable-logging=stderr", "--v=0", "--virtual-time-budget=15000"]


def chromium(page: Path, profile: Path, *args: str) -> subprocess.CompletedProcess:
    """Run headless chromium on a local file; stdout is the DOM with ``--dump-dom``."""
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args, page.resolve().as_uri()],
                          capture_output=True, text=True, timeout=180)


def page_state(dom: str) -> dict[str, str]:
    """The ``data-*`` marks the report's inline check script sets on <html> once loaded."""
    tag = re.search(r"<html[^>]*>", dom)
    assert tag, "no <html> element in the dumped DOM"
    return dict(re.findall(r'data-([a-z-]+)="([^"]*)"', tag.group(0)))


def console_errors(stderr: str) -> list[str]:
    """Console messages and uncaught errors chromium logged for the page."""
    return [ln for ln in stderr.splitlines() if ":CONSOLE(" in ln or "Uncaught" in ln]


@pytest.fixture(scope="module")
def real_study(finished_study) -> Path:
    """A study run end to end by the pipeline (analytic engine; 3-level factorial), report included:
    the session's ``finished_study`` (conftest.py), which test_study_stages.py copies too. Read only."""
    return finished_study


def test_report_in_chromium(real_study, tmp_path):
    report = real_study / "report" / "report.html"
    run = chromium(report, tmp_path / "profile", "--dump-dom")
    assert run.returncode == 0, run.stderr[-2000:]
    dom = run.stdout
    state = page_state(dom)
    assert state.get("ready") == "1", state
    n_img = int(state["images"])
    assert n_img >= 8 and n_img == len(list((real_study / "report" / "figures").glob("*.png")))
    assert state["broken-images"] == "0", re.findall(r'<img[^>]*data-broken="1"[^>]*alt="([^"]*)"', dom)
    assert state["script-errors"] == "0"
    assert console_errors(run.stderr) == []
    for sec in SECTION_IDS:
        assert f'<section id="{sec}"' in dom, sec
    # the screenshot for a person: a laptop-sized window, not blank
    shot = tmp_path / "report.png"
    run = chromium(report, tmp_path / "profile", "--window-size=1280,2000", f"--screenshot={shot}")
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    im = np.asarray(Image.open(shot).convert("L"), float)
    assert im.shape == (2000, 1280) and im.std() > 20
    # and it prints (A4, print stylesheet) to a multi-page PDF
    pdf = tmp_path / "report.pdf"
    run = chromium(report, tmp_path / "profile", "--no-pdf-header-footer", f"--print-to-pdf={pdf}")
    assert run.returncode == 0 and pdf.read_bytes()[:5] == b"%PDF-", run.stderr[-2000:]
    assert pdf.read_bytes().count(b"/Type /Page") - pdf.read_bytes().count(b"/Type /Pages") >= 4
    dest = os.environ.get("BONDCAL_REPORT_SCREENSHOT")
    if dest:
        shutil.copy(shot, dest)


def test_the_browser_check_sees_broken_images_and_script_errors(real_study, tmp_path):
    """Control: the same checks fail on a page with a damaged image and a throwing script."""
    html = (real_study / "report" / "report.html").read_text(encoding="utf-8")
    html = re.sub(r'src="data:image/png;base64,[^"]{40}', 'src="data:image/png;base64,AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA', html, count=1)
    html = html.replace("</body>", "<script>window.no_such_function();</script></body>")
    bad = tmp_path / "bad.html"
    bad.write_text(html, encoding="utf-8")
    run = chromium(bad, tmp_path / "profile", "--dump-dom")
    state = page_state(run.stdout)
    assert state["broken-images"] == "1"
    assert state["script-errors"] == "1"
    assert any("no_such_function" in ln for ln in console_errors(run.stderr))


def test_partial_report_in_chromium(tmp_path):
    """A study stopped after the screening still gives a page that loads cleanly."""
    from bondcal.study import Study

    from study_helpers import write_study

    root = tmp_path / "half"
    Study.from_toml(write_study(root)).run(until="screening")
    report = build_report(root)
    run = chromium(report, tmp_path / "profile", "--dump-dom")
    state = page_state(run.stdout)
    assert state["ready"] == "1" and state["broken-images"] == "0" and state["script-errors"] == "0"
    assert re.search(r'<section id="factorial" data-complete="false"', run.stdout)
    assert "--until factorial" in run.stdout
