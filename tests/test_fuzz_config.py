"""A fuzzer of the study config and of the command line.

The config half takes the study.toml of each ``bondcal init`` profile and changes ONE key of it:
every key the template writes, every key of the schema it leaves out and every model parameter,
to a value of the wrong type, an extreme number, an empty or very long value, text with NUL,
control or odd unicode characters, a deep table, or it deletes the key, misspells it or moves it
to the top level. Each mutant is loaded as ``bondcal run`` loads it (:func:`bondcal.study.config.load`,
then the curve patterns globbed as the targets stage globs them), and is either refused with one
:class:`ConfigError` line that names the file and the key, or accepted with the value used as
written (no silent clamp or default). A few mutants also go through ``bondcal run --until targets``.

The command-line half gives every option of the cheap commands (no simulation) an odd value: an
empty string, ``-``, a folder, ``/dev/null``, a FIFO, a path through a file, a 5,000-character
path, negative, zero, huge and non-finite numbers. Each ends in exit status 0, or 2 with one line;
never a traceback or a hang (a SIGALRM timeout). Run longer with ``--hypothesis-seed`` and a larger
``FUZZ_EXAMPLES`` to hunt; the suite's examples are few and derandomised by ``make test``'s profile.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import shutil
import signal
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.core.errors import ConfigError
from bondcal.core.parameters import PARAMETERS
from bondcal.study.config import SCHEMA, load
from bondcal.study.template import PROFILE_HELP, write_study

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "120"))
ALARM_S = 60  # a hang fails here, not at the suite's timeout

# ------------------------------------------------------------------------------ TOML writing


def _string(text: str) -> str:
    """``text`` as a TOML basic string (what TOML must escape, escaped)."""
    return '"' + "".join(f"\\u{ord(c):04x}" if ord(c) < 0x20 or c in '"\\\x7f' else c for c in text) + '"'


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{_string(k)} = {_value(x)}" for k, x in v.items()) + "}"


def dumps(doc: dict) -> str:
    """A parsed TOML document written back (top-level values first, each table as one header)."""
    lines = [f"{_string(k)} = {_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += [f"[{_string(k)}]"] + [f"{_string(kk)} = {_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def test_the_writer_gives_back_what_it_was_given():
    doc = {"a": 1, "t": {"x": [1.5, -0.0, math.inf], "s": "a\x00\x1b\u202e\"\\", "d": {"e": {"f": [[True]]}}},
           "u": {"k.dot": 2**70}}
    assert tomllib.loads(dumps(doc)) == doc


# ------------------------------------------------------------------------------ the mutants

ODD = [("text", "text"), ("list", [1, 2]), ("table", {"a": 1}), ("true", True), ("three", 3), ("3.5", 3.5),
       ("zero", 0), ("-0.0", -0.0), ("1e-300", 1e-300), ("1e308", 1e308), ("inf", math.inf), ("-inf", -math.inf),
       ("nan", math.nan), ("2**70", 2**70), ("-1", -1), ("empty", ""), ("[]", []), ("{}", {}),
       ("long", "x" * 5000), ("nul", "a\x00b"), ("control", "\x1b[31mred\r\n"), ("unicode", "é\u202eñ/../x"),
       ("[text]", ["a"]), ("[nan]", [math.nan, 1.0]), ("deep", {"a": {"b": {"c": [[[1]]]}}})]
KEY_MUTATIONS = ("delete", "misspell", "top level")


@pytest.fixture(scope="module")
def templates(tmp_path_factory):
    """Each profile's study folder (study.toml and its example curves) and its parsed config."""
    root = tmp_path_factory.mktemp("templates")
    return {p: (root / p, tomllib.loads(write_study(root / p, p).read_text())) for p in PROFILE_HELP}


def _paths(doc: dict, prefix: tuple = ()):
    """Every key path of ``doc`` (tables included; arrays of tables by index)."""
    for k, v in doc.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for i, x in enumerate(v):
                yield from _paths(x, prefix + (k, i))


def _all_paths(doc: dict) -> list[tuple]:
    """The template's keys, the schema's keys it leaves out, and every model parameter."""
    out = list(_paths(doc))
    out += [(s, k) for s, keys in SCHEMA.items() for k in keys if k not in doc.get(s, {})]
    out += [("model", k) for k in PARAMETERS if k not in doc.get("model", {})]
    return out + [("advise", "step"), ("advise", "candidate")]


def _parent(doc, path):
    d = doc
    for k in path[:-1]:
        d = d.setdefault(k, {}) if isinstance(d, dict) else d[k]
    return d


def mutate(doc: dict, path: tuple, how: str, value) -> tuple[dict, str]:
    """``doc`` with ``path`` changed ``how`` (a value's name of ODD, or a KEY_MUTATIONS); and the
    name the error must give (the key as written)."""
    doc = copy.deepcopy(doc)
    parent, key = _parent(doc, path), path[-1]
    assume(how == "value" or (isinstance(key, str) and key in parent))  # a key the template leaves out: values only
    if how == "delete":
        del parent[key]
        return doc, ""
    if how == "misspell":
        typo = key[:-2] + key[-1] + key[-2] if len(key) > 2 and key[-1] != key[-2] else key + "x"
        parent[typo] = parent.pop(key)
        return doc, typo
    if how == "top level":
        assume(len(path) > 1)
        doc[key] = parent.pop(key)
        return doc, key
    parent[key] = copy.deepcopy(value)
    return doc, key if isinstance(key, str) else str(path[-2])


