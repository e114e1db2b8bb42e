"""The series example: the files ``bondcal init DIR --profile series`` writes, and its SYNTHETIC engine-made curves.

What can be checked without the ``[[target.series]]`` parser: the files are copied, the TOML has
three series whose globs match them, and each class reads back through ``bondcal target`` at the
crushing point the engine recorded (truth.json). The run itself: tests/test_series_profile.py.
"""

from __future__ import annotations

import json
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from bondcal.cli import main
from bondcal.study.template import write_study

DATA = Path(str(resources.files("bondcal") / "data" / "series-example"))
TRUTH = json.loads((DATA / "truth.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    # write_study, not `bondcal init`, which also validates the file: that needs the series parser
    d = tmp_path_factory.mktemp("series")
    write_study(d, "series")
    return d


@pytest.fixture(scope="module")
def raw(study) -> dict:
    return tomllib.loads((study / "study.toml").read_text(encoding="utf-8"))


def test_three_series_whose_globs_match_the_copied_synthetic_curves(study, raw):
    series = raw["target"]["series"]
    assert [s["name"] for s in series] == list(TRUTH["classes"]) and len(series) == 3
    assert "curves" not in raw["target"] and raw["calibration"]["method"] == "sequential"
    for s in series:
        c = TRUTH["classes"][s["name"]]
        files = sorted({p for g in s["curves"] for p in study.glob(g)})
        assert {p.relative_to(study).as_posix() for p in files} == {r["file"] for r in c["repeats"]}
        assert len(files) == 20
        assert s["model"]["granule.diameter"] == c["granule.diameter"]
        for p in files:
            assert p.read_bytes() == (DATA / p.relative_to(study)).read_bytes()
            assert "SYNTHETIC" in "".join(p.read_text(encoding="utf-8").splitlines()[:6])
    assert json.loads((study / "truth.json").read_text(encoding="utf-8")) == TRUTH


def test_the_study_is_the_datas_model_with_the_true_set_inside_its_box(raw):
    assert raw["model"] == TRUTH["model"] and TRUTH["engine"] == raw["engine"]["name"]
    assert raw["target"]["contact_threshold_N"] == pytest.approx(TRUTH["contact_threshold_N"])
    assert set(TRUTH["parameters"]) == set(raw["factors"])
    for key, v in TRUTH["parameters"].items():
        assert raw["factors"][key]["low"] <= v <= raw["factors"][key]["high"], key
    assert TRUTH["held_out"] in TRUTH["classes"]
    assert [n for n, c in TRUTH["classes"].items() if c["held_out"]] == [TRUTH["held_out"]]


@pytest.fixture(scope="module")
def targets(study) -> dict[str, dict]:
    """``bondcal target --json`` of each class folder, at the engine's contact threshold."""
    import contextlib
    import io

    out = {}
    for name in TRUTH["classes"]:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = main(["target", "--json", "--contact-threshold", repr(TRUTH["contact_threshold_N"]),
                       str(study / "tests" / name)])
        assert rc == 0
        out[name] = json.loads(buf.getvalue())
    return out


def test_each_curve_reads_back_at_the_engines_crushing_point(study, targets):
    step = TRUTH["tester"]["step_m"]
    for name, c in TRUTH["classes"].items():
        seen = {Path(r["source"]).relative_to(study).as_posix(): r for r in targets[name]["per_curve"]}
        for r in c["repeats"]:
            got = seen[r["file"]]
            # the failure sample is the engine's failure record, written to 0.01 mN
            assert got["crushing_load_N"] == pytest.approx(r["recorded_crushing_load_N"], abs=1e-5)
            assert abs(got["crushing_load_N"] - r["engine_crushing_load_N"]) <= 6 * TRUTH["tester"]["noise_N"]
            # first contact: the engine's is its first record at the threshold, the tester's a sample
            # (2.5 um) on a noisy toe; within 3 samples (measured: at most 6.4 um, 95 % within 3 um)
            assert abs(got["crushing_displacement_m"] - r["engine_crushing_displacement_m"]) <= 3 * step


def test_each_class_mean_is_the_engines_and_larger_granules_crush_at_larger_load(targets):
    step = TRUTH["tester"]["step_m"]
    by_size = sorted(TRUTH["classes"].items(), key=lambda kv: kv[1]["granule.diameter"])
    for name, c in by_size:
        t = targets[name]
        assert t["n"] == len(c["repeats"])
        engine_u = np.mean([r["engine_crushing_displacement_m"] for r in c["repeats"]])
        engine_f = np.mean([r["engine_crushing_load_N"] for r in c["repeats"]])
        assert abs(t["displacement_m"] - engine_u) <= step
        assert abs(t["load_N"] - engine_f) <= 2 * TRUTH["tester"]["noise_N"]
        assert engine_u == pytest.approx(c["engine_mean"]["crushing_displacement_m"], rel=1e-12)
    loads = [targets[name]["load_N"] for name, _ in by_size]
    assert all(a < b for a, b in zip(loads, loads[1:])), loads
