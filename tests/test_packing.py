"""Granule packings: density, containment, overlaps, reproducibility, CSV round trip and the
one-line refusals of bad packing files (also through ``bondcal simulate``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.core.errors import BondcalError, InputFileError
from bondcal.core.parameters import resolve
from bondcal.dem.packing import (
    OVERLAP_TOLERANCE,
    Packing,
    container_volume,
    generate_packing,
    load_packing_csv,
    packing_from_model,
    save_packing_csv,
    solid_fraction,
    z_extent,
)

EXTERNAL = Path(__file__).parent / "fixtures" / "packings" / "external-290-spheres-r0.25mm.csv"
AXES = (4.08e-3, 3.97e-3, 3.89e-3)


def brute_overlap(p: Packing) -> float:
    """Largest pair overlap by all pairs (independent of the cell search)."""
    d = np.linalg.norm(p.positions[:, None, :] - p.positions[None, :, :], axis=2)
    ov = p.radii[:, None] + p.radii[None, :] - d
    np.fill_diagonal(ov, -np.inf)
    return float(ov.max())


def ellipsoid_crossing(p: Packing, semi) -> float:
    """Largest excess of ``sum (x/a)^2`` over 1 on points sampled on every sphere's surface."""
    rng = np.random.default_rng(0)
    u = rng.normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    pts = p.positions[:, None, :] + p.radii[:, None, None] * u[None]
    return float((((pts / np.asarray(semi)) ** 2).sum(axis=2) - 1.0).max())


@pytest.fixture(scope="module")
def sphere():
    return generate_packing()


@pytest.fixture(scope="module")
def ellipsoid():
    return generate_packing(shape="ellipsoid", axes=AXES, seed=3)


def test_default_granule_is_dense_and_inside_the_sphere(sphere):
    r = 0.25e-3
    assert 250 <= sphere.n <= 320
    assert solid_fraction(sphere) >= 0.55
    # every sphere inside the 3.98 mm sphere, overlaps within the tolerance (all-pairs check)
    reach = np.linalg.norm(sphere.positions, axis=1) + sphere.radii
    assert reach.max() <= 3.98e-3 / 2 * (1 + 1e-12) + OVERLAP_TOLERANCE * r
    assert brute_overlap(sphere) <= OVERLAP_TOLERANCE * sphere.mean_radius
    # radii uniform in r (1 +/- 0.1); container centred at the origin
    assert sphere.radii.min() >= 0.9 * r and sphere.radii.max() <= 1.1 * r
    assert abs(sphere.mean_radius / r - 1) < 0.03
    assert np.linalg.norm(sphere.positions.mean(axis=0)) < 0.1 * r
    # the spheres touch: a packing, not a gas (most have >= 3 neighbours within 1 % of contact)
    d = np.linalg.norm(sphere.positions[:, None] - sphere.positions[None], axis=2)
    near = (d <= 1.01 * (sphere.radii[:, None] + sphere.radii[None])).sum(axis=1) - 1
    assert np.median(near) >= 3


def test_ellipsoid_granule_is_dense_and_inside(ellipsoid):
    semi = np.asarray(AXES) / 2
    assert solid_fraction(ellipsoid) >= 0.55
    assert math.isclose(container_volume(ellipsoid), math.pi / 6 * np.prod(AXES))
    assert ellipsoid_crossing(ellipsoid, semi) <= 2 * OVERLAP_TOLERANCE * 0.25e-3 / semi.min()
    assert brute_overlap(ellipsoid) <= OVERLAP_TOLERANCE * ellipsoid.mean_radius
    lo, hi = z_extent(ellipsoid)
    assert -semi[2] - 1e-9 <= lo < hi <= semi[2] + 1e-9
    assert hi - lo > 0.95 * AXES[2]  # the platens will touch near the poles