# ------------------------------------------------------------------------------ the checks


def _expected(path: tuple, value):
    """What the config must hold for ``value`` written at ``path`` when it is accepted, or
    ``NotImplemented`` where the key is read by a component with its own check (reader, series,
    engine options, advise)."""
    section, key = path[0], path[1] if len(path) > 1 else None
    if len(path) == 2 and section in SCHEMA and key in SCHEMA[section]:
        kind = SCHEMA[section][key].kind
        if kind == "list[str]" and isinstance(value, str):
            return [value]
        if kind in ("table", "range-table", "point-table", "step-table") or (section, key) == ("inverse", "weights"):
            return NotImplemented  # normalised (weights) or flattened: checked by their own tests
        return float(value) if kind == "float" and type(value) is int else value
    return NotImplemented


def _used_as_written(config, path: tuple, value) -> None:
    if path[0] == "model" and len(path) == 2 and path[1] in PARAMETERS and not isinstance(value, dict):
        got, kind = config.keyed_model[path[1]], PARAMETERS[path[1]].kind
        want = float(value) if kind == "float" and type(value) is int else value  # a float key holds a float
        assert got == want and isinstance(got, bool) == isinstance(value, bool), (path, got)  # 3.0 is 3 for a count
        return
    if path[0] == "factors" and len(path) == 3 and path[2] in ("low", "high"):
        assert config.factors[path[1]][("low", "high").index(path[2])] == value, (path, config.factors[path[1]])
        return
    want = _expected(path, value)
    if want is not NotImplemented:
        got = config[path[0]][path[1]]
        assert got == want and not (isinstance(want, float) and math.isnan(want)), (path, got, want)


def _one_line(text: str, *names: str) -> None:
    """One line naming each of ``names`` (a key with its unit suffix may be named in words:
    ``crushing_displacement_m`` as "crushing displacement")."""
    assert text.strip() and "\n" not in text and "Traceback" not in text, text
    for n in names:
        assert n in text or n.rsplit("_", 1)[0].replace("_", " ") in text, (n, text)


def _load_like_a_run(folder: Path, doc: dict):
    """``bondcal run``'s first steps: the config loaded, then the curve patterns globbed."""
    toml = folder / "study.toml"
    toml.write_text(dumps(doc))
    config = load(toml)
    if not config.series and config.target_values() is None:
        config.curve_paths()
    return config


def _alarm(*_):
    raise TimeoutError("hung")


@contextlib.contextmanager
def _time_limit(seconds: int = ALARM_S):
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


MUTATION = st.one_of(st.sampled_from(ODD), st.sampled_from([(k, None) for k in KEY_MUTATIONS]),
                     st.tuples(st.just("float"), st.floats(allow_nan=True, allow_infinity=True)),
                     st.tuples(st.just("integer"), st.integers(-2**70, 2**70)),
                     st.tuples(st.just("string"), st.text(max_size=12)))


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                       HealthCheck.too_slow])
@given(st.sampled_from(sorted(PROFILE_HELP)), st.data(), MUTATION)
def test_one_mutated_key_is_refused_in_one_line_or_used_as_written(templates, tmp_path_factory, profile, data,
                                                                  mutation):
    folder, doc = templates[profile]
    path = data.draw(st.sampled_from(_all_paths(doc)), label="path")
    how, value = mutation
    mutant, name = mutate(doc, path, how if how in KEY_MUTATIONS else "value", value)
    work = tmp_path_factory.mktemp("mutant")
    (work / "tests").symlink_to(folder / "tests")  # the profile's curves, read only
    with _time_limit(), contextlib.chdir(work):
        try:
            config = _load_like_a_run(work, mutant)
        except ConfigError as exc:
            _one_line(str(exc), str(work / "study.toml") if "curve" not in str(exc) else "", name)
            return
        except (OSError, ValueError) as exc:  # a curve file's own error names that file
            raise AssertionError(f"{path} {how} {value!r}: {exc!r}") from exc
    if how not in KEY_MUTATIONS:
        _used_as_written(config, path, value)


