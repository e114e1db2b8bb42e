"""The commands a message suggests can be pasted into a shell as they are: a study folder with a
space, a quote or a non-ASCII letter in its name is one quoted word of them (`bondcal run /tmp/my
study/study.toml` was two words, and the pasted command ran on a folder that does not exist)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bondcal.cli import main

from study_helpers import write_study

#: Folder names as labs write them: spaces, quotes, accents, shell characters.
NAMES = st.text(alphabet=st.sampled_from(list("ab Ø é'\"$&;()!*?[]#~")), min_size=1, max_size=12).map(
    lambda s: "s" + s).filter(lambda s: s.strip() == s and "/" not in s)


def _suggested(err: str, command: str) -> list[str]:
    """The words of the first `bondcal COMMAND ...` in backquotes of ``err``, as a shell splits them."""
    found = re.findall(r"`(bondcal " + command + r" [^`]*)`", err)
    assert found, err
    return shlex.split(found[0])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=NAMES)
@pytest.mark.parametrize("command", ["export", "sensitivity", "advise"])
def test_the_run_a_command_asks_for_first_is_one_word_per_path(tmp_path_factory, capsys, command, name):
    d = tmp_path_factory.mktemp("lab") / name
    write_study(d)
    assert main([command, str(d)]) == 2
    words = _suggested(capsys.readouterr().err, "run")
    assert Path(words[2]) == d / "study.toml"


def test_the_external_engines_pending_line_names_the_folder_in_one_word(tmp_path, capsys):
    d = tmp_path / "my stüdy (EDEM)"
    p = write_study(d)
    p.write_text(p.read_text().replace('name = "analytic"', 'name = "external"'))
    assert main(["run", str(p), "--no-progress"]) == 3
    err = capsys.readouterr().err
    assert Path(_suggested(err, "export-design")[2]) == d
    assert Path(_suggested(err, "import-results")[2]) == d
