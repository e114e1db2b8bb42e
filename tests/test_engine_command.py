"""Command-template engine: a program per point, without a shell, with a timeout."""

import json
import re
import shutil
import sys
import textwrap
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.errors import EngineError
from bondcal.core.parameters import defaults
from bondcal.engines import get_engine
from bondcal.engines.command import IN_STUDY, CommandEngine, parse_template

# A stand-in DEM program: reads the params file, answers by mode (passed as an argument).
PROGRAM = textwrap.dedent("""
    import json, os, sys, time
    params, out, mode = sys.argv[1], sys.argv[2], sys.argv[3]
    p = json.load(open(params))
    assert os.path.dirname(params) == os.getcwd()
    if set(os.listdir(".")) - {"params.json", "packing.csv"}:
        sys.exit("working folder not fresh: %s" % os.listdir("."))
    rb = p["model"]["bond.radius"]
    if mode == "responses":
        r = {"crushing_displacement_m": 2 * rb, "crushing_load_N": 1e6 * rb,
             "diagnostics": {"echo": sys.argv[4:]}}
    elif mode == "curve":
        x = [i * 1e-5 for i in range(100)]
        f = [1e5 * xi if xi < 5e-4 else 1.0 for xi in x]  # linear rise to 50 N at 0.5 mm, then a drop
        r = {"travel_m": x, "force_top_N": f, "force_bottom_N": f}
    elif mode == "rising":
        x = [i * 1e-5 for i in range(100)]
        r = {"travel_m": x, "force_top_N": [1e5 * xi for xi in x]}
    elif mode == "crash":
        print("step 1000: bond overflow", file=sys.stderr)
        sys.exit(3)
    elif mode == "sleep":
        time.sleep(60)
    elif mode == "nothing":
        sys.exit(0)
    elif mode == "garbage":
        open(out, "w").write("{not json")
        sys.exit(0)
    elif mode == "half":
        r = {"crushing_load_N": 10.0}
    elif mode == "packing":
        rows = open(sys.argv[4]).read().split()
        r = {"crushing_displacement_m": 1e-3, "crushing_load_N": float(len(rows) - 1)}
    elif mode == "unstable":
        r = {"status": "unstable", "message": "energy grew"}
    elif mode == "deep":
        open(out, "w").write("[" * 100000 + "]" * 100000)
        sys.exit(0)
    elif mode == "deep-diagnostics":
        r = {"crushing_displacement_m": 4e-4, "crushing_load_N": 50.0}
        for _ in range(40):
            r = {"crushing_displacement_m": 4e-4, "crushing_load_N": 50.0, "diagnostics": {"d": r}}
    elif mode == "fifo":
        os.mkfifo(out)
        sys.exit(0)
    elif mode == "device":
        os.symlink("/dev/zero", out)
        sys.exit(0)
    elif mode == "typo-status":  # the run failed, but the key is misspelt
        r = {"Status": "failed", "crushing_displacement_m": 4e-4, "crushing_load_N": 50.0}
    elif mode == "extra-unit":  # the load in kN beside a default-unit displacement
        r = {"crushing_displacement_m": 4e-4, "crushing_load_N": 50.0, "crushing_load_kN": 0.05}
    elif mode == "link":  # a result kept elsewhere and linked in: every run reads the last one written
        shared = os.path.join(os.path.dirname(sys.argv[0]), "shared.json")
        json.dump({"crushing_displacement_m": 4e-4, "crushing_load_N": 50.0}, open(shared, "w"))
        os.symlink(shared, out)
        sys.exit(0)
    elif mode == "echo-key":  # the run key of the params file it read: must be this run's
        r = {"crushing_displacement_m": 4e-4, "crushing_load_N": 50.0, "run_key": p["run_key"]}
    elif mode == "other-key":  # a result made for another point (a cache, a shared file)
        r = {"crushing_displacement_m": 4e-4, "crushing_load_N": 50.0, "run_key": "0123456789abcdef"}
    elif mode == "spoof":
        r = {"crushing_displacement_m": 4e-4, "crushing_load_N": 50.0,
             "diagnostics": {"engine": "builtin", "engine_version": "0.1.0", "returncode": 7, "command": ["x"],
                             "note": "kept"}}
    elif mode == "huge-load":
        r = {"crushing_displacement_m": 4e-4, "crushing_load_N": 1e308}
    elif mode == "taller-than-granule":
        r = {"crushing_displacement_m": 0.45, "crushing_load_N": 50.0}
    elif mode == "huge-integer":  # a 400-digit JSON integer: no float holds it
        r = {"crushing_displacement_m": 4e-4, "crushing_load_N": 10 ** 400}
    elif mode == "huge-integer-curve":
        r = {"travel_m": [0.0, 1e-4, 10 ** 400], "force_top_N": [0.0, 50.0, 1.0]}
    elif mode == "twice":  # JSON keeps the last: 0.058 (kN) would have been stored, 58 (N) dropped
        open(out, "w").write('{"crushing_displacement_m": 4e-4, "crushing_load_N": 58.0, "crushing_load_N": 0.058}')
        sys.exit(0)
    elif mode == "empty-curve":
        r = {"travel_m": [], "force_top_N": []}
    elif mode == "stdout":  # the result printed, not written into {result_json}
        print("step 1000 done")
        print(json.dumps({"crushing_displacement_m": 4.5e-4, "crushing_load_N": 58.0}))
        sys.exit(0)
    elif mode.startswith("encoded:"):  # a result in the encoding a Windows program writes
        open(out, "w", encoding=mode[8:]).write(json.dumps({"crushing_displacement_m": 4.5e-4, "crushing_load_N": 58.0}))
        sys.exit(0)
    elif mode == "long-message":
        r = {"status": "failed", "message": "solver log:\\n" + "bond overflow\\n" * 400000}
    json.dump(r, open(out, "w"))
""")