@settings(max_examples=max(EXAMPLES // 8, 5), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.data(), st.sampled_from(ODD))
def test_a_mutated_quick_study_runs_its_targets_or_stops_in_one_line(templates, tmp_path_factory, capsys, data, odd):
    """The same through the command line, up to the targets stage (the curves read): status 0 or 2."""
    folder, doc = templates["quick"]
    path = data.draw(st.sampled_from([p for p in _paths(doc) if p[0] in ("target", "study", "model", "factors")]))
    mutant, _ = mutate(doc, path, "value", odd[1])
    work = tmp_path_factory.mktemp("run")
    shutil.copytree(folder / "tests", work / "tests")
    (work / "study.toml").write_text(dumps(mutant))
    with _time_limit(), contextlib.chdir(work):
        rc = main(["run", str(work / "study.toml"), "--until", "targets", "--no-progress"])
    err = capsys.readouterr().err
    assert rc in (0, 2), err
    if rc == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and "error" in lines[0], err


# ------------------------------------------------------------------------------ the command line

CURVE = "Displacement (mm),Force (N)\n" + "".join(f"{x / 100:.3f},{(x if x < 45 else 10) * 1.3:.3f}\n"
                                                 for x in range(80))
RESULTS = "run,X1,X2,X3,Y1,Y2\n" + "".join(
    f"{i + 1},{a},{b},{c},{0.4 + 0.01 * i},{50 + i}\n"
    for i, (a, b, c) in enumerate([(1, 1, -1), (-1, 1, 1), (1, -1, 1), (-1, -1, -1), (1, 1, 1), (-1, 1, -1),
                                    (1, -1, -1), (-1, -1, 1), (1, 1, 1), (-1, -1, -1), (1, -1, 1), (-1, 1, -1)]))

F3 = ["--factor", "X1=1:2", "--factor", "X2=3:4", "--factor", "X3=5:6"]
#: The cheap commands (nothing simulated) with arguments that work; ``{d}`` is the case's folder.
COMMANDS = [
    ("init", ["{d}/new"]),
    ("run", ["{d}/study/study.toml", "--until", "targets", "--no-progress"]),
    ("status", ["{d}/study"]), ("export", ["{d}/study", "--out", "{d}/export"]), ("report", ["{d}/study"]),
    ("target", ["{d}/c.csv"]), ("sensitivity", ["{d}/study"]),
    *[("design", [kind, *extra, *F3]) for kind, extra in (("pb", []), ("factorial", []), ("lhs", ["--runs", "8"]),
                                                           ("sobol", ["--runs", "8"]), ("ccd", []), ("bbd", []))],
    ("anova", ["{d}/r.csv", "--factors", "X1,X2,X3", "--responses", "Y1,Y2"]),
    ("ascent", ["{d}/r.csv", "--factors", "X1,X2,X3", "--responses", "Y1,Y2", "--target", "Y1=0.45",
                "--target", "Y2=58"]),
    ("train", ["{d}/r.csv", "--factors", "X1,X2,X3", "--responses", "Y1", "--model", "rsm", "--out", "{d}/m.json"]),
    ("invert", ["{d}/study/model.json", "--target", "Y1=0.5"]),
    ("export-design", ["{d}/study", "--stage", "screening"]),
]


def _options(command: str) -> list[str]:
    """The options of ``command`` that take a value, read from its parser."""
    import argparse

    from bondcal.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return [a.option_strings[-1] for a in sub.choices[command]._actions
            if a.option_strings and a.nargs != 0 and not isinstance(a, argparse._HelpAction)]


@pytest.fixture(scope="module")
def analytic_study(tmp_path_factory):
    from study_helpers import write_study as analytic

    root = tmp_path_factory.mktemp("cli-study")
    toml = analytic(root / "study")
    (root / "r.csv").write_text(RESULTS)
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0
        assert main(["train", str(root / "r.csv"), "--factors", "X1,X2,X3", "--responses", "Y1", "--model", "rsm",
                     "--out", str(root / "study" / "model.json")]) == 0  # invert's model (copied with the study)
    return root / "study"


ODD_ARGS = ["", "-", "{d}", "/dev/null", "{d}/fifo", "{d}/c.csv/x", "x" * 5000, "-1", "0", "1e400", "nan",
            "inf", "99999999999999999999", "a\tb", "é\u202e", "=", "X1="]


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                       HealthCheck.too_slow])
@given(st.sampled_from(COMMANDS), st.data(), st.sampled_from(ODD_ARGS))
def test_any_option_with_an_odd_value_is_status_0_or_one_line(analytic_study, tmp_path_factory, capsys,
                                                               command_args, data, odd):
    command, base = command_args
    option = data.draw(st.sampled_from([None, *_options(command)]), label="option")  # None: the first argument
    d = tmp_path_factory.mktemp("cli")
    shutil.copytree(analytic_study, d / "study")
    (d / "c.csv").write_text(CURVE)
    (d / "r.csv").write_text(RESULTS)
    os.mkfifo(d / "fifo")
    args = [a.format(d=d) for a in base]
    value = odd.format(d=d)
    args = [value, *args[1:]] if option is None else [*args, option, value]
    with _time_limit(), contextlib.chdir(d):  # a relative odd value ("-", "0") is a folder or file made here
        try:
            rc = main([command, *args])
        except SystemExit as exc:  # argparse's one line
            rc = exc.code
    err = capsys.readouterr().err
    assert rc in (0, 2), f"{command} {option} {value[:40]!r}: exit {rc}\n{err[-2000:]}"
    if rc == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and "error" in lines[0], err[-2000:]
