"""An output path given on the command line never overwrites the command's input or a study's own files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bondcal.cli import main

CURVES = Path(__file__).resolve().parents[1] / "examples" / "coated-fertilizer" / "tests"  # the example tester curves


def _table(d: Path) -> Path:
    rng = np.random.default_rng(0)
    a, b = rng.uniform(1, 2, 30), rng.uniform(1, 2, 30)
    rows = ["a,b,y"] + [f"{x:.6f},{z:.6f},{3 * x + z * z + 1:.6f}" for x, z in zip(a, b)]
    path = d / "runs.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def _model(d: Path) -> Path:
    out = d / "model.json"
    assert main(["train", str(_table(d)), "--factors", "a,b", "--responses", "y", "--model", "rsm",
                 "--out", str(out)]) == 0
    return out


def test_train_refuses_out_equal_to_its_data(tmp_path, capsys):
    data = _table(tmp_path)
    before = data.read_bytes()
    rc = main(["train", str(data), "--factors", "a,b", "--responses", "y", "--model", "rsm", "--out", str(data)])
    assert rc == 2
    assert data.read_bytes() == before
    assert "--out" in capsys.readouterr().err


def test_invert_refuses_out_equal_to_its_model(tmp_path, capsys):
    model = _model(tmp_path)
    before = model.read_bytes()
    rc = main(["invert", str(model), "--target", "y=6", "--out", str(tmp_path / "." / "model.json")])
    assert rc == 2
    assert model.read_bytes() == before
    assert "input" in capsys.readouterr().err


@pytest.mark.parametrize("own", ["store.sqlite", "study.toml", "stages/inverse/candidates.csv", "curves/x.csv"])
def test_out_refuses_a_study_folders_own_files(tmp_path, capsys, own):
    model = _model(tmp_path)
    study = tmp_path / "study"
    (study / "stages" / "inverse").mkdir(parents=True)
    (study / "curves").mkdir()
    (study / "study.toml").write_text('[study]\nname = "x"\n')
    (study / "store.sqlite").write_bytes(b"SQLite format 3\x00 stored runs")
    target = study / own
    before = target.read_bytes() if target.exists() else None
    rc = main(["invert", str(model), "--target", "y=6", "--out", str(target)])
    assert rc == 2
    assert (target.read_bytes() if target.exists() else None) == before
    assert "own files" in capsys.readouterr().err


def test_out_beside_a_study_is_fine(tmp_path):
    model = _model(tmp_path)
    study = tmp_path / "study"
    study.mkdir()
    (study / "study.toml").write_text('[study]\nname = "x"\n')
    assert main(["invert", str(model), "--target", "y=6", "--out", str(study / "candidates.csv")]) == 0
    assert (study / "candidates.csv").read_text().startswith("rank")


def test_invert_refuses_bounds_whose_width_overflows(tmp_path, capsys):
    model = _model(tmp_path)  # -1e308:1e308 gave a candidate a = inf, exit 0
    assert main(["invert", str(model), "--target", "y=6", "--bounds", "a=-1e308:1e308"]) == 2
    assert "bounds of a" in capsys.readouterr().err


def test_train_refuses_a_learning_rate_that_diverges(tmp_path, capsys):
    """--trainer gd --learning-rate 1e308 saved PSO's untrained weights (R about 0.13) with numpy
    overflow warnings, exit 0. It is now refused before training: learning rates are held to
    (0, 100], as in a study's [surrogate.options]."""
    import numpy as np

    rng = np.random.default_rng(0)
    a, b = rng.uniform(1e-4, 3e-4, 30), rng.uniform(8e5, 1.2e6, 30)
    data = tmp_path / "tr.csv"
    data.write_text("a,b,Y\n" + "".join(f"{p:.6g},{q:.6g},{3e5 * p + q * 1e-5 + 1:.6g}\n" for p, q in zip(a, b)))
    argv = ["train", str(data), "--factors", "a,b", "--responses", "Y", "--trainer", "gd", "--hidden", "4",
            "--out", str(tmp_path / "m.json")]
    assert main(argv + ["--learning-rate", "1e308"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "learning_rate" in err and "1e+308" in err and "RuntimeWarning" not in err, err
    assert not (tmp_path / "m.json").exists()
    assert main(argv + ["--learning-rate", "0.3"]) == 0  # the paper's rate still trains


@pytest.mark.parametrize("command", ["run", "advise"])
def test_an_empty_executor_is_refused_not_taken_as_not_given(tmp_path, capsys, command):
    from study_helpers import write_study

    cfg = write_study(tmp_path / "s")
    target = str(cfg) if command == "run" else str(cfg.parent)
    with pytest.raises(SystemExit) as exc:  # argparse's exit, as every bad option value
        main([command, target, "--executor", ""])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--executor: must not be empty" in err and err.count("\n") == 1
    assert not (cfg.parent / "store.sqlite").exists()  # refused before anything ran


def _outputs(d: Path) -> dict[str, list[str]]:
    """One command line per command of the statistics/surrogate surface that writes a file named by an option."""
    data, model = _table(d), _model(d)
    return {
        "design": ["design", "pb", "--factor", "a=0:1", "--factor", "b=0:1", "--out", "{out}"],
        "anova": ["anova", str(data), "--factors", "a,b", "--responses", "y", "--csv", "{out}"],
        "ascent": ["ascent", str(data), "--factors", "a,b", "--responses", "y", "--target", "y=6", "--out", "{out}"],
        "train": ["train", str(data), "--factors", "a,b", "--responses", "y", "--model", "rsm", "--out", "{out}"],
        "invert": ["invert", str(model), "--target", "y=6", "--out", "{out}"],
        "target": ["target", str(CURVES / "Specimen_RawData_1.csv"), "--csv", "{out}"],
    }


@pytest.mark.parametrize("command", ["design", "anova", "ascent", "train", "invert"])
def test_an_out_path_that_is_a_named_pipe_is_refused_and_kept(tmp_path, capsys, command):
    """A FIFO as the output hung the command until a reader came (design, anova, ascent, invert), or
    was replaced by a regular file by the temporary-file-and-rename write (train)."""
    import os
    import stat

    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    argv = [a.replace("{out}", str(fifo)) for a in _outputs(tmp_path)[command]]
    capsys.readouterr()
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # a reader, so that the old code's write cannot hang
    try:
        rc = main(argv)
        try:
            written = os.read(reader, 1 << 16)
        except BlockingIOError:
            written = b""
    finally:
        os.close(reader)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and written == b""
    assert "named pipe" in err and str(fifo) in err and err.count("\n") == 1, err


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_a_written_model_has_the_permissions_of_a_plain_write(tmp_path, umask):
    """train wrote model.json through a temporary file made 0o600, so the rest of a lab could not
    read it, and a rewritten file lost its own mode."""
    import os
    import stat

    data = _table(tmp_path)
    new, old = tmp_path / "new.json", tmp_path / "old.json"
    old.write_text("{}")
    old.chmod(0o640)
    before = os.umask(umask)
    try:
        for out in (new, old):
            assert main(["train", str(data), "--factors", "a,b", "--responses", "y", "--model", "rsm",
                         "--out", str(out)]) == 0
    finally:
        os.umask(before)
    assert stat.S_IMODE(new.stat().st_mode) == 0o666 & ~umask
    assert stat.S_IMODE(old.stat().st_mode) == 0o640


def _file_size_limit(limit: int):
    """preexec_fn of a child whose writes past ``limit`` bytes fail with EFBIG (a full disk, a quota)."""
    import resource
    import signal

    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


@pytest.mark.parametrize("command", ["design", "anova", "ascent", "invert", "target"])
def test_a_write_error_is_one_line_and_leaves_the_old_file(tmp_path, command):
    """Under a full disk the CSV outputs were written in place: one line, exit 2, and a truncated,
    partial table where the previous one had been."""
    import os
    import subprocess
    import sys

    import bondcal

    out = tmp_path / "out.csv"
    old = b"previous,table\n1,2\n"
    out.write_bytes(old)
    argv = [a.replace("{out}", str(out)) for a in _outputs(tmp_path)[command]]
    env = dict(os.environ, PYTHONPATH=str(Path(bondcal.__file__).parents[1]), PYTHONDONTWRITEBYTECODE="1")
    p = subprocess.run([sys.executable, "-m", "bondcal", *argv], capture_output=True, text=True, env=env,
                       cwd=tmp_path, preexec_fn=_file_size_limit(100), timeout=120)
    assert p.returncode == 2, p.stderr
    assert str(out) in p.stderr and "File too large" in p.stderr and p.stderr.count("\n") == 1, p.stderr
    assert out.read_bytes() == old
    assert sorted(f.name for f in tmp_path.iterdir() if f.name.startswith(".")) == []  # no temporary file left


@pytest.mark.parametrize("argv", [
    ["anova", "{data}", "--factors", "a,b", "--responses", "y", "--csv", "{data}"],
    ["ascent", "{data}", "--factors", "a,b", "--responses", "y", "--target", "y=6", "--out", "{data}"],
    ["ascent", "{data}", "--factors", "a,b", "--responses", "y", "--target", "y=6", "--results", "{steps}",
     "--out", "{d}/./steps.csv"],
])
def test_anova_and_ascent_refuse_an_output_that_is_their_input(tmp_path, capsys, argv):
    """anova RESULTS.csv --csv RESULTS.csv replaced the results with the ANOVA tables, and ascent
    --out its screening (or --results) table with the steps."""
    data = _table(tmp_path)
    steps = tmp_path / "steps.csv"
    steps.write_text("step,y\n1,5\n2,5.5\n3,6.2\n4,7\n5,8\n")
    before = {p: p.read_bytes() for p in (data, steps)}
    rc = main([a.format(data=data, steps=steps, d=tmp_path) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2 and "overwrite the input" in err and err.count("\n") == 1, err
    assert {p: p.read_bytes() for p in before} == before
