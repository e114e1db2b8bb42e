"""Sizing a run before anything is allocated: steps, record rows, spheres, memory, design runs."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.errors import ConfigError
from bondcal.core.parameters import resolve
from bondcal.dem import budget
from bondcal.dem import materials as mat
from bondcal.limits import check_count, limits

RADII = np.full(282, 0.25e-3)
HEIGHT = 3.98e-3


def _steps(model):
    return budget.run_size(model, RADII, HEIGHT, float(model["bond.radius"])).steps


def test_default_run_is_far_below_every_limit():
    model = resolve()
    size = budget.run_size(model, RADII, HEIGHT, 2e-4, 12, 1000)
    lim = limits()
    assert size.steps < lim.max_steps / 100 and size.record_rows < lim.max_record_rows / 100
    assert size.memory_bytes < lim.max_memory / 100
    assert budget.check_run(model, RADII, HEIGHT, 2e-4, 12, 1000) == ""


@pytest.mark.parametrize("key,value,advice", [
    ("bond.normal_stiffness_per_area", 1e30, "lower the bond stiffness"),
    # the stiffest material the config takes (1e12 Pa) on the lightest (1 kg/m^3): 1e30 Pa is refused
    # by its range before any budget
    ("particle.shear_modulus", 1e12, "lower particle.shear_modulus"),
    ("loading.platen_speed", 1e-300, "raise loading.platen_speed"),
    ("loading.platen_speed", 5e-324, "raise loading.platen_speed"),  # speed x dt underflows to 0
    ("loading.time_step_fraction", 1e-300, "raise loading.time_step_fraction"),
    ("loading.max_travel", 1e300, "lower loading.max_travel"),
])
def test_too_many_steps_names_the_key_its_value_and_the_limit(key, value, advice):
    model = resolve({key: value, **({"particle.density": 1.0} if key == "particle.shear_modulus" else {})})
    msg = budget.check_run(model, RADII, HEIGHT, 2e-4)
    assert msg.startswith(f"{key} = {value:g}") and "BONDCAL_MAX_STEPS" in msg and msg.endswith(advice)
    assert "\n" not in msg


@pytest.mark.parametrize("key,value", [
    ("bond.radius", 5e-324),  # RB^2 underflows to 0: the bond spring S pi RB^2 is 0
    ("bond.radius", 1e-200),
    ("bond.normal_stiffness_per_area", 5e-324),
])
def test_a_bond_spring_that_underflows_to_zero_does_not_limit_the_step(key, value):
    model = resolve({key: value, "bond.shear_stiffness_per_area": 5e-324} if key != "bond.radius" else {key: value})
    rb = float(model["bond.radius"])
    size = budget.run_size(model, RADII, HEIGHT, rb)  # was ZeroDivisionError
    ref = budget.run_size(resolve(), RADII, HEIGHT, 2e-4)
    assert math.isfinite(size.steps) and size.steps > 0
    assert size.steps <= ref.steps  # no bond stiffer than the default's: the step is no smaller
    assert budget.check_run(model, RADII, HEIGHT, rb) == ""
    ts = mat.time_step(model, RADII, rb)
    assert ts.limited_by == "rayleigh" and ts.bond_critical_s == math.inf


@pytest.mark.parametrize("every", [10**8, 10**12])
def test_a_huge_record_every_is_refused_by_the_step_limit(every):
    """The kernel checks its stop only on record steps and caps a run at its travel's steps plus
    2 x record_every: 1e12 ran for hours though the travel needs 1.8e5 steps."""
    model = resolve({"loading.record_every": every})
    assert budget.run_size(model, RADII, HEIGHT, 2e-4).steps >= 2 * every
    msg = budget.check_run(model, RADII, HEIGHT, 2e-4)
    assert msg.startswith(f"loading.record_every = {every}:") and "BONDCAL_MAX_STEPS" in msg
    assert msg.endswith("lower loading.record_every") and "\n" not in msg
    with pytest.raises(ConfigError, match=r"range \[1, 1e\+12\]"):
        resolve({"loading.record_every": 10**21})  # beyond int64 in the kernels' float vector


def test_record_rows_and_memory_limits(monkeypatch):
    model = resolve({"loading.record_every": 1, "loading.platen_speed": 1e-3})
    assert "raise loading.record_every" in budget.check_run(model, RADII, HEIGHT, 2e-4)
    monkeypatch.setenv("BONDCAL_MAX_MEMORY", "1e6")
    msg = budget.check_run(resolve(), RADII, HEIGHT, 2e-4, snapshots=400)
    assert "400 snapshots" in msg and "BONDCAL_MAX_MEMORY" in msg


@settings(max_examples=60, deadline=None)
@given(st.floats(1e3, 1e40), st.floats(1e-12, 10.0))
def test_a_run_is_refused_exactly_when_its_steps_exceed_the_limit(stiffness, speed):
    model = resolve({"bond.shear_stiffness_per_area": stiffness, "loading.platen_speed": speed})
    size = budget.run_size(model, RADII, HEIGHT, 2e-4)
    msg = budget.check_run(model, RADII, HEIGHT, 2e-4)
    if size.steps > limits().max_steps:
        assert "steps" in msg
    elif size.record_rows <= limits().max_record_rows:
        assert msg == ""


def test_limits_come_from_the_environment(monkeypatch):
    model = resolve()
    monkeypatch.setenv("BONDCAL_MAX_STEPS", "1000")
    assert "above the limit of 1e+03" in budget.check_run(model, RADII, HEIGHT, 2e-4)
    monkeypatch.setenv("BONDCAL_MAX_STEPS", "many")
    with pytest.raises(ConfigError, match="BONDCAL_MAX_STEPS must be a positive number. Got 'many'"):
        budget.check_run(model, RADII, HEIGHT, 2e-4)


@pytest.mark.parametrize("shape,axes,r,blamed", [
    ("sphere", (0.2, 0.2, 0.2), 0.25e-3, "granule.diameter"),
    ("sphere", (3.98e-3,) * 3, 1e-9, "packing.sphere_radius"),
    ("ellipsoid", (4.08e-3, 3.97e-3, 10.0), 0.25e-3, "granule.axis_z"),
])
def test_sphere_count_is_refused_before_the_packing(shape, axes, r, blamed):
    assert budget.sphere_count(axes, r, 0.1) > limits().max_spheres
    with pytest.raises(ConfigError, match=f"The '{blamed}' parameter of simulate") as e:
        budget.check_sphere_count(shape, axes, r, 0.1, "simulate")
    assert "BONDCAL_MAX_SPHERES" in str(e.value)


def test_sphere_count_bounds_the_generator():
    from bondcal.dem.packing import generate_packing

    p = generate_packing(sphere_radius=0.5e-3, seed=3)
    assert p.n <= budget.sphere_count((3.98e-3,) * 3, 0.5e-3, 0.1)


def test_count_limit_message():
    check_count(100_000, "runs", "x")
    with pytest.raises(ConfigError, match=r"^x: 100001 runs, above the limit of 100000 \(BONDCAL_MAX_RUNS\); y\.$"):
        check_count(100_001, "runs", "x", advice="y")
    with pytest.raises(ConfigError, match="inf runs"):
        check_count(math.inf, "runs", "x")


def test_a_point_over_the_limit_fails_alone_in_a_batch():
    from bondcal.dem.compression import run_batch

    points = [{"bond.normal_stiffness_per_area": 1e30}, {"bond.normal_stiffness_per_area": 8e9}]
    bad, good = run_batch(resolve(), points, workers=1)
    assert bad.status == "failed" and "lower the bond stiffness" in bad.message and "\n" not in bad.message
    assert good.status in ("ok", "no-crush")


def test_designs_refuse_too_many_runs_before_building_them():
    from bondcal.doe.designs import Factor, central_composite, full_factorial, latin_hypercube

    fs = [Factor(f"X{i}", 0, 1) for i in range(4)]
    with pytest.raises(ConfigError, match=r"1e\+08 runs of the full factorial \(100 x 100 x 100 x 100 levels\)"):
        full_factorial(fs, levels=100)
    with pytest.raises(ConfigError, match="latin_hypercube: 1e\\+09 runs"):
        latin_hypercube(fs, 10**9)
    with pytest.raises(ConfigError, match="central composite design of 40 factors"):
        central_composite([Factor(f"X{i}", 0, 1) for i in range(40)])
