"""A path the report writes that is of the wrong kind is one line naming it, exit 2, before any work."""

from __future__ import annotations

import pytest

from bondcal.cli import main

from study_helpers import write_study


@pytest.mark.parametrize("path, kind", [("report", "file"), ("report/tables", "file"), ("report/figures", "file"),
                                        ("report/report.html", "folder"), ("report/problems.json", "folder"),
                                        ("report/figures/inputs.json", "folder")])
def test_report_refuses_a_path_of_the_wrong_kind(tmp_path, capsys, path, kind):
    write_study(tmp_path)
    p = tmp_path / path
    p.parent.mkdir(parents=True, exist_ok=True)
    if kind == "file":
        p.write_text("a user's notes\n")
    else:
        p.mkdir()
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and len(err.strip().splitlines()) == 1
    assert p.is_dir() if kind == "folder" else p.read_text() == "a user's notes\n"