@pytest.fixture
def program(tmp_path):
    path = tmp_path / "fake_dem.py"
    path.write_text(PROGRAM)
    return str(path)


def _engine(program, mode, *extra, **kw):
    return CommandEngine(command=[sys.executable, program, "{params_json}", "{result_json}", mode, *extra], **kw)


POINTS = [{"bond.radius": 0.16e-3}, {"bond.radius": 0.24e-3}]


def test_responses_per_point_in_order_and_arguments_passed_literally(program):
    eng = _engine(program, "responses", "a;b", "$HOME", "{{literal}}")
    res = eng.evaluate(defaults(), POINTS)
    assert [r.status for r in res] == ["ok", "ok"]
    for r, p in zip(res, POINTS):
        assert r.crushing_displacement_m == pytest.approx(2 * p["bond.radius"])
        assert r.point == p
        assert r.diagnostics["echo"] == ["a;b", "$HOME", "{literal}"]  # no shell, no expansion
        assert r.diagnostics["wall_s"] > 0 and r.diagnostics["engine"] == "command"


def test_curve_goes_through_the_shared_detector(program):
    ok, = _engine(program, "curve").evaluate(defaults(), POINTS[:1])
    assert ok.ok
    assert ok.crushing_load_N == pytest.approx(1e5 * 4.9e-4)  # last sample before the drop
    # first contact: the first sample reaching the detector's 0.05 N threshold, at 1e-5 m
    assert ok.crushing_displacement_m == pytest.approx(4.9e-4 - 1e-5)
    rising, = _engine(program, "rising").evaluate(defaults(), POINTS[:1])
    assert rising.status == "no-crush" and "no drop" in rising.message


@pytest.mark.parametrize("mode,match", [
    ("crash", r"exit status 3; stderr: step 1000: bond overflow"),
    ("nothing", "wrote no result file"),
    ("stdout", r"wrote no result file result\.json; its stdout ends with '\{\"crushing_displacement_m\": "
               r"0\.00045, \"crushing_load_N\": 58\.0\}': write the result into the file named by the \{result_json\}"),
    ("garbage", "not valid JSON"),
    ("half", "gives crushing_load_N but not the other"),
    ("deep", "nested more than 32 deep"),  # was a RecursionError traceback
    ("deep-diagnostics", "nested more than 32 deep"),
    ("fifo", "is a named pipe, not a file"),  # never opened for reading (it would block)
    ("device", r"symbolic link \(to '/dev/zero'\), not a file"),  # never read (/dev/zero has no end)
    ("typo-status", r"unknown key 'Status'\. Did you mean 'status'\?"),  # was stored ok
    ("extra-unit", r"unknown key 'crushing_load_kN'.*belongs in 'diagnostics'"),
    ("link", r"result\.json is a symbolic link \(to '.*shared\.json'\), not a file"),  # was read: mixed runs
    ("other-key", r"run_key '0123456789abcdef' is not this run's \([0-9a-f]{16}\)"),
    ("huge-load", r"crushing load 1e\+308 N is not within"),  # was stored as ok: ANOVA F = inf
    ("taller-than-granule", "crushing displacement 0.45 m is not within"),
    ("huge-integer", r"'crushing_load_N' must be a positive number"),  # was an OverflowError out of the engine
    ("huge-integer-curve", r"'travel_m' must be a list of numbers"),
    ("empty-curve", r"result\.json: displacement and force must be"),  # raised: stopped the whole study
    ("twice", r"key 'crushing_load_N' is given twice"),  # the last one was stored ok
])
def test_failures_become_failed_runs_with_a_reason(program, match, mode):
    r, = _engine(program, mode).evaluate(defaults(), POINTS[:1])
    assert r.status == "failed"
    assert re.search(match, r.message)


@pytest.mark.parametrize("encoding", ["utf-8-sig", "utf-16", "utf-16-le", "utf-32"])
def test_a_result_file_with_a_bom_or_in_utf16_is_read(program, encoding):
    """.NET writes UTF-8 with a byte-order mark, PowerShell 5's Out-File UTF-16: every run failed
    as "not valid JSON" (RFC 8259 readers tell these apart by the first bytes, as json.loads does)."""
    r, = _engine(program, f"encoded:{encoding}").evaluate(defaults(), POINTS[:1])
    assert r.status == "ok", r.message
    assert (r.crushing_displacement_m, r.crushing_load_N) == (4.5e-4, 58.0)


def test_a_programs_long_message_is_kept_on_one_short_line(program):
    """A 5 MB message with newlines was stored whole and printed in the line that stops a stage."""
    r, = _engine(program, "long-message").evaluate(defaults(), POINTS[:1])
    assert r.status == "failed" and "\n" not in r.message
    assert r.message.startswith("solver log: | bond overflow") and len(r.message) < 1000


def test_the_programs_diagnostics_cannot_relabel_the_run(program):
    eng = _engine(program, "spoof")
    r, = eng.evaluate(defaults(), POINTS[:1])
    assert r.ok and r.diagnostics["note"] == "kept"
    # the store's engine / engine_version / packing_hash columns come from these: they read 'builtin'
    assert r.diagnostics["engine"] == "command" and r.diagnostics["engine_version"] == "1"
    assert r.diagnostics["command"] != ["x"] and r.diagnostics["returncode"] == 0


