"""The validated model: built once, read-only, the same dict every layer saw before."""

import copy
import json
import pickle

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bondcal.core.errors import ConfigError
from bondcal.core.model import Model, as_model
from bondcal.core.parameters import resolve

_points = st.fixed_dictionaries({}, optional={
    "bond.radius": st.floats(1e-5, 1e-3),
    "bond.critical_shear_stress": st.floats(1e3, 1e9),
    "packing.seed": st.integers(0, 1000),
    "granule.shape": st.sampled_from(["sphere", "ellipsoid"]),
})


@given(_points, _points)
def test_model_and_point_are_what_resolve_gives(overrides, point):
    m = Model(overrides, "test")
    assert m == resolve(overrides, "test")
    assert m.with_point(point) == resolve({**overrides, **point}, "test")
    assert as_model(m) is m and as_model(dict(m)) == m


def test_model_is_read_only_and_round_trips():
    m = Model({"bond.radius": 1.5e-4})
    for mutate in (lambda: m.__setitem__("bond.radius", 1.0), lambda: m.update({}), lambda: m.pop("bond.radius"),
                   lambda: m.clear(), lambda: m.setdefault("x", 1), lambda: m.__delitem__("bond.radius")):
        with pytest.raises(TypeError, match="read-only"):
            mutate()
    for back in (pickle.loads(pickle.dumps(m)), copy.deepcopy(m), copy.copy(m)):
        assert back == m
    assert type(pickle.loads(pickle.dumps(m))) is Model
    assert json.dumps(m, sort_keys=True) == json.dumps(dict(m), sort_keys=True)
    assert m.overrides() == {"bond.radius": 1.5e-4}


def test_bad_values_are_refused_once_at_the_edge():
    with pytest.raises(ConfigError, match="Unknown key 'bond.raduis' in --set. Did you mean 'bond.radius'"):
        Model({"bond.raduis": 1e-4}, "--set")
    with pytest.raises(ConfigError, match="'bond.radius' parameter of the design point"):
        Model().with_point({"bond.radius": -1.0})


def test_trusted_keys_of_a_point_are_taken_as_they_are():
    # run_batch sets an ensemble member's seed and size from values it validated already
    m = Model()
    member = m.with_point({"packing.seed": 7, "packing.ensemble": 1, "bond.radius": 1.5e-4},
                          trusted=frozenset(("packing.seed", "packing.ensemble")))
    assert member == m.with_point({"packing.seed": 7, "packing.ensemble": 1, "bond.radius": 1.5e-4})
    with pytest.raises(ConfigError, match="'bond.radius' parameter of the design point"):
        m.with_point({"packing.seed": 7, "bond.radius": -1.0}, trusted=frozenset(("packing.seed",)))
