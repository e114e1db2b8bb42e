"""One model, one meaning: an engine honours every model key a study gives, or refuses it in one line."""

import json

import pytest

from bondcal.cli import main
from bondcal.core.errors import ConfigError
from bondcal.core.parameters import PARAMETERS, defaults
from bondcal.engines import ENGINES, engine_class
from bondcal.engines.base import check_model_keys, given_keys, refused_keys

from study_helpers import write_study

#: Keys each of bondcal's engines refuses (docs/engines.md, "Model keys").
REFUSED = {
    "builtin": {"platen.density"},
    "analytic": set(PARAMETERS) - {"bond.normal_stiffness_per_area", "bond.shear_stiffness_per_area",
                                   "bond.critical_normal_stress", "bond.critical_shear_stress", "bond.radius",
                                   "granule.diameter", "particle.shear_modulus", "loading.max_travel"},
    "yade": {"packing.break_beyond_contact_radius", "packing.ensemble", "particle.restitution",
             "particle.rolling_friction", "platen.rolling_friction", "bond.lifecycle", "bond.apply_torques",
             "bond.rotate_stored", "bond.breakage", "granule.force_scale"},
    "command": {"granule.force_scale", "packing.ensemble"},
    "external": set(),
}


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_every_engine_declares_the_keys_it_honours(name):
    cls = engine_class(name)
    assert cls.MODEL_KEYS <= set(PARAMETERS)
    assert set(PARAMETERS) - cls.MODEL_KEYS == REFUSED[name]


def test_every_registered_engine_of_bondcal_declares_them():
    assert set(REFUSED) <= set(ENGINES)


def test_a_key_at_its_default_is_not_given_and_a_factor_always_is():
    model = defaults()
    assert given_keys(model) == {}
    assert given_keys({**model, "granule.force_scale": 21.0}) == {"granule.force_scale": "= 21"}
    assert given_keys(model, {"loading.platen_speed": (0.01, 0.1)}) == {
        "loading.platen_speed": "as a factor (0.01 to 0.1 m/s)"}
    assert given_keys({"bond.lifecycle": "contact"}) == {"bond.lifecycle": "= 'contact'"}


def test_an_engine_without_the_declaration_honours_every_key():
    class Plain:
        name = "plain"

    assert refused_keys(Plain, {"granule.force_scale": 21.0}, ["platen.density"]) == {}
    check_model_keys("plain", Plain, {"granule.force_scale": 21.0})


@pytest.mark.parametrize("name", ["analytic", "yade", "command"])
def test_force_scale_is_refused_by_every_engine_but_the_builtin_one(name):
    with pytest.raises(ConfigError) as err:
        check_model_keys(name, engine_class(name), {**defaults(), "granule.force_scale": 21.0}, where="s.toml")
    msg = str(err.value)
    assert "\n" not in msg and "granule.force_scale = 21" in msg and f"'{name}' engine" in msg and "s.toml" in msg
    for honours in ("builtin", "external"):  # external: the person running the model applies it
        check_model_keys(honours, engine_class(honours), {**defaults(), "granule.force_scale": 21.0})


def test_run_refuses_an_ignored_key_in_one_line_with_exit_2(tmp_path, capsys):
    p = write_study(tmp_path / "s", extra='[model]\n"granule.force_scale" = 21.0\n')
    capsys.readouterr()
    assert main(["run", str(p), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(p) in err and "granule.force_scale = 21" in err and "'analytic'" in err
    assert not (tmp_path / "s/store.sqlite").exists()  # refused before anything ran


def test_a_key_at_its_default_value_is_accepted(tmp_path):
    from bondcal.study.config import load

    p = write_study(tmp_path / "s", extra='[model]\n"granule.force_scale" = 1.0\n"particle.shear_modulus" = 2e8\n')
    assert load(p).model["particle.shear_modulus"] == 2e8


def test_a_factor_the_engine_ignores_is_refused(tmp_path):
    from bondcal.study.config import load

    p = write_study(tmp_path / "s", extra='[factors."loading.platen_speed"]\nlow = 0.01\nhigh = 0.1\n')
    with pytest.raises(ConfigError, match=r"loading\.platen_speed as a factor \(0\.01 to 0\.1 m/s\).*'analytic'"):
        load(p)


def test_simulate_refuses_a_key_the_builtin_engine_ignores(capsys):
    assert main(["simulate", "--set", "platen.density=2000"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "platen.density = 2000" in err and "'builtin'" in err


# ------------------------------------------------------------- the declarations are honest -------
def _numeric_change(key):
    par = PARAMETERS[key]
    if par.kind == "str":
        return next(c for c in par.choices if c != par.default) if par.choices else None
    if par.kind == "int":
        return par.default + 1 if par.hi is None or par.default + 1 <= par.hi else par.default - 1
    return par.default * 0.9


@pytest.mark.parametrize("key", sorted(PARAMETERS))
def test_the_analytic_engine_reads_exactly_its_keys(key):
    from bondcal.engines.analytic import AnalyticEngine

    eng = AnalyticEngine(failure_rate=0.0)
    value = _numeric_change(key)
    if value is None:
        pytest.skip("a free string key")
    base = defaults()
    changed = {**base, key: value}
    same = eng.evaluate(base, [{}])[0]
    other = eng.evaluate(changed, [{}])[0]
    differs = (same.crushing_displacement_m, same.crushing_load_N, same.status) != (
        other.crushing_displacement_m, other.crushing_load_N, other.status)
    if key == "loading.max_travel":  # decides no-crush only
        changed = {**base, key: 0.1e-3}
        differs = eng.evaluate(changed, [{}])[0].status != same.status
    assert differs == (key in AnalyticEngine.MODEL_KEYS)


@pytest.mark.parametrize("key", sorted(REFUSED["yade"]))
def test_what_yade_refuses_never_reaches_its_input(key):
    """The Yade input of a run does not change with a key the engine refuses (so it is ignored)."""
    from bondcal.dem.packing import Packing
    from bondcal.engines.yade import yade_input

    packing = Packing([[0, 0, 0], [0, 0, 5e-4]], [2.5e-4] * 2)
    base = defaults()
    value = _numeric_change(key)
    assert json.dumps(yade_input(base, packing)) == json.dumps(yade_input({**base, key: value}, packing))