def test_an_echoed_run_key_of_this_run_is_accepted(program):
    r, = _engine(program, "echo-key").evaluate(defaults(), POINTS[:1])
    assert r.ok, r.message


def test_status_from_the_program_is_kept(program):
    r, = _engine(program, "unstable").evaluate(defaults(), POINTS[:1])
    assert r.status == "unstable" and r.message == "energy grew"


def test_timeout_kills_the_program_and_fails_the_run(program):
    t0 = time.perf_counter()
    r, = _engine(program, "sleep", timeout_s=0.5).evaluate(defaults(), POINTS[:1])
    assert time.perf_counter() - t0 < 10
    assert r.status == "failed" and "timed out after 0.5 s" in r.message


def test_keep_workdirs_keeps_the_params_file(program, tmp_path):
    eng = _engine(program, "responses", keep_workdirs=True, work_root=tmp_path / "runs")
    r1, r2 = eng.evaluate(defaults(), POINTS)
    assert r1.diagnostics["workdir"] != r2.diagnostics["workdir"]
    sent = json.loads((tmp_path / "runs").joinpath(r1.diagnostics["workdir"], "params.json").read_text())
    assert sent["point"] == POINTS[0] and sent["model"]["bond.radius"] == POINTS[0]["bond.radius"]
    assert sent["units"]["bond.radius"] == "m"
    assert set(defaults()) <= set(sent["model"])


@pytest.mark.parametrize("command,match", [
    (["my-dem", "{params}", "{result_json}"], r"Unknown placeholder '\{params\}'.*Did you mean 'params_json'"),
    (["my-dem", "{params_json}"], r"must contain '\{result_json\}'"),
    (["my-dem", "{result_json"], "Malformed placeholder"),
    # a valid name with a format or conversion read "Unknown placeholder '{result_json}'. Did you mean 'result_json'?"
    (["my-dem", "{result_json:>10}"], r"Placeholder '\{result_json\}' .* takes no conversion or format \(':>10'\)"),
    (["my-dem", "{result_json!r}"], r"takes no conversion or format \('!r'\); write it as '\{result_json\}'"),
    ("my-dem {result_json}", "non-empty list of strings"),
    ([], "non-empty list"),
])
def test_bad_templates_are_one_line_errors(command, match):
    with pytest.raises(EngineError, match=match) as exc:
        parse_template(command)
    assert "\n" not in str(exc.value)


def test_missing_program_is_an_engine_error():
    with pytest.raises(EngineError, match="'no-such-dem-program' is not found"):
        get_engine("command", command=["no-such-dem-program", "{result_json}"])


@pytest.mark.parametrize("opts,match", [
    ({"env": "OMP_NUM_THREADS=1"}, "'env' must be a table"),  # was AttributeError: 'str' ... 'items'
    ({"env": {"A=B": "1"}}, "invalid variable name 'A=B'"),  # was ValueError at the first run
    ({"env": {"A": "x\0y"}}, r"env\.A holds a NUL"),
    ({"env": {"A": {"b": 1}}}, r"env\.A must be a string or a number"),
    ({"extra_arg": "a\0b"}, "holds a NUL character"),  # was ValueError: embedded null byte
    ({"work_root": "FILE"}, "work_root .* is not a folder"),  # was FileExistsError at the first run
    ({"program": "DIR"}, "is a folder, not a program"),  # was 'not found (not on PATH and not a file)'
    ({"program": "NOEXEC"}, "is not executable"),  # was found only when the first run started
])
def test_bad_options_are_one_line_errors_when_the_engine_is_made(tmp_path, opts, match):
    (tmp_path / "a file").write_text("x")
    (tmp_path / "my dem").mkdir()
    (tmp_path / "dem.sh").write_text("#!/bin/sh\n")
    paths = {"FILE": str(tmp_path / "a file"), "DIR": str(tmp_path / "my dem"), "NOEXEC": str(tmp_path / "dem.sh")}
    opts = {k: paths.get(v, v) if isinstance(v, str) else v for k, v in opts.items()}
    command = [opts.pop("program", "/bin/true"), "{result_json}"] + ([opts.pop("extra_arg")] if "extra_arg" in opts else [])
    with pytest.raises(EngineError, match=match) as exc:
        get_engine("command", command=command, **opts)
    assert "\n" not in str(exc.value)


def test_env_numbers_and_booleans_reach_the_program_as_text(tmp_path):
    eng = get_engine("command", command=["/bin/true", "{result_json}"], env={"N": 1, "FLAG": True})
    assert eng.env == {"N": "1", "FLAG": "true"}


def test_settings_key_changes_with_the_template_and_label(program):
    a = _engine(program, "responses").settings_key({})
    b = _engine(program, "responses", label="v2").settings_key({})
    assert a != b and json.dumps(a)


def test_settings_key_changes_with_env(program):
    # env = {MY_DEM_MODEL = "v2"} reaches the program like an argument: runs made with v1 were reused
    a = _engine(program, "responses", env={"MY_DEM_MODEL": "v1"}).settings_key({})
    b = _engine(program, "responses", env={"MY_DEM_MODEL": "v2"}).settings_key({})
    assert a != b
    assert "env" not in _engine(program, "responses").settings_key({})  # unchanged for studies without env


