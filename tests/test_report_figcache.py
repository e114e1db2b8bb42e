"""A figure whose inputs are those of the last report is kept, not drawn again (report/figcache.py);
everything else is drawn, and the files are those of a report that draws every figure."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import bondcal.report.figures as F
from bondcal.report import build_report
from bondcal.report.figcache import RECORD, FigureCache, digest, figure_key


def _copy(finished_study: Path, tmp_path: Path) -> Path:
    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    return d


def _files(d: Path) -> dict[str, bytes]:
    """Every figure file of ``d/report`` and the record (the tables of a report after ``bondcal run``'s
    own hold the report stage's time)."""
    out = d / "report"
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted((out / "figures").iterdir())}


def _page_images(d: Path) -> list[str]:
    """The images the page embeds, in its order."""
    return re.findall(r'<img [^>]*src="([^"]+)"', (d / "report" / "report.html").read_text(encoding="utf-8"))


@pytest.fixture
def drawn(monkeypatch) -> list[str]:
    """The names of the figures this test's builds draw (save_figure, or another module's plot)."""
    names: list[str] = []
    save_figure, save_external = F.save_figure, F.save_external

    def figure(fig, name, *a, **k):
        names.append(name)
        return save_figure(fig, name, *a, **k)

    def external(plot, name, *a, **k):
        names.append(name)
        return save_external(plot, name, *a, **k)

    monkeypatch.setattr(F, "save_figure", figure)
    monkeypatch.setattr(F, "save_external", external)
    return names


def _full_rebuild(d: Path, tmp_path: Path) -> Path:
    """A copy of study ``d`` reported without the record: every figure drawn."""
    full = tmp_path / "full"
    shutil.copytree(d, full)
    (full / "report" / "figures" / RECORD).unlink()
    build_report(full)
    return full


def test_an_unchanged_study_draws_no_figure_again_and_writes_the_same_files(finished_study, tmp_path, drawn):
    d = _copy(finished_study, tmp_path)
    before = _files(d)
    assert sum(n.endswith(".png") for n in before) >= 12 and f"figures/{RECORD}" in before
    build_report(d)
    assert drawn == []
    assert _files(d) == before
    assert len(_page_images(d)) >= 12 and _page_images(d) == _page_images(finished_study)


def test_a_changed_input_draws_its_figures_again_as_a_full_rebuild_would(finished_study, tmp_path, drawn):
    d = _copy(finished_study, tmp_path)
    before = _files(d)
    path = d / "stages" / "factorial" / "results.csv"
    res = pd.read_csv(path)
    i = res.index[res["status"] == "ok"][0]
    res.loc[i, "crushing_load_N"] *= 1.5  # still a positive number: read as it is, not rebuilt from the store
    res.to_csv(path, index=False)
    build_report(d)
    assert set(drawn) == {"main_effects", "interactions_crushing_displacement_m", "interactions_crushing_load_N"}
    after = _files(d)
    assert after["figures/main_effects.png"] != before["figures/main_effects.png"]
    drawn.clear()
    full = _full_rebuild(d, tmp_path)
    assert len(drawn) >= 12
    assert _files(full) == after
    assert _page_images(full) == _page_images(d)


def test_a_deleted_edited_or_damaged_figure_file_is_drawn_again(finished_study, tmp_path, drawn):
    d = _copy(finished_study, tmp_path)
    before = _files(d)
    figs = d / "report" / "figures"
    (figs / "pareto.png").unlink()
    (figs / "corner.svg").write_bytes(before["figures/corner.svg"] + b"<!-- edited -->")
    (figs / "granule.png").write_bytes(before["figures/granule.png"][:100])
    build_report(d)
    assert sorted(drawn) == ["corner", "granule", "pareto"]
    assert _files(d) == before


@pytest.mark.parametrize("record", [b"{not json", b"[1, 2]", b'{"pareto": 3}', b'{"pareto": {"key": 1}}', None])
def test_a_damaged_or_missing_record_keeps_no_figure(finished_study, tmp_path, record):
    """(A build without a record draws every figure: test_a_changed_input_... above.)"""
    d = _copy(finished_study, tmp_path)
    figs = d / "report" / "figures"
    cache = FigureCache(figs)
    key = cache.old["pareto"]["key"]
    assert cache.reuse("pareto", key) is not None  # as recorded
    if record is None:
        (figs / RECORD).unlink()
    else:
        (figs / RECORD).write_bytes(record)
    assert FigureCache(figs).reuse("pareto", key) is None


