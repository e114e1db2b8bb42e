"""A study's tester files that mix bondcal init's SYNTHETIC example curves with a user's own.

`curves = ["tests/*.csv"]` after copying a lab's exports beside the example curves `init` wrote
averaged the paper's 3.98 mm granule (58.7 N) into a 2.5 mm prill's target (17 N: 30 curves, a
mean of 44.8 N), without a word.
"""

from __future__ import annotations

import numpy as np
import pytest

from bondcal.cli import main
from bondcal.experiment import curvegen
from bondcal.study.template import example_curves


def _own_curves(folder, n: int) -> None:
    rng = np.random.default_rng(5)
    for k in range(n):
        c = curvegen.tester_curve(rng, 0.2e-3, 15.0 + k)
        x, f = curvegen.export_columns(c)
        (folder / f"prill_{k + 1}.csv").write_text("Displacement (mm),Force (N)\n" + "".join(
            f"{a:.6f},{b:.5f}\n" for a, b in zip(x, f)))


@pytest.mark.parametrize("pattern, warned", [("tests/*.csv", True), ("tests/prill_*.csv", False),
                                             ("tests/Specimen_RawData_*.csv", False)])
def test_example_curves_read_beside_a_users_own_are_one_warning(tmp_path, capsys, pattern, warned):
    d = tmp_path / "prill"
    assert main(["init", str(d), "--profile", "fast"]) == 0
    _own_curves(d / "tests", 3)
    toml = d / "study.toml"
    toml.write_text(toml.read_text().replace('curves = ["tests/Specimen_RawData_*.csv"]', f'curves = ["{pattern}"]'))
    capsys.readouterr()
    assert main(["run", str(toml), "--until", "targets", "--no-progress"]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "SYNTHETIC example curves" in ln]
    n_examples = len(example_curves("fast"))
    if warned:
        assert len(lines) == 1, lines
        assert f"{n_examples} of the {n_examples + 3} files" in lines[0] and "tests/Specimen_RawData_1.csv" in lines[0]
    else:
        assert lines == []


def test_bondcal_target_on_example_curves_and_a_users_own_warns_the_same(tmp_path, capsys):
    d = tmp_path / "prill"
    assert main(["init", str(d), "--profile", "fast"]) == 0
    _own_curves(d / "tests", 2)
    files = sorted(str(p) for p in (d / "tests").glob("*.csv"))
    capsys.readouterr()
    assert main(["target", *files]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "SYNTHETIC example curves" in ln]
    assert len(lines) == 1 and lines[0].startswith("bondcal target: warning: ")
    assert main(["target", *[f for f in files if "prill_" not in f]]) == 0
    assert "SYNTHETIC example curves" not in capsys.readouterr().err