# --------------------------------------------------------------------------- through a study ----
from bondcal.cli import main  # noqa: E402

POWER_LAW = textwrap.dedent("""
    import json, sys
    p = json.load(open(sys.argv[1]))["model"]
    rb, sn, st = p["bond.radius"] / 2e-4, p["bond.normal_stiffness_per_area"] / 8e9, p["bond.shear_stiffness_per_area"] / 1.6e10
    json.dump({"crushing_displacement_m": 4.26e-4 * rb ** 0.74 * sn ** 0.145 * st ** -0.18,
               "crushing_load_N": 59.7 * rb ** 2.1 * sn ** 0.3 * st ** 0.2}, open(sys.argv[2], "w"))
""")


def _study(tmp_path, engine_lines):
    d = tmp_path / "study"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    toml = d / "study.toml"
    text = toml.read_text().replace('name = "builtin"', engine_lines)
    # the profile's EDEM-equivalent [model] is the built-in engine's: refused here (force scale, ensemble)
    toml.write_text(re.sub(r"(?ms)^\[model\]\n.*?(?=^\[)", "", text))
    return toml


def test_a_study_stage_runs_on_the_command_engine(tmp_path, capsys):
    prog = tmp_path / "power_law_dem.py"
    prog.write_text(POWER_LAW)
    toml = _study(tmp_path, f'name = "command"\ncommand = {json.dumps([sys.executable, str(prog), "{params_json}", "{result_json}"])}\n'
                            'timeout_s = 60')
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0
    from bondcal.study.store import Store

    with Store.open(toml.parent, readonly=True) as store:
        assert store.counts("screening") == {"ok": 12}
        runs = store.runs("screening")
    rb = runs["bond.radius"] / 2e-4
    assert (runs["crushing_load_N"] / rb ** 2.1).round(6).nunique() > 1  # the other factors matter too