def test_another_matplotlib_set_up_or_other_inputs_give_another_key(monkeypatch):
    import matplotlib

    key = figure_key("pareto", F.ascent_errors, (1.0,))
    assert key == figure_key("pareto", F.ascent_errors, (1.0,))
    others = [figure_key("other", F.ascent_errors, (1.0,)), figure_key("pareto", F.main_effects, (1.0,)),
              figure_key("pareto", F.ascent_errors, (2.0,))]
    monkeypatch.setitem(matplotlib.rcParams, "lines.linewidth", 3.0)  # a user's matplotlibrc
    others.append(figure_key("pareto", F.ascent_errors, (1.0,)))
    assert len({key, *others}) == len(others) + 1
    assert figure_key("pareto", F.ascent_errors, (lambda: 1,)) is None  # drawn every time


def test_the_digest_of_a_value_changes_with_any_part_of_it():
    frame = pd.DataFrame({"a": [1.0, 2.0], "b": ["x", "y"]})
    base = digest([frame, {"k": np.arange(3.0), "j": None}, (1, "s")])
    assert base == digest([frame.copy(), {"k": np.arange(3.0), "j": None}, (1, "s")])
    changed = [
        [frame.assign(a=[1.0, 2.5]), {"k": np.arange(3.0), "j": None}, (1, "s")],
        [frame.astype({"a": "float32"}), {"k": np.arange(3.0), "j": None}, (1, "s")],
        [frame.rename(columns={"b": "c"}), {"k": np.arange(3.0), "j": None}, (1, "s")],
        [frame.set_index(pd.Index([5, 6])), {"k": np.arange(3.0), "j": None}, (1, "s")],
        [frame, {"j": None, "k": np.arange(3.0)}, (1, "s")],  # the order of a dict: a legend's order
        [frame, {"k": np.arange(3), "j": None}, (1, "s")],
        [frame, {"k": np.arange(3.0).reshape(1, 3), "j": None}, (1, "s")],
        [frame, {"k": np.arange(3.0), "j": None}, [1, "s"]],
        [frame, {"k": np.arange(3.0), "j": None}, (True, "s")],
    ]
    assert len({base, *map(digest, changed)}) == len(changed) + 1


def test_a_value_the_digest_cannot_read_is_none():
    loop: list = []
    loop.append(loop)
    assert digest([1, lambda: 2]) is None
    assert digest({"rng": np.random.default_rng(0)}) is None
    assert digest(loop) is None


def test_a_drawing_function_that_reads_a_value_besides_its_inputs_is_refused(finished_study, tmp_path):
    from bondcal.report.context import ReportContext
    from bondcal.study.results import StudyResults

    ctx = ReportContext(StudyResults(_copy(finished_study, tmp_path)))
    hidden = [1.0, 2.0]
    with pytest.raises(ValueError, match="hidden"):
        ctx.figure("extra", lambda: F.ascent_errors(hidden, None), "caption", inputs=())


def test_a_named_pipe_at_the_record_or_a_figure_is_drawn_over_not_waited_on(finished_study, tmp_path, drawn):
    """A FIFO put at ``figures/inputs.json`` or at a figure's PNG: the cache read it with
    ``read_bytes``, which waits for a writer (``bondcal report`` hung). Now a file that is not a
    regular file is not the last build's: the figure is drawn, and the FIFO replaced by the file."""
    import os
    import threading

    d = _copy(finished_study, tmp_path)
    figures = d / "report" / "figures"
    name = sorted(p.stem for p in figures.glob("*.png"))[0]
    for fifo in (figures / RECORD, figures / f"{name}.png"):
        fifo.unlink()
        os.mkfifo(fifo)
    done = threading.Event()
    build = threading.Thread(target=lambda: (build_report(d), done.set()), daemon=True)
    build.start()
    build.join(120)
    if not done.is_set():  # unblock the reader so that the thread can end
        for fifo in (figures / RECORD, figures / f"{name}.png"):
            if fifo.exists() and not fifo.is_file():
                fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
                os.close(fd)
    assert done.is_set(), "bondcal report waited on a named pipe"
    assert name in drawn and (figures / f"{name}.png").is_file() and (figures / RECORD).is_file()