def test_same_seed_same_bytes_other_seed_other_packing(sphere):
    again = generate_packing()
    assert again.sha256 == sphere.sha256
    assert np.array_equal(again.positions, sphere.positions)
    assert generate_packing(seed=2).sha256 != sphere.sha256


def test_finer_resolution_is_denser_and_stays_valid():
    p = generate_packing(sphere_radius=0.15e-3, polydispersity=0.0, seed=5)
    assert p.n > 1000
    assert np.all(p.radii == 0.15e-3)
    assert solid_fraction(p) >= 0.58  # thinner wall layer than at 0.25 mm
    assert (np.linalg.norm(p.positions, axis=1) + p.radii).max() <= 3.98e-3 / 2 + 1e-9
    # overlaps checked through the loader's check, which uses the cell search
    tmp = Packing(p.positions, p.radii)
    from bondcal.dem.packing import largest_overlap

    assert largest_overlap(tmp.positions, tmp.radii)[0] <= OVERLAP_TOLERANCE * p.mean_radius


@settings(max_examples=15, deadline=None)
@given(shape=st.sampled_from(["sphere", "ellipsoid"]), radius_mm=st.floats(0.3, 0.5),
       polydispersity=st.floats(0.0, 0.5), seed=st.integers(0, 2**31))
def test_any_coarse_packing_is_inside_and_free_of_overlaps(shape, radius_mm, polydispersity, seed):
    r = radius_mm * 1e-3
    p = generate_packing(shape=shape, sphere_radius=r, polydispersity=polydispersity, seed=seed)
    assert p.n >= 3
    assert np.all(np.abs(p.radii / r - 1) <= polydispersity + 1e-12)
    assert brute_overlap(p) <= OVERLAP_TOLERANCE * p.mean_radius
    semi = np.asarray(p.axes) / 2
    assert ellipsoid_crossing(p, semi) <= 2 * OVERLAP_TOLERANCE * p.mean_radius / semi.min()
    assert solid_fraction(p) > 0.4  # a packing, even with a few dozen spheres
    again = generate_packing(shape=shape, sphere_radius=r, polydispersity=polydispersity, seed=seed)
    assert again.sha256 == p.sha256


def test_above_jamming_spheres_are_removed_not_squeezed():
    p = generate_packing(target_fraction=0.60, max_steps=3000)
    assert "removed=" in p.source and not p.source.endswith("removed=0")
    assert brute_overlap(p) <= OVERLAP_TOLERANCE * p.mean_radius
    assert 0.55 <= solid_fraction(p) < 0.60


def test_csv_round_trip_keeps_the_hash(sphere, tmp_path):
    path = save_packing_csv(sphere, tmp_path / "p.csv")
    assert path.read_text().splitlines()[0] == "x,y,z,r"
    back = load_packing_csv(path)
    assert back.sha256 == sphere.sha256 and back == sphere
    assert back.source == str(path)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e-2, 1e-2), st.floats(-1e-2, 1e-2), st.floats(1e-6, 1e-3)),
                min_size=1, max_size=20))
def test_hash_survives_csv_for_any_floats(tmp_path_factory, rows):
    # spheres on a widely spaced lattice (no overlaps), any float values for offsets and radii
    data = np.array(rows)
    pos = np.column_stack([data[:, 0], data[:, 1], np.arange(len(data)) * 0.01])
    p = Packing(pos, data[:, 2])
    path = tmp_path_factory.mktemp("h") / "p.csv"
    assert load_packing_csv(save_packing_csv(p, path)).sha256 == p.sha256


def test_external_packing_loads(tmp_path):
    p = load_packing_csv(EXTERNAL)
    assert p.n == 290
    assert abs(solid_fraction(p) - 0.572) < 0.001  # the fraction its README states
    assert solid_fraction(p, math.pi / 6 * 3.98e-3**3) == pytest.approx(solid_fraction(p), rel=1e-3)
    model = resolve({"packing.file": str(EXTERNAL)})
    assert packing_from_model(model).sha256 == p.sha256


