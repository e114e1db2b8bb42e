"""Property tests of the study config's edge: any nesting depth and size of TOML, and any extreme
number in any numeric key, is either accepted with the value it says, or refused in one line
(ConfigError); never another exception. Validation only: nothing is simulated."""

from __future__ import annotations

import math
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bondcal.core.errors import BondcalError, ConfigError
from bondcal.core.io import MAX_NESTING, flatten, parse_toml, toml_depth
from bondcal.core.parameters import PARAMETERS
from bondcal.limits import limits
from bondcal.study import config as cfg

from study_helpers import TEMPLATE

BASE = TEMPLATE.format(levels=3, chunk=4, engine="", extra="")
RAW = tomllib.loads(BASE)

EXTREME = st.one_of(
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, -5e-324, 1.7976931348623157e308, math.inf, -math.inf,
                     math.nan, 1e-300, 2.0**53 + 1, 1e16, -1.0, 1.0, 0.5]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10**30, max_value=10**30),
    st.booleans(), st.text(max_size=4))

NUMERIC = [(s, k) for s, keys in cfg.SCHEMA.items() for k, key in keys.items()
           if key.kind in ("int", "float", "list[float]")]
MODEL_NUMERIC = [k for k, p in PARAMETERS.items() if p.kind != "str"]


def _one_line(exc: BaseException) -> None:
    assert isinstance(exc, ConfigError), repr(exc)
    assert "\n" not in str(exc) and str(exc).strip()


def _raw():
    import copy

    return copy.deepcopy(RAW)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(NUMERIC), EXTREME, st.integers(0, 2))
def test_any_number_in_any_schema_key_is_accepted_as_given_or_one_line(where, value, shape):
    section, key = where
    spec = cfg.SCHEMA[section][key]
    raw = _raw()
    if spec.kind == "list[float]":
        value = [value] * (shape + 1) if shape else [value, value]
    raw.setdefault(section, {})[key] = value
    try:
        c = cfg.validate(raw, "study.toml")
    except BondcalError as exc:
        _one_line(exc)
        return
    got = c[section][key]
    if (section, key) == ("inverse", "weights"):  # stored normalised: finite, summing to 1
        assert all(math.isfinite(w) and w >= 0 for w in got) and math.isclose(sum(got), 1.0)
    elif spec.kind == "list[float]":
        assert got == value and all(math.isfinite(v) for v in got)
    else:
        assert not isinstance(value, (bool, str))
        assert math.isfinite(got) and got == value
        assert (got >= spec.lo if spec.lo_closed else got > spec.lo)
        assert (got <= spec.hi if spec.hi_closed else got < spec.hi)
        if spec.kind == "int" and spec.limit:  # a count: never above its limit (it sizes an allocation)
            assert got <= getattr(limits(), spec.limit)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(MODEL_NUMERIC), EXTREME)
def test_any_number_in_any_model_key_is_accepted_as_given_or_one_line(key, value):
    raw = _raw()
    raw["model"] = {key: value}
    try:
        c = cfg.validate(raw, "study.toml")
    except BondcalError as exc:
        _one_line(exc)
        return
    assert not isinstance(value, (bool, str))
    assert math.isfinite(c.model[key]) and c.model[key] == value


def _nested(kind: str, depth: int, width: int) -> str:
    """A TOML fragment nested ``depth`` deep (arrays, inline tables, headers or dotted keys), ``width`` wide."""
    if kind == "array":
        return "x = " + "[" * depth + ", ".join(["1"] * width) + "]" * depth + "\n"
    if kind == "inline":
        return "x = " + "{a = " * depth + "1" + "}" * depth + "\n"
    if kind == "header":
        return "[" + ".".join(["t"] * max(depth, 1)) + "]\n" + "".join(f"k{i} = {i}\n" for i in range(width))
    return ".".join(["d"] * max(depth, 1)) + " = 1\n"


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["array", "inline", "header", "dotted"]), st.integers(0, 5000), st.integers(1, 50),
       st.sampled_from(["model", "junk", "factors"]))
