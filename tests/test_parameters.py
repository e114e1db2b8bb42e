"""The parameter registry and the error template."""

import pytest

from bondcal.cli import main
from bondcal.core import parameters
from bondcal.core.errors import ConfigError


def test_defaults_are_the_paper_values():
    d = parameters.defaults()
    # Table 1 of Du et al. (2021)
    assert d["particle.poisson_ratio"] == 0.225
    assert d["particle.density"] == 2474.0
    assert d["particle.shear_modulus"] == 1.528e8
    assert d["platen.shear_modulus"] == 8.9e8
    assert d["granule.diameter"] == 3.98e-3
    # centre of the Plackett-Burman ranges (Table 2)
    assert d["bond.normal_stiffness_per_area"] == (6.4e9 + 9.6e9) / 2
    assert d["bond.radius"] == pytest.approx((0.16e-3 + 0.24e-3) / 2)


def test_every_default_passes_its_own_validation():
    for key, p in parameters.PARAMETERS.items():
        assert p.validate(p.default, "test") == p.default, key


@pytest.mark.parametrize(
    "key,value,fragment",
    [
        ("bond.radius", -0.2, "range (0, inf) m. Got -0.2"),
        ("particle.poisson_ratio", 0.5, "range (-1, 0.5)"),
        ("particle.restitution", 1.2, "range (0, 1]"),
        ("particle.density", "heavy", "Got 'heavy'"),
        ("loading.record_every", 2.5, "must be an int"),
        # absurd materials: they ran, and the unstable run's advice named the time step
        ("particle.density", 1e300, "range [1, 1e+08] kg/m^3. Got 1e+300"),
        ("platen.density", 0.001, "range [1, 1e+08] kg/m^3. Got 0.001"),
        ("particle.shear_modulus", 1e300, "range [1, 1e+12] Pa. Got 1e+300"),
        ("platen.shear_modulus", 1e-300, "range [1, 1e+12] Pa. Got 1e-300"),
    ],
)
def test_invalid_values_name_key_range_and_value(key, value, fragment):
    with pytest.raises(ConfigError) as e:
        parameters.resolve({key: value}, owner="study.toml [model]")
    msg = str(e.value)
    assert f"'{key}'" in msg and "study.toml [model]" in msg and fragment in msg
    assert "\n" not in msg


def test_unknown_key_suggests_nearest():
    with pytest.raises(ConfigError, match="Did you mean 'bond.radius'"):
        parameters.resolve({"bond.raduis": 1e-4})


def test_parse_set_option_types():
    assert parameters.parse_set_option("bond.radius=1.5e-4") == ("bond.radius", 1.5e-4)
    assert parameters.parse_set_option("packing.seed=3") == ("packing.seed", 3)
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parameters.parse_set_option("bond.radius")


@pytest.mark.parametrize("text,value", [("packing.ensemble=3.0", 3), ("loading.record_every=1e3", 1000),
                                        ("packing.seed=+7", 7), ("packing.seed=12345678901234567891", 12345678901234567891)])
def test_parse_set_option_reads_a_whole_number_for_an_int_key(text, value):
    key, got = parameters.parse_set_option(text)
    assert got == value and isinstance(got, int)  # the big seed exactly, not through a float
    if value < 2**53:  # the same whole float in a TOML file is read the same way
        assert parameters.resolve({key: float(value)})[key] == got


@pytest.mark.parametrize("text,why", [("packing.ensemble=2.5", "Got 2.5 instead."),
                                      ("loading.record_every=1e12x", "(text;"),
                                      ("packing.ensemble=1e3", "Got 1000.0 instead.")])
def test_parse_set_option_refuses_what_the_key_cannot_take(text, why):
    with pytest.raises(ConfigError) as err:
        parameters.parse_set_option(text)
    assert why in str(err.value) and "] -" not in str(err.value)  # no "-" unit on a count


def test_cli_without_command_prints_help(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_display_vocabulary_is_one_table():
    from bondcal.core.units import DISPLAY_UNITS, si_factor

    symbols = [p.symbol for p in parameters.PARAMETERS.values() if p.symbol]
    assert len(symbols) == len(set(symbols))
    assert {parameters.PARAMETERS[k].symbol for k in parameters.PAPER_FACTORS.values()} == set(parameters.PAPER_FACTORS)
    for key, p in parameters.PARAMETERS.items():
        # the display unit is a spelling of the SI unit, and display_scale undoes its factor
        assert p.display_scale * si_factor(p.display_unit, p.unit, key) == pytest.approx(1.0)
        assert p.display_unit == DISPLAY_UNITS.get(key, p.unit)
        assert p.label.startswith(p.symbol) if p.symbol else p.label == key