def test_unknown_placeholder_in_the_config_exits_2(tmp_path, capsys):
    toml = _study(tmp_path, 'name = "command"\ncommand = ["my-dem", "--params", "{params}", "--out", "{result_json}"]')
    capsys.readouterr()
    assert main(["run", str(toml), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("bondcal run: error: Unknown placeholder '{params}'") and "\n" not in err
    assert "{params_json}" in err


def test_packing_placeholder_writes_the_same_spheres(program, tmp_path):
    from bondcal.core.parameters import resolve
    from bondcal.dem.packing import Packing, load_packing_csv, save_packing_csv

    src = save_packing_csv(Packing([[0, 0, 0], [0, 0, 5e-4], [0, 5e-4, 0]], [2.5e-4] * 3), tmp_path / "p.csv")
    model = resolve({"packing.file": str(src)})
    eng = _engine(program, "packing", "{packing_csv}", keep_workdirs=True, work_root=tmp_path / "runs")
    r, = eng.evaluate(model, POINTS[:1])
    assert r.crushing_load_N == 3  # the program counted 3 spheres
    sent = load_packing_csv(f"{r.diagnostics['workdir']}/packing.csv")
    assert sent.sha256 == load_packing_csv(src).sha256
    assert eng.settings_key(model)["packing_hash"] == sent.sha256[:16]


def test_parallel_jobs_give_the_same_results_in_order(program):
    points = [{"bond.radius": (0.1 + 0.02 * i) * 1e-3} for i in range(6)]
    serial = _engine(program, "responses").evaluate(defaults(), points)
    parallel = _engine(program, "responses", jobs=3).evaluate(defaults(), points)
    assert [r.responses() for r in serial] == [r.responses() for r in parallel]
    assert [r.point for r in parallel] == points


def test_relative_program_path_is_resolved_before_runs_change_folder(tmp_path, monkeypatch):
    prog = tmp_path / "dem.py"
    prog.write_text(f"#!{sys.executable}\n" + POWER_LAW)
    prog.chmod(0o755)
    monkeypatch.chdir(tmp_path)
    r, = CommandEngine(command=["./dem.py", "{params_json}", "{result_json}"]).evaluate(defaults(), POINTS[:1])
    assert r.ok, r.message


def test_other_engines_follow_the_engine_protocol(program, tmp_path):
    """isinstance against the runtime-checkable Protocol, and the options every executor passes."""
    from bondcal.core.parameters import resolve
    from bondcal.dem.packing import Packing, save_packing_csv
    from bondcal.engines import Engine

    two = Packing([[0, 0, 0], [0, 0, 2e-3]], [1e-3, 1e-3])  # touching: one bond (a bondless packing is refused)
    model = resolve({"packing.file": str(save_packing_csv(two, tmp_path / "p.csv"))})

    engines = [get_engine("command", command=[sys.executable, program, "{params_json}", "{result_json}", "responses"],
                          workers=2, progress=False),
               get_engine("external", workers=2, progress=False)]
    if shutil.which("yade"):
        engines.append(get_engine("yade", workers=2, progress=False))
    for eng in engines:
        assert isinstance(eng, Engine)
        assert json.dumps(eng.settings_key(model))
        assert isinstance(eng.version, str) and eng.name in ("command", "external", "yade")


def test_a_relative_work_root_is_the_study_folders_whatever_the_current_folder(tmp_path, monkeypatch, capsys):
    """work_root = "runs" made its folders under the folder bondcal started in, and passed the program
    paths relative to it, which the program (in the run's folder) could not open: every run failed."""
    prog = tmp_path / "power_law_dem.py"
    prog.write_text(POWER_LAW)
    toml = _study(tmp_path, f'name = "command"\ncommand = {json.dumps([sys.executable, str(prog), "{params_json}", "{result_json}"])}\n'
                            'work_root = "runs"\nkeep_workdirs = true')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0, capsys.readouterr().err
    from bondcal.study.store import Store

    with Store.open(toml.parent, readonly=True) as store:
        assert store.counts("screening") == {"ok": 12}
        keys = store.runs("screening")["run_key"]
        folders = {Path(store.result(k, curves=False).diagnostics["workdir"]).parent.resolve() for k in keys}
    assert folders == {(toml.parent / "runs").resolve()}
    assert list(elsewhere.iterdir()) == []


def test_a_program_writing_kilonewtons_stops_the_study_and_keeps_its_runs(tmp_path, capsys):
    """A program that wrote the load in kN into crushing_load_N (0.06 for 60 N) was stored ok and
    the screening's ANOVA fitted the slip; now the study stops at that stage, naming the column, a
    run and its value, every time until --no-magnitude-check (the runs stay stored)."""
    from bondcal.study.store import Store

    prog = tmp_path / "kilonewton_dem.py"
    prog.write_text(POWER_LAW.replace('"crushing_load_N": 59.7', '"crushing_load_N": 59.7e-3'))
    toml = _study(tmp_path, f'name = "command"\ncommand = {json.dumps([sys.executable, str(prog), "{params_json}", "{result_json}"])}')
    for _ in range(2):  # not only when the runs are made: a second `bondcal run` stops too
        capsys.readouterr()
        assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "stage 'screening'" in err and "crushing_load_N" in err
        assert "kN written as N" in err and "--no-magnitude-check" in err
        run_id, value = re.search(r"run (screening-\d+) wrote crushing_load_N = ([0-9][0-9.e+-]*[0-9])", err).groups()
        with Store.open(toml.parent, readonly=True) as store:
            assert store.counts("screening") == {"ok": 12}  # stored, not lost
            runs = store.runs("screening").set_index("run_id")
        assert float(value) == pytest.approx(runs.loc[run_id, "crushing_load_N"], rel=1e-3)
        assert not (toml.parent / "stages" / "screening" / "done.json").exists()
    assert main(["run", str(toml), "--until", "screening", "--no-progress", "--no-magnitude-check"]) == 0
    assert (toml.parent / "stages" / "screening" / "done.json").exists()


@pytest.mark.parametrize("where", ["a file/runs", "/proc/bondcal-runs"])
def test_a_work_root_where_no_folder_can_be_made_is_one_line_naming_it(program, tmp_path, where):
    """A work_root under a file, or on a file system that takes no folder (/proc), was an OSError
    out of the engine (a line naming a path, not the option)."""
    (tmp_path / "a file").write_text("x")
    root = where if where.startswith("/") else str(tmp_path / where)
    eng = _engine(program, "responses", work_root=root)
    with pytest.raises(EngineError, match=rf"work_root '{re.escape(root)}' \(.+\); set work_root to a folder"):
        eng.evaluate(defaults(), POINTS)


def test_a_programs_relative_path_is_the_study_folders_not_the_current_folders(tmp_path, monkeypatch, capsys):
    """command = ["./dem.py", ...] was looked for in the folder bondcal started in: not found, or
    another dem.py there run silently. Started in the study folder, the settings key is the same."""
    toml = _study(tmp_path, 'name = "command"\ncommand = ["./dem.py", "{params_json}", "{result_json}"]')
    prog = toml.parent / "dem.py"
    prog.write_text(f"#!{sys.executable}\n" + POWER_LAW)
    prog.chmod(0o755)
    decoy = tmp_path / "elsewhere" / "dem.py"  # another program of that name where bondcal starts
    decoy.parent.mkdir()
    decoy.write_text(f"#!{sys.executable}\nimport sys\nsys.exit('the decoy ran')\n")
    decoy.chmod(0o755)
    monkeypatch.chdir(decoy.parent)
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0, capsys.readouterr().err
    from bondcal.study.config import load
    from bondcal.study.store import Store

    with Store.open(toml.parent, readonly=True) as store:
        assert store.counts("screening") == {"ok": 12}
    key_elsewhere = CommandEngine(**load(toml).engine_run_options()).settings_key({})
    monkeypatch.chdir(toml.parent)  # a study run from its own folder keeps its runs' key
    assert CommandEngine(**load(toml).engine_run_options()).settings_key({}) == key_elsewhere
    assert key_elsewhere["command"][0] == str(prog.resolve())


# --------------------------------------------------------------------------- a study folder that moves ----
def _own_program_study(tmp_path, name="dem.py"):
    """A command study whose program is its own file (``./dem.py``), which counts its runs in a
    file outside the study (an absolute argument, the same wherever the study is)."""
    toml = _study(tmp_path, f'name = "command"\ncommand = {json.dumps(["./" + name, "{params_json}", "{result_json}", str(tmp_path / "count")])}')
    prog = toml.parent / name
    prog.write_text(f"#!{sys.executable}\nimport sys\nopen(sys.argv[3], 'a').write('run\\n')\n" + POWER_LAW
                    + "r = json.load(open(sys.argv[2]))\nd, f = r['crushing_displacement_m'], r['crushing_load_N']\n"
                      "r.update(travel_m=[0, d, 2 * d], force_top_N=[0, f, f / 10])\njson.dump(r, open(sys.argv[2], 'w'))\n")
    prog.chmod(0o755)
    return toml


def _simulations(tmp_path, toml, capsys) -> int:
    """Run the study up to its screening; return how many times its program ran."""
    count = tmp_path / "count"
    count.write_text("")
    capsys.readouterr()
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0, capsys.readouterr().err
    return len(count.read_text().splitlines())


def _unfinish(toml) -> None:
    """The screening as if interrupted: its runs stored, the stage not done."""
    (toml.parent / "stages" / "screening" / "done.json").unlink()


def _move(toml, to):
    shutil.move(toml.parent, to)
    return to / toml.name


def _planned_runs(toml) -> int:
    from bondcal.study.store import Store

    with Store.open(toml.parent, readonly=True) as store:
        return len(store.planned("screening"))


def test_a_moved_study_with_its_own_program_simulates_nothing_again(tmp_path, capsys):
    """command = ["./dem.py", ...] keyed its runs with the program's absolute path: a study folder
    moved (to a cluster, another disk) simulated every stored run again, silently."""
    toml = _own_program_study(tmp_path)
    assert _simulations(tmp_path, toml, capsys) == _planned_runs(toml) > 0
    _unfinish(toml)
    moved = _move(toml, tmp_path / "elsewhere")
    assert _simulations(tmp_path, moved, capsys) == 0
    copy = tmp_path / "copy"  # a colleague's copy, with the original left in place
    shutil.copytree(moved.parent, copy)
    assert _simulations(tmp_path, copy / "study.toml", capsys) == 0


def test_a_store_keyed_by_the_programs_absolute_path_is_reused_then_moves(tmp_path, capsys, monkeypatch):
    """A store made before the program was keyed relative to the study (its key held the absolute
    path): run again where it is, nothing is simulated; then moved, nothing either (its runs were
    copied under the new key on that first run)."""
    from bondcal.study.store import Store

    toml = _own_program_study(tmp_path)
    with monkeypatch.context() as m:  # the engine as it was: settings_key as the only key
        _old_bondcal(m)
        n = _simulations(tmp_path, toml, capsys)
    assert n == _planned_runs(toml) > 0
    _unfinish(toml)
    assert _simulations(tmp_path, toml, capsys) == 0
    with Store.open(toml.parent, readonly=True) as store:  # the old rows are kept as they were, beside their copies
        simulated, planned = store.all_runs(), store.runs("screening")
        assert len(simulated) == n and store.counts() == {"ok": n}  # a copy is no simulation (sensitivity, runs.csv)
        assert list(store.statuses()) == list(simulated["run_key"])  # the sensitivity table's runs: no copy
        assert sum(len(part) for part in store.all_runs(chunk_rows=5)) == n  # runs.csv written in parts
        assert set(simulated["run_key"]).isdisjoint(planned["run_key"])  # the plan names the copies
        for key in store.runs("screening")["run_key"]:  # each with its own curve, the old row's file
            r = store.result(key)
            assert r.force_top_N.max() == r.crushing_load_N
    _unfinish(toml)
    moved = _move(toml, tmp_path / "elsewhere")
    assert _simulations(tmp_path, moved, capsys) == 0


def test_a_program_changed_for_another_path_is_simulated_again(tmp_path, capsys):
    """The key names the program by its path in the study: dem.py changed for dem2.py (the same
    bytes, which bondcal does not read) simulates again, as before."""
    toml = _own_program_study(tmp_path)
    n = _simulations(tmp_path, toml, capsys)
    _unfinish(toml)
    shutil.copy2(toml.parent / "dem.py", toml.parent / "dem2.py")
    toml.write_text(toml.read_text().replace('"./dem.py"', '"./dem2.py"'))
    assert _simulations(tmp_path, toml, capsys) == n > 0


_NAME = st.text(st.sampled_from("abz09_.- "), min_size=1, max_size=8).filter(lambda s: s not in (".", ".."))


@given(parts=st.lists(_NAME, min_size=1, max_size=3))
@settings(max_examples=50, deadline=None)
def test_only_paths_inside_the_study_folder_are_keyed_relative_to_it(tmp_path_factory, parts):
    """A program (or an argument) inside the study folder is keyed by its path from there; one
    outside it, a ``..`` that leaves it, a PATH name or a placeholder keep their text."""
    root = tmp_path_factory.getbasetemp()
    study = root / "study"
    inside = str(study.joinpath(*parts))
    outside = [str(root / "other" / Path(*parts)), str(study / ".." / Path(*parts)), "my-dem", "{result_json}",
               str(study) + "-old/" + "/".join(parts)]
    key = {"engine": "command", "command": [inside, *outside], "label": "v1"}
    got = CommandEngine.study_key(key, study)
    assert got["command"][0] == IN_STUDY + "/".join(parts)
    assert got["command"][1:] == outside and got["label"] == "v1"
    assert CommandEngine.study_key(key, root / "other")["command"][0] == inside


def test_a_missing_curve_of_a_store_keyed_by_the_absolute_path_is_restored(tmp_path, capsys, monkeypatch):
    """--resimulate-missing-curves finds a run's model by its settings hash: the runs of a store made
    before the program was keyed relative to the study were 'stored with engine settings this study
    no longer has', and kept no curve."""
    from bondcal.study.store import Store

    toml = _own_program_study(tmp_path)
    with monkeypatch.context() as m:
        _old_bondcal(m)
        _simulations(tmp_path, toml, capsys)
    with Store.open(toml.parent, readonly=True) as store:
        key = store.runs("screening")["run_key"][0]
        stored = store.result(key)
    (toml.parent / "curves" / f"{key}.npz").unlink()
    capsys.readouterr()
    assert main(["run", str(toml), "--until", "screening", "--no-progress", "--resimulate-missing-curves"]) == 0, \
        capsys.readouterr().err
    with Store.open(toml.parent, readonly=True) as store:
        assert store.result(key).force_top_N.tolist() == stored.force_top_N.tolist()


def _packing_study(tmp_path):
    """A command study whose [model] packing.file is a relative path to its own packing.csv; its
    program (outside the study) reports how many spheres the packing it was given has."""
    from bondcal.dem.packing import Packing, save_packing_csv

    prog = tmp_path / "spheres_dem.py"
    prog.write_text(POWER_LAW + "r = json.load(open(sys.argv[2]))\n"
                    "r['diagnostics'] = {'spheres': len(open(sys.argv[3]).read().split()) - 1}\n"
                    "json.dump(r, open(sys.argv[2], 'w'))\n")
    toml = _study(tmp_path, f'name = "command"\ncommand = {json.dumps([sys.executable, str(prog), "{params_json}", "{result_json}", "{packing_csv}"])}')
    toml.write_text(toml.read_text() + '\n[model]\n"packing.file" = "packing.csv"\n')
    save_packing_csv(Packing([[0, 0, 0], [0, 0, 2e-3]], [1e-3, 1e-3]), toml.parent / "packing.csv")
    return toml


def test_a_relative_packing_file_is_the_study_folders_whatever_the_current_folder(tmp_path, capsys, monkeypatch):
    """[model] "packing.file" = "packing.csv" was read from the folder bondcal started in: not found
    there, or another packing.csv there calibrated another granule, silently."""
    from bondcal.dem.packing import Packing, load_packing_csv, save_packing_csv
    from bondcal.study.store import Store

    toml = _packing_study(tmp_path)
    decoy = tmp_path / "elsewhere"
    decoy.mkdir()
    save_packing_csv(Packing([[0, 0, 0], [0, 0, 2e-3], [0, 0, 4e-3]], [1e-3] * 3), decoy / "packing.csv")
    monkeypatch.chdir(decoy)
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0, capsys.readouterr().err
    with Store.open(toml.parent, readonly=True) as store:
        spheres = {store.result(k, curves=False).diagnostics["spheres"] for k in store.runs("screening")["run_key"]}
    assert spheres == {load_packing_csv(toml.parent / "packing.csv").n}


def test_a_moved_study_with_a_relative_packing_file_simulates_nothing_again(tmp_path, capsys, monkeypatch):
    """The study's packing taken from its folder keeps the run keys of packing.file as written (and
    of a store made before, run from the study folder): moved, nothing is simulated again."""
    from bondcal.study.store import Store

    toml = _packing_study(tmp_path)
    monkeypatch.chdir(toml.parent)
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0, capsys.readouterr().err
    _unfinish(toml)
    moved = _move(toml, tmp_path / "moved")
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(moved), "--until", "screening", "--no-progress"]) == 0, capsys.readouterr().err
    with Store.open(moved.parent, readonly=True) as store:
        assert len(store.all_runs()) == len(store.runs("screening")) > 0  # the same runs: none made again


