"""CLI: bondcal design / anova / ascent, including bad input (one line, exit 2)."""

import io
import json
import shutil

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.cli import main

from paths import PAPER_TABLES

# The paper's tables, as CSV in tests/data/paper.
TABLES = PAPER_TABLES

T2 = str(TABLES / "table2_plackett_burman.csv")
T4 = str(TABLES / "table4_steepest_ascent.csv")
FAC = "X1,X2,X3,X4,X5"
TARGETS = ["--target", "Y1=0.45", "--target", "Y2=58.668"]
PAPER_PATH = ["--base", "X1=8e9", "--base", "X2=1.6e10", "--base", "X4=1e6", "--base", "X5=0.18",
              "--step", "X1=0.8e9", "--step", "X2=-0.16e10", "--step", "X4=0.1e6", "--step", "X5=0.01"]


def one_line_error(capsys, argv, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error:" in err and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


def test_design_pb_and_factorial(tmp_path, capsys):
    out = tmp_path / "pb.csv"
    assert main(["design", "pb", "--factor", "X1=6.4e9:9.6e9", "--factor", "X5=0.16:0.24",
                 "--randomize", "--seed", "3", "--out", str(out)]) == 0
    d = pd.read_csv(out)
    assert len(d) == 12 and {"run", "run_order", "X1", "X5", "D1", "D9", "X1_coded"} <= set(d)
    assert set(d["X5"]) == {0.16, 0.24}
    out2 = tmp_path / "ff.csv"
    assert main(["design", "factorial", "--levels", "4", "--out", str(out2)]
                + sum([["--factor", f"X{i}=1:2"] for i in range(4)], [])) == 0
    assert len(pd.read_csv(out2)) == 256
    assert main(["design", "lhs", "--runs", "7", "--seed", "1", "--factor", "a=0:1"]) == 0
    assert len(pd.read_csv(io.StringIO(capsys.readouterr().out))) == 7


@pytest.mark.parametrize("argv,words", [
    (["design", "pb", "--factor", "X1=2:1"], ["X1", "LOW < HIGH"]),
    (["design", "pb", "--factor", "X1=a:1"], ["X1=a:1", "'a'"]),
    (["design", "pb", "--factor", "X1"], ["NAME=LOW:HIGH"]),
    (["design", "lhs", "--factor", "X1=0:1"], ["--runs"]),
    (["design", "lhs", "--runs", "0", "--factor", "X1=0:1"], ["'runs'", "--runs", "Got 0"]),
    (["design", "sobol", "--runs", "-3", "--factor", "X1=0:1"], ["'runs'", "--runs", "Got -3"]),
    (["design", "pb", "--factor", "X1=0:1", "--factor", "X1=0:2"], ["X1"]),
])
def test_design_bad_input(capsys, argv, words):
    one_line_error(capsys, argv, *words)


def test_anova_paper_table2(tmp_path, capsys):
    csv, png = tmp_path / "a.csv", tmp_path / "p.png"
    assert main(["anova", T2, "--factors", FAC, "--responses", "Y1,Y2", "--json",
                 "--csv", str(csv), "--plot", str(png)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["Y1"]["significant_factors"] == ["X1", "X2", "X5"]
    assert d["Y2"]["significant_factors"] == ["X1", "X4", "X5"]
    assert abs(d["Y1"]["table"]["Model"]["F"] - 42.07) < 0.05
    t = pd.read_csv(csv)
    assert len(t) == 2 * 8 and {"response", "source", "sum_sq", "p_value"} <= set(t)
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"


def _bad_csv(tmp_path, edit):
    p = tmp_path / "bad.csv"
    lines = open(T2).read().splitlines()
    p.write_text("\n".join(edit(lines)) + "\n")
    return str(p)


def test_anova_bad_input(tmp_path, capsys):
    def nonnum(lines):
        lines[3] = lines[3].replace("0.355", "abc")
        return lines
    p = _bad_csv(tmp_path, nonnum)
    one_line_error(capsys, ["anova", p, "--factors", FAC, "--responses", "Y1"],
                   "bad.csv", "row 4", "'Y1'", "'abc'")
    p = _bad_csv(tmp_path, lambda ls: [ls[0].replace("X5", "X4")] + ls[1:])
    one_line_error(capsys, ["anova", p, "--factors", "X1,X4", "--responses", "Y1"], "X4", "more than once")
    one_line_error(capsys, ["anova", T2, "--factors", "X1,X6", "--responses", "Y1"], "X6", "missing")
    p = _bad_csv(tmp_path, lambda ls: [ls[0]] + [",".join(r.split(",")[:3] + ["5e5"] + r.split(",")[4:]) for r in ls[1:]])
    one_line_error(capsys, ["anova", p, "--factors", FAC, "--responses", "Y1"], "X3", "constant")
    p = _bad_csv(tmp_path, lambda ls: ls[:6])
    one_line_error(capsys, ["anova", p, "--factors", FAC, "--responses", "Y1"], "Too few runs", "bad.csv")
    one_line_error(capsys, ["anova", str(tmp_path / "nope.csv"), "--factors", FAC, "--responses", "Y1"],
                   "nope.csv")


def test_ascent_plan_and_range(tmp_path, capsys):
    assert main(["ascent", T2, "--factors", FAC, "--responses", "Y1,Y2", *TARGETS, *PAPER_PATH,
                 "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert [s["X2"] for s in plan["steps"]] == pytest.approx([1.6e10, 1.44e10, 1.28e10, 1.12e10, 9.6e9])
    png = tmp_path / "asc.svg"
    assert main(["ascent", T2, "--factors", FAC, "--responses", "Y1,Y2", *TARGETS, *PAPER_PATH,
                 "--results", T4, "--json", "--plot", str(png)]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["best_step"] == 3 and res["window"] == [1, 4]
    assert res["levels"]["X5"] == pytest.approx([0.18, 0.19, 0.20, 0.21])
    assert png.read_text().lstrip().startswith("<?xml")


def test_ascent_bad_input(tmp_path, capsys):
    base = ["ascent", T2, "--factors", FAC, "--responses", "Y1,Y2"]
    one_line_error(capsys, base + ["--target", "Y1=0", "--target", "Y2=58.668"], "Y1", "zero")
    one_line_error(capsys, base + ["--target", "Y1=0.45"], "Y2")
    bad = tmp_path / "steps.csv"
    shutil.copy(T4, bad)
    bad.write_text(bad.read_text().replace("63.534", ""))
    one_line_error(capsys, base + TARGETS + PAPER_PATH + ["--results", str(bad)],
                   "steps.csv", "row 4", "'Y2'", "empty")


def test_design_to_anova_round_trip(tmp_path, capsys):
    """A PB design written by `bondcal design`, responses from a known first-order model:
    `bondcal anova` recovers its effects and its active factors, with the dummies pooled."""
    out = tmp_path / "pb.csv"
    assert main(["design", "pb", "--factor", "A=10:20", "--factor", "B=0.1:0.3", "--factor", "C=-5:5",
                 "--out", str(out)]) == 0
    d = pd.read_csv(out)
    noise = 0.01 * d["D1"] - 0.02 * d["D5"]  # orthogonal to the factors
    d["Y"] = 7.0 + 3.0 * d["A_coded"] - 2.0 * d["C_coded"] + noise
    d.to_csv(out, index=False)
    dummies = ",".join(f"D{i}" for i in range(1, 9))
    assert main(["anova", str(out), "--factors", "A,B,C", "--responses", "Y", "--dummies", dummies,
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["Y"]
    assert r["significant_factors"] == ["A", "C"]
    assert r["effects"]["A"] == pytest.approx(6.0) and r["effects"]["C"] == pytest.approx(-4.0)
    assert r["coefficients"]["Intercept"] == pytest.approx(7.0)
    assert r["dummy_sum_sq"]["D1"] == pytest.approx(12 * 0.01**2)
    assert sum(r["dummy_sum_sq"].values()) == pytest.approx(r["table"]["Residual"]["sum_sq"])


@pytest.mark.parametrize("dummy, words", [
    ("X1", ["'X1'", "factor and as a dummy"]),  # was a TypeError from pandas
    ("Y1", ["'Y1'", "response and as a dummy"]),  # was "24 response values for 12 runs"
    ("Y2", ["'Y2'", "not at two levels", "11 distinct"]),  # was pooled as if it were a dummy
    ("run", ["'run'", "not at two levels", "12 distinct"]),
])
def test_anova_refuses_a_dummy_that_is_not_an_unused_two_level_column(capsys, dummy, words):
    one_line_error(capsys, ["anova", T2, "--factors", FAC, "--responses", "Y1", "--dummies", dummy], *words)


def test_anova_refuses_a_two_level_dummy_that_is_not_orthogonal(tmp_path, capsys):
    """A 0/1 column equal to a factor's sign is at two levels but is that factor again: its
    (d . r)^2 / d . d would not be a part of the residual."""
    d = pd.read_csv(T2)
    d["D1"] = (d["X1"] > d["X1"].mean()).astype(int)
    d["D2"] = [1] * 7 + [0] * 5  # unequal counts: not orthogonal to the mean
    d.to_csv(tmp_path / "t2.csv", index=False)
    argv = ["anova", str(tmp_path / "t2.csv"), "--factors", FAC, "--responses", "Y1", "--dummies"]
    one_line_error(capsys, argv + ["D1"], "'D1'", "not orthogonal to factor 'X1'")
    one_line_error(capsys, argv + ["D2"], "'D2'", "not orthogonal to the mean")


@pytest.mark.parametrize("kind", ["lhs", "sobol"])
def test_the_same_design_command_gives_the_same_design(tmp_path, capsys, kind):
    """No --seed means seed 0, not a random draw: a design written again for EDEM is the same."""
    argv = ["design", kind, "--factor", "a=1:2", "--factor", "b=3:4", "--runs", "8", "--randomize"]
    files = []
    for i in range(2):
        files.append(tmp_path / f"d{i}.csv")
        assert main([*argv, "--out", str(files[-1])]) == 0
    assert "seed 0" in capsys.readouterr().err
    assert files[0].read_text() == files[1].read_text()
    assert main([*argv, "--seed", "1", "--out", str(tmp_path / "d2.csv")]) == 0
    assert (tmp_path / "d2.csv").read_text() != files[0].read_text()


@pytest.mark.parametrize("value", ["-1e9", "-5.e8", "-.5E+9"])
def test_a_negative_number_in_scientific_notation_is_a_value_not_an_option(capsys, value):
    """argparse took "-1e9" for an option ("--step-size: expected one argument"); it now reaches
    the check of the value itself, which names it."""
    err = one_line_error(capsys, ["ascent", T2, "--factors", FAC, "--responses", "Y1,Y2", *TARGETS,
                                  "--step-factor", "X1", "--step-size", value], "step_size", "(0, inf)")
    assert "expected one argument" not in err and str(float(value)) in err


@pytest.mark.parametrize("name, words", [
    ("D1", ["'D1'", "dummy column"]),  # was a second D1 column, read back as the dummy's -1/+1
    ("run", ["'run'", "run number"]),  # was a ValueError traceback from pandas
    ("A_coded", ["'A_coded'", "factor 'A' in coded units"]),  # was two A_coded columns
    ("A,B", ["'A,B'", "commas"]),  # could not be named in --factors A,B afterwards
])
def test_design_refuses_a_factor_named_as_a_column_it_writes(tmp_path, capsys, name, words):
    one_line_error(capsys, ["design", "pb", "--factor", f"{name}=1:2", "--factor", "A=3:4",
                            "--out", str(tmp_path / "pb.csv")], *words)
    assert not (tmp_path / "pb.csv").exists()


def test_design_randomized_refuses_a_factor_named_run_order(tmp_path, capsys):
    one_line_error(capsys, ["design", "lhs", "--runs", "4", "--factor", "run_order=1:2", "--randomize"],
                   "'run_order'", "randomised order")


@settings(max_examples=15, deadline=None)
@given(exponent=st.floats(min_value=-320, max_value=-160), command=st.sampled_from(["anova", "ascent", "train"]))
def test_a_column_whose_squares_underflow_is_refused(tmp_path_factory, exponent, command):
    """Table 2's Y1 in units of 1e-300: the squares of its deviations underflow to 0, so anova printed
    NaN statistics with numpy warnings, ascent said no factor is significant, and train printed R = nan."""
    import contextlib

    t2 = pd.read_csv(T2)
    t2["Y1"] = t2["Y1"] * 10.0**exponent
    path = tmp_path_factory.mktemp("tiny") / "t2.csv"
    t2.to_csv(path, index=False)
    argv = {"anova": ["anova", str(path), "--factors", FAC, "--responses", "Y1,Y2"],
            "ascent": ["ascent", str(path), "--factors", FAC, "--responses", "Y1,Y2", *TARGETS],
            "train": ["train", str(path), "--factors", FAC, "--responses", "Y1,Y2", "--model", "rsm",
                      "--out", str(path.with_suffix(".json"))]}[command]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    if t2["Y1"].max() == t2["Y1"].min():  # so small that every value is the same (0): the constant-column line
        assert rc == 2
        return
    assert rc == 2, err.getvalue()
    assert "column 'Y1'" in err.getvalue() and str(path) in err.getvalue() and "Warning" not in err.getvalue()
    assert len(err.getvalue().strip().splitlines()) == 1, err.getvalue()


def test_a_column_in_small_units_whose_squares_do_not_underflow_gives_the_same_anova(tmp_path, capsys):
    """The limit refuses only what underflows: Y1 in units of 1e-100 has Table 2's F values."""
    t2 = pd.read_csv(T2)
    t2["Y1"] = t2["Y1"] * 1e-100
    path = tmp_path / "t2.csv"
    t2.to_csv(path, index=False)
    F = {}
    for name, p in (("paper", T2), ("small", str(path))):
        assert main(["anova", p, "--factors", FAC, "--responses", "Y1", "--json"]) == 0
        F[name] = json.loads(capsys.readouterr().out)["Y1"]["table"]
    assert F["small"].keys() == F["paper"].keys()
    for term, row in F["paper"].items():  # F is invariant to the unit of the response
        if row.get("F") is not None:
            assert F["small"][term]["F"] == pytest.approx(row["F"], rel=1e-9), term
            assert F["small"][term]["significant"] == row["significant"]


def _results_file(path, kind):
    if kind == "not utf-8":
        path.write_bytes(b"\xff\xfe\x00step,Y1,Y2\n1,0.4,50\n")
    else:  # a sparse 3 GiB file: claimed, never written
        with path.open("wb") as fh:
            fh.truncate(3 * 1024**3)
    return path


@pytest.mark.parametrize("kind, words", [("not utf-8", "byte 0xff"), ("sparse 3 GiB", "MiB")])
def test_ascent_reads_the_results_header_through_the_same_checks(tmp_path, kind, words):
    """ascent --results read the header with pandas before read_table's checks: a byte that is not
    UTF-8 was a UnicodeDecodeError traceback, and a 3 GiB file was read whole (a MemoryError
    under a 2 GiB address space) before the size limit refused it."""
    import os
    import resource
    import subprocess
    import sys
    from pathlib import Path

    import bondcal

    results = _results_file(tmp_path / "steps.csv", kind)

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (2 * 1024**3, 2 * 1024**3))

    env = dict(os.environ, PYTHONPATH=str(Path(bondcal.__file__).parents[1]))
    p = subprocess.run([sys.executable, "-m", "bondcal", "ascent", T2, "--factors", FAC, "--responses", "Y1,Y2",
                        *TARGETS, *PAPER_PATH, "--results", str(results)], capture_output=True, text=True,
                       env=env, preexec_fn=limit, timeout=300)
    assert p.returncode == 2, p.stderr[-2000:]
    assert str(results) in p.stderr and words in p.stderr and p.stderr.count("\n") == 1, p.stderr[-2000:]


# two values of each option: a kind that uses the option gives two designs; one that ignores it, one
OPTION_VALUES = {"runs": (["--runs", "12"], ["--runs", "20"]), "levels": (["--levels", "3"], ["--levels", "4"]),
                 "center": (["--center", "1"], ["--center", "2"]),
                 "alpha": (["--alpha", "orthogonal"], ["--alpha", "2"]), "randomize": (["--randomize"], [])}


@pytest.mark.parametrize("kind", ["pb", "factorial", "lhs", "sobol", "ccd", "bbd"])
@pytest.mark.parametrize("option", sorted(OPTION_VALUES))
def test_an_option_the_kind_ignores_is_one_warning(capsys, kind, option):
    """`design pb --levels 3` (or --alpha, --center) wrote the 2-level design without a word; now
    an option that changes nothing in the kind's design is one warning line naming it and the kind."""
    base = ["design", kind, "--seed", "1"] + sum([["--factor", f"X{i}=0:1"] for i in range(3)], [])
    if option != "runs" and kind in ("lhs", "sobol"):
        base += ["--runs", "8"]
    first, second = OPTION_VALUES[option]
    assert main(base + second) == 0
    other = capsys.readouterr().out
    assert main(base + first) == 0
    out, err = capsys.readouterr()
    warned = [ln for ln in err.splitlines() if "warning" in ln]
    if out == other:
        assert warned == [f"bondcal design: warning: --{option} is not used by the {kind} design (ignored)."]
    else:
        assert warned == []