def test_any_nesting_depth_and_size_is_parsed_or_one_line(tmp_path_factory, kind, depth, width, section):
    text = BASE + f"\n[{section}]\n" + _nested(kind, depth, width) if kind != "header" else \
        BASE + f"\n[{section}." + _nested(kind, depth, width)[1:]
    path = tmp_path_factory.mktemp("deep") / "study.toml"
    path.write_text(text)
    try:
        raw = parse_toml(text, path, "study config")
    except BondcalError as exc:
        _one_line(exc)
        assert depth + 2 > MAX_NESTING or "not valid TOML" in str(exc), str(exc)  # only a deep one is refused
        return
    assert toml_depth(text) <= MAX_NESTING
    try:
        cfg.load(path)
    except BondcalError as exc:
        _one_line(exc)  # an unknown key or section, a table where a value belongs: one line
    else:
        flat = flatten(raw.get("model", {}))
        assert all(k in PARAMETERS for k in flat)


@pytest.mark.parametrize("depth", [MAX_NESTING - 2, MAX_NESTING + 1, 10**5])
def test_the_depth_limit_is_the_only_refusal_of_depth(depth):
    text = "x = " + "[" * depth + "]" * depth + "\n"
    if depth + 1 <= MAX_NESTING:
        assert parse_toml(text, "f.toml", "config")["x"] is not None
    else:
        with pytest.raises(ConfigError, match="nested more than"):
            parse_toml(text, "f.toml", "config")


def _option_keys():
    from bondcal.surrogate.psobp import PSOBPRegressor

    return sorted(PSOBPRegressor().get_params())


#: The options that are counts: each sizes the swarm, the training or the network.
OPTION_COUNTS = {"pso_particles": "max_runs", "pso_iterations": "max_runs", "max_epochs": "max_runs",
                 "hidden": "max_hidden"}


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(_option_keys()), st.one_of(EXTREME, st.lists(EXTREME, max_size=3)))
def test_any_surrogate_option_is_refused_at_load_or_a_value_the_network_takes(key, value):
    """``[surrogate] options`` pass over the schema's keys into the network: a NaN coefficient was
    trained on, ``inertia = "x"`` and ``seed = -1`` were tracebacks of the surrogate stage,
    ``pso_particles = 1e9`` asked numpy for 276 GiB, ``pso_iterations = 1e12`` never ended."""
    raw = _raw()
    raw["surrogate"]["options"] = {key: value}
    try:
        c = cfg.validate(raw, "study.toml")
    except BondcalError as exc:
        _one_line(exc)
        assert "[surrogate] options" in str(exc)
        return
    got = c["surrogate"]["options"][key]
    assert got == value
    numbers = value if isinstance(value, list) else [value]
    assert all(math.isfinite(v) for v in numbers if isinstance(v, (int, float)) and not isinstance(v, bool))
    if key == "hidden" and got == "auto":
        return
    if key in OPTION_COUNTS or key in ("seed", "max_fail"):  # whole numbers, as the fit takes them
        assert type(got) is int and got >= 0
    if key in OPTION_COUNTS:
        assert got <= getattr(limits(), OPTION_COUNTS[key])
    if key == "seed":
        assert got < 2**32
    if key in ("inertia", "learning_rates", "split"):
        assert isinstance(got, list) and got and all(v >= 0 for v in got)


@pytest.mark.parametrize("option", ["pso_particles = 1000000000", "pso_iterations = 1000000000000", "c1 = nan",
                                    'inertia = "x"', "seed = -1", "learning_rates = []"])
def test_a_bad_surrogate_option_stops_the_run_before_anything_is_stored(tmp_path, capsys, option):
    from bondcal.cli import main

    from study_helpers import write_study

    toml = write_study(tmp_path / "s", extra=f"[surrogate.options]\n{option}\n")
    assert main(["run", str(toml), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    key = option.split(" = ")[0]
    assert len(err.splitlines()) == 1 and "[surrogate] options" in err, err
    assert f"'{key}'" in err or f"({key})" in err, err
    assert str(toml) in err and not (tmp_path / "s" / "store.sqlite").exists()