def test_a_study_moved_while_its_programs_run_is_one_line_and_not_made_again(tmp_path, capsys):
    """The study folder moved (mv) while the command engine ran, with work_root = "runs": the next
    run's folder was made with its parents, so the study folder was made again at its old place
    (runs/, then log.jsonl) and the store read as 'deleted or replaced ... the runs stored since are
    lost'. Now nothing is made there and the line says where the runs are."""
    toml = _study(tmp_path, f'name = "command"\ncommand = {json.dumps(["./dem.py", "{params_json}", "{result_json}"])}\n'
                            'work_root = "runs"')
    d, moved = toml.parent, tmp_path / "moved"
    prog = d / "dem.py"  # the first run moves the study folder, as another process would
    prog.write_text(f"#!{sys.executable}\nimport os, sys\nif os.path.isdir({str(d)!r}): os.rename({str(d)!r}, "
                    f"{str(moved)!r})\n" + POWER_LAW)
    prog.chmod(0o755)
    capsys.readouterr()
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "moved or deleted" in err[0] and "lost" not in err[0], err
    assert not d.exists()
    assert (moved / "store.sqlite").is_file()


def test_an_env_value_inside_the_study_folder_is_keyed_relative_to_it(tmp_path):
    """env = {DEM_DATA = "/home/me/study/data"}, edited to the new place after a move, keeps the runs'
    key as the program's path does; a value elsewhere, or not a path, is keyed as written."""
    study = tmp_path / "study"
    key = {"engine": "command", "command": ["dem", "{result_json}"], "label": "",
           "env": {"DATA": str(study / "data"), "OTHER": str(tmp_path / "data"), "N": "1"}}
    moved = {**key, "env": {**key["env"], "DATA": str(tmp_path / "moved" / "data")}}
    assert CommandEngine.study_key(key, study) == CommandEngine.study_key(moved, tmp_path / "moved")
    assert CommandEngine.study_key(key, study)["env"]["OTHER"] == key["env"]["OTHER"]
    assert CommandEngine.study_key(key, study)["env"]["N"] == "1"
    assert CommandEngine.study_key(key, study)["env"]["DATA"] != key["env"]["DATA"]


