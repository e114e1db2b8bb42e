"""The shared format helpers: JSON values, delimiters, TOML tables."""

import json
import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from bondcal.core.io import DELIMITERS, flatten, json_default, jsonable, sniff_delimiter

_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                     st.text(max_size=5))
_values = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                         st.dictionaries(st.text(max_size=3), inner, max_size=3)),
                       max_leaves=10)


@given(_values)
def test_jsonable_is_strict_json_and_keeps_finite_values(v):
    text = json.dumps(jsonable(v), allow_nan=False)  # raises on NaN/inf

    def same(a, b):
        if isinstance(a, float) and not math.isfinite(a):
            return b is None
        if isinstance(a, dict):
            return set(a) == set(b) and all(same(a[k], b[k]) for k in a)
        if isinstance(a, list):
            return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
        return a == b

    assert same(v, json.loads(text))


def test_jsonable_turns_numpy_into_python():
    out = jsonable({"a": np.float64(1.5), "b": np.int32(3), "c": np.bool_(True), "d": np.array([1.0, np.nan]),
                    "e": (np.float32(np.inf),), 7: "x"})
    assert out == {"a": 1.5, "b": 3, "c": True, "d": [1.0, None], "e": [None], "7": "x"}
    assert [type(out[k]) for k in "abc"] == [float, int, bool]


def test_json_default_keeps_nan_for_canonical_forms():
    text = json.dumps({"x": np.float64("nan"), "y": np.arange(2), "z": object}, default=json_default)
    back = json.loads(text)
    assert math.isnan(back["x"]) and back["y"] == [0, 1] and isinstance(back["z"], str)


@given(st.sampled_from(DELIMITERS), st.integers(2, 4), st.data())
def test_sniff_finds_the_delimiter_of_a_table(d, width, data):
    rows = data.draw(st.lists(st.lists(st.floats(-1e3, 1e3), min_size=width, max_size=width), min_size=1, max_size=6))
    # decimal commas wherever the delimiter is not the comma
    lines = [d.join(f"{v:g}".replace(".", ",") if d != "," else f"{v:g}" for v in r) for r in rows]
    assert sniff_delimiter(lines) == d


def test_sniff_whitespace_and_ragged_rows():
    assert sniff_delimiter(["1.0  2.0", "3 4"]) is None
    assert sniff_delimiter(["", "  "]) is None
    # a decimal comma never hides the semicolon; ragged rows still have their delimiter
    assert sniff_delimiter(["0,1;2,5", "0,2;3,5"]) == ";"
    assert sniff_delimiter(["a;b;c", "1;2", "3;4;5;6"]) == ";"


def test_flatten_nested_and_dotted_keys_alike():
    assert flatten({"bond": {"radius": 2e-4, "x": {"y": 1}}, "loading.platen_speed": 0.1}) == {
        "bond.radius": 2e-4, "bond.x.y": 1, "loading.platen_speed": 0.1}


# ------------------------------------------------------------------ the one reader, TOML depth
def test_only_regular_files_are_read_and_never_past_the_cap(tmp_path):
    import os

    import pytest

    from bondcal.core.errors import InputFileError
    from bondcal.core.io import read_regular_file

    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)  # opened without blocking: refused at once, never read
    for path, what in [(fifo, "named pipe"), ("/dev/zero", "character device"), (tmp_path, "folder")]:
        with pytest.raises(InputFileError, match=what):
            read_regular_file(path, 1024, "config")
    sparse = tmp_path / "big.csv"
    with sparse.open("wb") as fh:
        fh.truncate(10 * 2**20)
    with pytest.raises(InputFileError, match=r"big.csv: 10 MiB, larger than the limit of 1 MiB .*BONDCAL_X"):
        read_regular_file(sparse, 2**20, "data file", limit="BONDCAL_X")
    (tmp_path / "ok.txt").write_bytes(b"abc")
    assert read_regular_file(tmp_path / "ok.txt", 3, "x") == b"abc"
    with pytest.raises(FileNotFoundError):
        read_regular_file(tmp_path / "nope", 3, "x")


def test_a_key_written_twice_is_refused_and_flatten_walks_any_depth():
    import pytest

    from bondcal.core.errors import ConfigError

    with pytest.raises(ConfigError, match="'bond.lifecycle' is written twice"):
        flatten({"bond.lifecycle": "contact", "bond": {"lifecycle": "formation"}}, where="f.toml [model]")
    deep: dict = {}
    node = deep
    for _ in range(30):
        node["a"] = {}
        node = node["a"]
    node["b"] = 1
    assert flatten(deep) == {".".join(["a"] * 30) + ".b": 1}


@given(st.integers(1, 60), st.sampled_from(["[", "{", "."]))
def test_the_depth_scan_bounds_what_tomllib_builds(n, kind):
    import tomllib

    from bondcal.core.io import nesting_depth, toml_depth

    text = {"[": "x = " + "[" * n + "]" * n, "{": "x = " + "{a = " * n + "1" + "}" * n,
            ".": ".".join(["k"] * (n + 1)) + " = 1.5"}[kind]
    raw = tomllib.loads(text)
    assert toml_depth(text) + 1 >= nesting_depth(raw)  # the scan never underestimates
    assert toml_depth(text + ' # [[[[ {{{{ a.b.c\ns = "[[[[.]]]]"\n') == toml_depth(text)