def test_packing_from_model_uses_the_registry_keys():
    model = resolve({"granule.shape": "ellipsoid", "packing.seed": 3})
    p = packing_from_model(model)
    assert p.shape == "ellipsoid" and p.axes == AXES
    assert p.sha256 == generate_packing(shape="ellipsoid", axes=AXES, seed=3).sha256


def test_cache_gives_the_same_packing_and_ignores_a_corrupt_file(tmp_path):
    first = generate_packing(seed=7, cache_dir=tmp_path)
    files = list(tmp_path.glob("packing-*.npz"))
    assert len(files) == 1
    assert generate_packing(seed=7, cache_dir=tmp_path).sha256 == first.sha256
    files[0].write_bytes(b"not an npz")
    assert generate_packing(seed=7, cache_dir=tmp_path).sha256 == first.sha256
    assert generate_packing(seed=7).sha256 == first.sha256


# --- bad input --------------------------------------------------------------------------------

GOOD_ROWS = ["0,0,0,1e-4", "3e-4,0,0,1e-4", "0,3e-4,0,1e-4"]


@pytest.mark.parametrize(
    "text, expected",
    [
        ("x,y,r\n0,0,1e-4\n", "missing column z"),
        ("a,b\n1,2\n", "missing columns x, y, z, r"),
        ("", "empty"),
        ("x,y,z,r\n", "no spheres"),
        ("x,y,z,r\n" + "\n".join(GOOD_ROWS) + "\n1e-3,abc,0,1e-4\n", "line 5, column 'y': 'abc' is not a number"),
        ("x,y,z,r\n" + GOOD_ROWS[0] + "\n1e-3,0,0\n", "line 3, column 'r': an empty cell is not a number"),
        ("x,y,z,r\n" + GOOD_ROWS[0] + "\n1e-3,0,nan,1e-4\n", "line 3, column 'z': value nan is not finite"),
        ("x,y,z,r\n" + GOOD_ROWS[0] + "\n1e-3,0,0,-1e-4\n", "line 3, column 'r': radius -1e-4 must be positive"),
        ("x,y,z,r\n" + GOOD_ROWS[0] + "\n1e-3,0,0,0\n", "radius 0 must be positive"),
        ("x,y,z,r\n" + "\n".join(GOOD_ROWS) + "\n1.5e-4,0,0,1e-4\n", "spheres on lines 2 and 5 overlap by 5e-05 m"),
        ("# comment\nx,y,z,r\n\n" + GOOD_ROWS[0] + "\n\n1.5e-4,0,0,1e-4\n", "spheres on lines 4 and 6 overlap"),
        ("x,y,z,r\n0,0,0,0.25\n0.6,0,0,0.25\n", "1.1 m across; values are read as metres"),
        ("x (in),y,z,r\n0,0,0,1\n", "unknown unit 'in'"),
    ],
)
def test_bad_packing_file_is_refused_in_one_line(tmp_path, text, expected):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputFileError) as info:
        load_packing_csv(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg and expected in msg


def test_files_from_other_programs(tmp_path):
    ref = load_packing_csv(EXTERNAL)
    mm = np.column_stack([ref.positions, 2 * ref.radii]) * 1e3
    lines = ["# exported by another program", "id;X [mm];Y [mm];Z [mm];Diameter [mm]"]
    lines += [f"{k};" + ";".join(repr(float(v)) for v in row) for k, row in enumerate(mm)]
    path = tmp_path / "other.csv"
    path.write_text("\n".join(lines) + "\n")
    p = load_packing_csv(path)
    np.testing.assert_allclose(p.positions, ref.positions, rtol=1e-12)
    np.testing.assert_allclose(p.radii, ref.radii, rtol=1e-12)
    spaces = tmp_path / "spaces.txt"
    spaces.write_text("x y z radius\n" + "\n".join(" ".join(map(repr, row)) for row in
                                                      np.column_stack([ref.positions, ref.radii]).tolist()))
    assert load_packing_csv(spaces).sha256 == ref.sha256


def test_overlap_within_tolerance_is_accepted(tmp_path):
    r = 1e-4
    path = tmp_path / "ok.csv"
    path.write_text(f"x,y,z,r\n0,0,0,{r}\n{2 * r * (1 - 0.4 * OVERLAP_TOLERANCE)!r},0,0,{r}\n")
    assert load_packing_csv(path).n == 2


def test_missing_file_and_bad_generator_values():
    with pytest.raises(InputFileError, match="not found"):
        load_packing_csv("/nonexistent/p.csv")
    with pytest.raises(BondcalError, match="'packing.sphere_radius'.*Got -0.001"):
        generate_packing(sphere_radius=-1e-3)
    with pytest.raises(BondcalError, match="granule.diameter = 0.00398 m is not larger than the granule.s largest sphere"):
        generate_packing(sphere_radius=2.5e-3)
    with pytest.raises(BondcalError, match="'granule.shape'"):
        generate_packing(shape="cube")


def test_bad_packing_file_through_the_cli(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("x,y,z,r\n0,0,0,1e-4\n1e-4,0,0,1e-4\n")
    rc = main(["simulate", "--set", f"packing.file={path}"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err.startswith("bondcal simulate: error:") and "\n" not in err
    assert str(path) in err and "spheres on lines 2 and 3 overlap by 0.0001 m" in err


# --- bondcal packing ----------------------------------------------------------------------------


@pytest.fixture
def cli_with_packing(monkeypatch):
    """``bondcal.cli.main`` with the ``packing`` command registered (until cli.py lists it)."""
    from bondcal import cli

    if "packing" not in cli.COMMAND_MODULES:
        monkeypatch.setattr(cli, "COMMAND_MODULES", [*cli.COMMAND_MODULES, "packing"])
    return cli.main


def test_packing_command_describes_and_exports(cli_with_packing, tmp_path, capsys):
    import json

    out = tmp_path / "granule.csv"
    rc = cli_with_packing(["packing", "--set", "packing.seed=4", "-o", str(out), "--picture",
                           str(tmp_path / "g.png"), "--vtk", str(tmp_path / "vtk"), "--json"])
    assert rc == 0
    info = json.loads(capsys.readouterr().out)
    expected = generate_packing(seed=4)
    assert info["sha256"] == expected.sha256 == load_packing_csv(out).sha256
    assert info["n_particles"] == expected.n and info["solid_fraction"] >= 0.55
    assert info["height_m"] == pytest.approx(z_extent(expected)[1] - z_extent(expected)[0])
    assert (tmp_path / "g.png").stat().st_size > 0 and (tmp_path / "vtk" / "packing.pvd").exists()
    # the exported CSV drives the model: same packing, same bonds
    rc = cli_with_packing(["packing", "--set", f"packing.file={out}", "--json"])
    again = json.loads(capsys.readouterr().out)
    assert rc == 0 and again["sha256"] == info["sha256"] and again["n_bonds"] == info["n_bonds"]


def test_packing_command_bad_input_is_one_line(cli_with_packing, tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,z\n0,0,0\n")
    for argv, expected in [
        (["packing", "--set", f"packing.file={bad}"], "missing column r"),
        (["packing", "--set", "packing.sphere_radius=-1"], "'packing.sphere_radius'"),
        (["packing", "--set", "packing.seeds=3"], "Unknown key 'packing.seeds'"),
        (["packing", "--picture", str(tmp_path / "g.gif")], ".png or .svg"),
    ]:
        rc = cli_with_packing(argv)
        err = capsys.readouterr().err.strip()
        assert rc == 2 and err.startswith("bondcal packing: error:") and "\n" not in err
        assert expected in err