def test_a_missing_curve_shared_by_an_old_run_and_its_copy_is_restored_after_a_move(tmp_path, capsys, monkeypatch):
    """An old store run once by this bondcal (its runs copied under the relative key), then moved:
    the old row's settings hash is no longer the study's, but its copy's is, and they share the
    curve file: restored through the copy, the old row was still refused (exit 2)."""
    from bondcal.study.store import Store

    toml = _own_program_study(tmp_path)
    with monkeypatch.context() as m:
        _old_bondcal(m)
        _simulations(tmp_path, toml, capsys)
    _unfinish(toml)
    _simulations(tmp_path, toml, capsys)  # the copies
    moved = _move(toml, tmp_path / "moved")
    with Store.open(moved.parent, readonly=True) as store:
        key = store.runs("screening")["run_key"][0]
        stored = store.result(key)
    (moved.parent / stored_curve(moved.parent, key)).unlink()
    capsys.readouterr()
    assert main(["run", str(moved), "--until", "screening", "--no-progress", "--resimulate-missing-curves"]) == 0, \
        capsys.readouterr().err
    with Store.open(moved.parent, readonly=True) as store:
        assert store.result(key).force_top_N.tolist() == stored.force_top_N.tolist()
        assert store.missing_curves() == []


def stored_curve(study, key) -> str:
    """The curve file a run's row names (a copy names its old row's)."""
    import sqlite3

    with sqlite3.connect(f"file:{study / 'store.sqlite'}?mode=ro", uri=True) as conn:
        return conn.execute("SELECT curve FROM runs WHERE run_key=?", (key,)).fetchone()[0]


