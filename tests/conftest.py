"""Test-session set-up shared by every test file."""

import fcntl
import hashlib
import json
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import settings

# `make test` (and so CI) runs hypothesis with a seed derived from each test, so the same tree
# gives the same verdict; a plain `pytest` explores fresh random examples every run.
settings.register_profile("repeatable", derandomize=True)


def pytest_configure(config):
    """With pytest-xdist (``-n N``), compile the DEM kernels once here, before the workers start.

    Otherwise every worker that meets a simulation compiles the same kernels at the same time on
    a cold numba cache. ``make test`` runs ``bondcal warmup`` first, so this finds them cached.
    """
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", None):
        return  # an xdist worker, or a run without workers
    from bondcal.dem.warm import kernels_cached, warm_kernels

    if not kernels_cached():
        print(warm_kernels().line())



def pytest_collection_modifyitems(config, items):
    """Test files with a ``slow`` test first, the rest after, each group in its collection order.

    ``make test`` hands whole files to 2 workers in this order (``--dist loadfile
    --no-loadscope-reorder``). xdist's own order, most tests first, left the long end-to-end files
    of a few tests (a killed-and-resumed study, two processes on one study) to the end, where one
    worker ran them while the other waited.
    """
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow)  # stable: collection order within a group


def _digest(folder: Path) -> dict[str, str]:
    """Relative path -> SHA-256 of every file under ``folder`` (what a test could read or change)."""
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def shared_build(tmp_path_factory, name: str, key: str, build) -> Path:
    """``build(folder)`` once per test session, for every pytest-xdist worker: its ``folder``.

    The folder lies in the workers' common temporary folder, named by ``name`` and a hash of
    ``key`` (the exact configuration, e.g. the study.toml text). The first worker that asks builds
    it while holding an exclusive ``fcntl`` lock; a worker that asks meanwhile waits on the lock
    and then reads the same folder. A build that failed (no manifest) is redone by the next one
    that asks. The manifest lists each file's SHA-256: the caller checks with :func:`_digest`
    at its end that no test changed the folder (read only: a test that changes it works on a copy).
    """
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # pytest-N/popen-gwK: pytest-N is this session's, shared by its workers
    stem = base / f"shared-{name}-{hashlib.sha256(key.encode()).hexdigest()[:16]}"
    folder, manifest = stem / "build", stem / "manifest.json"
    stem.mkdir(exist_ok=True)
    with open(stem / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file is closed, also if build raises
        if not manifest.is_file():
            shutil.rmtree(folder, ignore_errors=True)  # what a failed build left
            folder.mkdir()
            build(folder)
            manifest.write_text(json.dumps(_digest(folder)))
    return folder


@pytest.fixture(scope="session")
def finished_study(tmp_path_factory):
    """A whole study on the analytic engine (``write_study``'s defaults: 3-level factorial), report
    included, run by the pipeline once for the session (:func:`shared_build`: both xdist workers
    read the same folder). Read only: a test that changes it works on a copy (``shutil.copytree``
    into its ``tmp_path``); the session fails at its end if a test changed it."""
    from study_helpers import TEMPLATE, write_study

    def build(folder: Path) -> None:
        from bondcal.report import build_report
        from bondcal.study import Study

        Study.from_toml(write_study(folder / "study"), report=build_report).run()

    folder = shared_build(tmp_path_factory, "finished", TEMPLATE + repr(write_study.__kwdefaults__), build)
    d = folder / "study"
    assert (d / "report" / "report.html").is_file()  # written by the pipeline's last stage
    yield d
    _assert_unchanged(folder, "finished_study")


@pytest.fixture(scope="session")
def uncertain_study(tmp_path_factory):
    """``write_study``'s defaults run through the CLI up to the uncertainty stage (no report),
    once for the session (:func:`shared_build`), as ``finished_study`` is. Read only: a test copies
    it into its ``tmp_path``; the session fails at its end if a test changed it."""
    from study_helpers import TEMPLATE, write_study

    def build(folder: Path) -> None:
        from bondcal.cli import main

        assert main(["run", str(write_study(folder / "s")), "--no-progress", "--until", "uncertainty"]) in (0, 4)

    folder = shared_build(tmp_path_factory, "uncertainty", TEMPLATE + repr(write_study.__kwdefaults__), build)
    yield folder / "s"
    _assert_unchanged(folder, "uncertain_study")


def _assert_unchanged(folder: Path, name: str) -> None:
    """Fail if a file under the :func:`shared_build` ``folder`` differs from its manifest."""
    before = json.loads((folder.parent / "manifest.json").read_text())
    changed = sorted(set(before.items()) ^ set(_digest(folder).items()))
    assert not changed, f"a test changed the shared {name} (copy it first): {changed[:5]}"
