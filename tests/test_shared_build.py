"""The test session's shared build (tests/conftest.py, ``shared_build``): built once for every
pytest-xdist worker, the others wait and read it; a failed build is redone by the next one."""

from __future__ import annotations

import hashlib
import multiprocessing
import time
from pathlib import Path

import pytest
from conftest import _digest, shared_build


class _Factory:
    """What ``shared_build`` reads of pytest's ``tmp_path_factory``: the base temporary folder."""

    def __init__(self, base: Path):
        self.base = base

    def getbasetemp(self) -> Path:
        return self.base


def _build_in(base: str, log: str, queue) -> None:
    def build(folder: Path) -> None:
        with open(log, "a") as fh:
            fh.write("built\n")
        time.sleep(0.5)  # long enough for the other process to ask meanwhile
        (folder / "a.txt").write_text("study")

    queue.put(str(shared_build(_Factory(Path(base)), "demo", "the config", build)))


def test_two_workers_asking_at_once_build_once_and_read_the_same_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    log = tmp_path / "log"
    procs = [ctx.Process(target=_build_in, args=(str(tmp_path), str(log), queue)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0, 0]
    folders = {queue.get(timeout=5) for _ in procs}
    assert log.read_text() == "built\n" and len(folders) == 1
    folder = Path(folders.pop())
    assert (folder / "a.txt").read_text() == "study"
    assert _digest(folder) == {"a.txt": hashlib.sha256(b"study").hexdigest()}


def test_a_failed_build_is_redone_from_an_empty_folder_and_another_key_is_another_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)
    factory = _Factory(tmp_path)

    def broken(folder: Path) -> None:
        (folder / "half.txt").write_text("x")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        shared_build(factory, "demo", "k", broken)
    seen = []
    folder = shared_build(factory, "demo", "k", lambda f: seen.append(sorted(p.name for p in f.iterdir())))
    assert seen == [[]]  # the half-built files of the failed build are gone
    assert shared_build(factory, "demo", "k", lambda f: seen.append("again")) == folder and seen == [[]]
    other = shared_build(factory, "demo", "k2", lambda f: seen.append("k2"))
    assert other != folder and seen == [[], "k2"]