@pytest.mark.parametrize("name", ["run{1}", "a}b", "x{{y"])
def test_a_study_folder_with_braces_in_its_name_runs_its_own_program_and_moves(tmp_path, capsys, name):
    """A study folder named run{1}: its program's absolute path read as the unknown placeholder
    '{1}' (or a malformed one), and the study stopped before its first run."""
    from bondcal.study.store import Store

    toml = _study(tmp_path / name, 'name = "command"\ncommand = ["./dem.py", "{params_json}", "{result_json}"]')
    prog = toml.parent / "dem.py"
    prog.write_text(f"#!{sys.executable}\n" + POWER_LAW)
    prog.chmod(0o755)
    capsys.readouterr()
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0, capsys.readouterr().err
    _unfinish(toml)
    moved = _move(toml, tmp_path / f"moved-{name}")
    assert main(["run", str(moved), "--until", "screening", "--no-progress"]) == 0, capsys.readouterr().err
    with Store.open(moved.parent, readonly=True) as store:
        assert store.counts("screening") == {"ok": 12} and len(store.all_runs()) == 12  # none made again


def _old_bondcal(monkeypatch):
    """This bondcal as it was before the study folder's paths were keyed relative to it: the
    program's absolute path in the key, and no store meta 'first_folder'."""
    from bondcal.study.store import Store

    monkeypatch.delattr(CommandEngine, "study_key", raising=False)
    monkeypatch.delattr(CommandEngine, "rooted_key", raising=False)
    monkeypatch.setattr(Store, "_remember_folder", lambda self: None, raising=False)


def test_a_finished_old_store_run_once_then_moved_simulates_nothing_again(tmp_path, capsys, monkeypatch):
    """A study finished by the older bondcal, run once by this one where it is (every stage done:
    nothing is planned, so nothing was copied), then moved: a stage computed again (a changed
    setting, --from) simulated every run again. The store remembers the folder it was first
    opened in, and the runs keyed there are found after the move."""
    toml = _own_program_study(tmp_path)
    with monkeypatch.context() as m:
        _old_bondcal(m)
        n = _simulations(tmp_path, toml, capsys)
    assert n == _planned_runs(toml) > 0
    assert _simulations(tmp_path, toml, capsys) == 0  # every stage done: nothing planned
    moved = _move(toml, tmp_path / "moved")
    _unfinish(moved)
    assert _simulations(tmp_path, moved, capsys) == 0
    again = _move(moved, tmp_path / "again")  # and once more, from the copies made at the second place
    _unfinish(again)
    assert _simulations(tmp_path, again, capsys) == 0


@settings(max_examples=30, deadline=None)
@given(key=st.sampled_from(["travel_m", "force_top_N", "force_bottom_N"]), at=st.integers(0, 99),
       spelt=st.sampled_from(["text", "true", "false"]))
def test_a_curve_sample_written_as_text_or_a_boolean_fails_the_run_naming_the_key(tmp_path_factory, key, at, spelt):
    """A curve written as JSON strings ("0.1") or booleans was turned into numbers silently (a
    boolean force is a bug in the program), while the same values as responses were refused; now
    the run fails naming the key, as a response's would. The same curve in numbers is ok."""
    from bondcal.engines.command import read_result_json

    x = [i * 1e-5 for i in range(100)]
    f = [1e5 * xi if xi < 5e-4 else 1.0 for xi in x]
    good = {"travel_m": x, "force_top_N": f, "force_bottom_N": list(f)}
    path = tmp_path_factory.mktemp("res") / "result.json"
    path.write_text(json.dumps(good))
    assert read_result_json(path, POINTS[0], defaults()).status == "ok"
    bad = {k: list(v) for k, v in good.items()}
    bad[key][at] = {"text": str(bad[key][at]), "true": True, "false": False}[spelt]
    path.write_text(json.dumps(bad))
    r = read_result_json(path, POINTS[0], defaults())
    assert r.status == "failed" and f"'{key}' must be a list of numbers" in r.message, r.message
    assert repr(bad[key][at]) in r.message
