"""A store.sqlite that is a folder is said as such by every command, not as "no store yet"."""

import pytest

from bondcal.cli import main

from study_helpers import write_study


@pytest.mark.parametrize("argv", [["status", "{d}"], ["run", "{d}/study.toml"], ["export", "{d}"],
                                  ["report", "{d}"]])
def test_a_store_that_is_a_folder_is_named_by_every_command(tmp_path, capsys, argv):
    """status said "no store yet", report "store.sqlite missing", and run failed with SQLite's
    "unable to open database file"."""
    d = write_study(tmp_path / "s").parent
    (d / "store.sqlite").mkdir()
    (d / "store.sqlite" / "keep.txt").write_text("mine\n")
    capsys.readouterr()
    assert main([a.format(d=d) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{d / 'store.sqlite'}: exists and is not a file" in err, err
    assert (d / "store.sqlite" / "keep.txt").read_text() == "mine\n"
