"""The compression test and batches of the built-in engine on a small granule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bondcal.core.crushing import detect_crushing
from bondcal.dem.compression import run_batch, run_compression
from bondcal.dem.packing import Packing, generate_packing
from bondcal.engines import Engine, get_engine

#: A small granule (2.4 mm) crushed fast: enough for determinism and status checks.
FAST = {"granule.diameter": 2.4e-3, "loading.platen_speed": 0.2, "loading.record_every": 20}


@pytest.fixture(scope="module")
def small():
    return generate_packing(diameter=2.4e-3, seed=7)


def _same(a, b):
    assert a.status == b.status
    for k in ("crushing_displacement_m", "crushing_load_N"):
        x, y = getattr(a, k), getattr(b, k)
        assert (math.isnan(x) and math.isnan(y)) or x == y
    assert np.array_equal(a.force_top_N, b.force_top_N)
    assert np.array_equal(a.travel_m, b.travel_m)
    assert a.diagnostics["n_bonds_broken"] == b.diagnostics["n_bonds_broken"]


def test_batch_equals_single_bit_for_bit_for_any_worker_count(small):
    points = [{"bond.radius": rb, "particle.density": rho}
              for rb, rho in [(0.16e-3, 2474.0), (0.2e-3, 2000.0), (0.24e-3, 2474.0), (0.2e-3, 3000.0)]]
    batch2 = run_batch(FAST, points, packing=small, workers=2)
    batch1 = run_batch(FAST, points[::-1], packing=small, workers=1)[::-1]
    for p, a, b in zip(points, batch2, batch1, strict=True):
        single = run_batch(FAST, [p], packing=small, workers=1)[0]
        _same(a, b)
        _same(a, single)
    assert len({r.crushing_load_N for r in batch2}) == len(points)


def test_a_batch_whose_records_exceed_the_memory_limit_runs_in_parts(small, monkeypatch):
    """Every point of a batch gets a record buffer as long as the longest; a chunk of points
    near the one-run limit must not multiply it (the batch is split, the numbers unchanged)."""
    from bondcal.core.parameters import resolve
    from bondcal.dem import budget
    from bondcal.dem import materials as mat
    from bondcal.dem.compression import _record_capacity, granule_for, memory_batches

    every_step = {**FAST, "loading.record_every": 1}  # the records dominate the memory of a run
    points = [{"bond.radius": rb} for rb in (0.16e-3, 0.2e-3, 0.24e-3)]
    whole = run_batch(every_step, points, packing=small, workers=2)
    assert {r.diagnostics["batch_size"] for r in whole} == {3} and {r.status for r in whole} == {"ok"}
    model = resolve(every_step)
    granule = granule_for(model, small)
    ts = mat.time_step(model, granule.radii, 0.2e-3)
    rows = _record_capacity(mat.parameter_vector(model, ts.dt_s, 0.2e-3, 0.0), granule)
    monkeypatch.setenv("BONDCAL_MAX_MEMORY", str(int(1.5 * rows * budget.RECORD_ROW_BYTES)))  # one record fits
    parts = run_batch(every_step, points, packing=small, workers=2)
    for a, b in zip(whole, parts, strict=True):
        _same(a, b)
        assert b.diagnostics["batch_size"] == 1
    prm = mat.parameter_vector(model, ts.dt_s, 0.2e-3, 0.0)
    assert memory_batches([prm] * 5, granule) == [[0], [1], [2], [3], [4]]
    monkeypatch.setenv("BONDCAL_MAX_MEMORY", str(int(2.5 * rows * budget.RECORD_ROW_BYTES)))
    assert memory_batches([prm] * 5, granule) == [[0, 1], [2, 3], [4]]


def test_same_seed_gives_the_same_numbers():
    model = {**FAST, "packing.seed": 3}
    a, _ = run_compression(model)
    b, _ = run_compression(model)
    assert a.diagnostics["packing_hash"] == b.diagnostics["packing_hash"]
    _same(a, b)


def test_crushing_point_is_the_shared_detectors(small):
    res, _ = run_compression(FAST, packing=small)
    assert res.status == "ok", res.message
    cp = detect_crushing(res.travel_m, res.force_top_N, drop_fraction=0.3)
    assert cp.displacement_m == pytest.approx(res.crushing_displacement_m, abs=1e-15)
    assert cp.load_N == res.crushing_load_N
    d = res.diagnostics
    assert 0 < d["n_bonds_broken"] <= d["n_bonds_formed"]
    assert d["steps"] * d["dt_s"] == pytest.approx(d["simulated_time_s"])
    assert 0 <= d["kinetic_to_work_ratio"] < 1 and d["force_mismatch"] < 0.5


def test_unbreakable_bonds_give_no_crush_and_no_number(small):
    model = {**FAST, "bond.critical_normal_stress": 1e12, "bond.critical_shear_stress": 1e12,
             "loading.max_travel": 0.1e-3}
    res, _ = run_compression(model, packing=small)
    assert res.status == "no-crush"
    assert math.isnan(res.crushing_load_N) and math.isnan(res.crushing_displacement_m)
    assert "max_travel" in res.message
    assert res.travel_m[-1] >= 0.1e-3


def test_runaway_platen_is_unstable_not_a_number(small):
    """A platen moving more than a sphere radius per step: spheres end up beyond it."""
    model = {**FAST, "loading.time_step_fraction": 1.0, "loading.platen_speed": 500.0}
    res, _ = run_compression(model, packing=small)
    assert res.status == "unstable"
    assert math.isnan(res.crushing_load_N)
    assert "platen" in res.message and "time_step_fraction" in res.message


def test_bad_point_fails_alone(small):
    res = run_batch(FAST, [{"bond.radius": 0.2e-3}, {"bond.radius": 2e-3}, {"particle.restitution": 1.5}],
                    packing=small)
    assert res[0].status == "ok"
    assert res[1].status == "failed" and "half the granule" in res[1].message
    assert res[2].status == "failed" and "particle.restitution" in res[2].message


def test_bond_wider_than_the_spheres_runs_with_a_warning(small):
    """EDEM does not bound the bonded disk by the spheres, nor does bondcal: it warns."""
    r_max = float(small.radii.max())
    res = run_batch(FAST, [{"bond.radius": 1.3 * r_max}, {"bond.radius": 0.8 * r_max}], packing=small)
    assert res[0].status == "ok" and "larger than the largest sphere" in res[0].diagnostics["warning"]
    assert "warning" not in res[1].diagnostics
    assert res[0].crushing_load_N > res[1].crushing_load_N


def test_platen_forces_balance_one_sphere():
    """One sphere squeezed without bonds: no crushing, top and bottom force agree."""
    p = Packing(np.zeros((1, 3)), np.array([0.25e-3]))
    res, snaps = run_compression({"loading.max_travel": 5e-6, "loading.platen_speed": 0.01,
                                  "loading.record_every": 5}, packing=p, snapshot_every=100)
    assert res.status == "no-crush"
    assert res.force_top_N[-1] == pytest.approx(res.force_bottom_N[-1], rel=0.02)
    assert len(snaps) > 3 and snaps[0].positions.shape == (1, 3)


def test_builtin_engine_protocol(small, tmp_path):
    from bondcal.dem.packing import save_packing_csv

    path = save_packing_csv(small, tmp_path / "p.csv")
    eng = get_engine("builtin", workers=2)
    assert isinstance(eng, Engine) and eng.name == "builtin"
    model = {**FAST, "packing.file": str(path)}
    key = eng.settings_key(model)
    assert key["packing_hash"] == small.sha256 and key["version"] == eng.version
    res = eng.evaluate(model, [{"bond.radius": 0.18e-3}, {}])
    assert [r.point for r in res] == [{"bond.radius": 0.18e-3}, {}]
    assert all(r.diagnostics["packing_hash"] == small.sha256 for r in res)


@pytest.mark.slow
def test_default_speed_is_quasi_static():
    """Halving the default platen speed changes both responses by less than 2% (issue 2 item 8)."""
    from bondcal.core.parameters import resolve

    v = resolve({})["loading.platen_speed"]
    fast, slow = run_batch({}, [{}, {"loading.platen_speed": v / 2}])
    assert fast.ok and slow.ok
    assert slow.crushing_displacement_m == pytest.approx(fast.crushing_displacement_m, rel=0.02)
    assert slow.crushing_load_N == pytest.approx(fast.crushing_load_N, rel=0.02)
    assert fast.diagnostics["kinetic_to_work_ratio"] < 0.05


def test_a_granule_that_falls_apart_before_it_crushes_is_warned(small):
    """A bond radius about 70x too small (a unit slip): nearly every bond breaks before the peak,
    which is then that of loose spheres (higher than the bonded granule's); the run says so and
    records the bonds broken at the peak."""
    res = run_batch(FAST, [{"bond.radius": 3e-6}, {"bond.radius": 0.2e-3}], packing=small)
    loose, bonded = res
    formed = loose.diagnostics["n_bonds_formed"] + loose.diagnostics["n_bonds_formed_later"]
    assert loose.ok and loose.diagnostics["bonds_broken_at_crushing"] >= 0.9 * formed
    assert "fell apart before it crushed" in loose.diagnostics["warning"]
    assert bonded.ok and bonded.diagnostics["bonds_broken_at_crushing"] < 0.9 * formed
    assert "warning" not in bonded.diagnostics


def test_a_packing_without_bonds_is_warned(tmp_path):
    """Loose spheres (one sphere, or a contact radius that joins none) have no crushing point of a
    bonded granule: the run says so beside whatever peak it found."""
    one = tmp_path / "one.csv"
    one.write_text("x,y,z,r\n0,0,0,0.00025\n")
    res, _ = run_compression({**FAST, "packing.file": str(one), "loading.max_travel": 5e-5})
    assert "no bond at formation" in res.diagnostics["warning"]
    res = run_batch({**FAST, "packing.contact_radius_ratio": 1.0}, [{}])[0]  # the generator's spheres end apart
    assert res.diagnostics["n_bonds_formed"] == 0 and "no bond at formation" in res.diagnostics["warning"]
    bonded = run_batch(FAST, [{}])[0]
    assert "no bond" not in bonded.diagnostics.get("warning", "")
