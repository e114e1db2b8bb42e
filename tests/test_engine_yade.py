"""Yade engine: same packing and loading as the built-in engine, Hertz against the closed form."""

import math
import re
import shutil

import numpy as np
import pytest

from bondcal.core.errors import ConfigError, EngineError
from bondcal.core.parameters import resolve
from bondcal.dem.materials import effective_youngs_modulus
from bondcal.dem.packing import Packing, save_packing_csv
from bondcal.engines import get_engine
from bondcal.engines.yade import bond_mapping, result_from_output

needs_yade = pytest.mark.skipif(shutil.which("yade") is None,
                                reason="Yade not installed (apt-get install -y yade python3-yade)")


def _model(tmp_path, positions, radii, **overrides):
    path = save_packing_csv(Packing(np.asarray(positions, float), np.asarray(radii, float)), tmp_path / "packing.csv")
    return resolve({"packing.file": str(path), **overrides})


def test_missing_yade_says_how_to_install():
    with pytest.raises(EngineError, match="Yade is not installed.*apt-get install -y yade python3-yade") as exc:
        get_engine("yade", binary="no-such-yade-binary")
    assert "\n" not in str(exc.value)


def test_bond_mapping_is_the_parallel_bond():
    """kn, ks, kr, ktw and the strengths from Sn, St, sigma_c, tau_c and RB (paper eq. 2)."""
    p = resolve({})
    m = bond_mapping(p)
    rb = p["bond.radius"]
    area, polar = math.pi * rb**2, math.pi * rb**4 / 2
    assert m["kn_N_m"] / m["ks_N_m"] == pytest.approx(p["bond.normal_stiffness_per_area"] / p["bond.shear_stiffness_per_area"])
    assert m["kr_Nm_rad"] == pytest.approx(m["kn_N_m"] * polar / (2 * area))  # bending: Sn J/2
    assert m["ktw_Nm_rad"] == pytest.approx(m["ks_N_m"] * polar / area)  # twisting: St J
    # a bond breaks in pure tension at the elongation sigma_c / Sn, as the parallel bond
    assert m["normal_adhesion_N"] / m["kn_N_m"] == pytest.approx(p["bond.critical_normal_stress"] / p["bond.normal_stiffness_per_area"])
    assert m["shear_adhesion_N"] / m["ks_N_m"] == pytest.approx(p["bond.critical_shear_stress"] / p["bond.shear_stiffness_per_area"])


def test_output_parsing_uses_the_shared_detector():
    x = np.linspace(0, 1e-3, 201)
    f = np.where(x < 0.5e-3, 1e5 * x, 1.0)
    out = {"travel_m": x.tolist(), "force_top_N": f.tolist(), "force_bottom_N": f.tolist(), "stopped": "crushed"}
    r = result_from_output(out, {}, resolve({}))
    assert r.ok and r.crushing_load_N == pytest.approx(f[x < 0.5e-3].max())
    assert r.travel_m[0] < 0 and r.diagnostics["force_mismatch"] == 0
    out["force_top_N"][5] = float("nan")
    assert result_from_output(out, {}, resolve({})).status == "unstable"


@pytest.mark.yade
@needs_yade
def test_unbonded_sphere_between_platens_matches_hertz_and_the_builtin_engine(tmp_path):
    """One sphere, two Hertz contacts in series: F = 4/3 E* sqrt(R*) (d/2)^1.5, d the platen travel."""
    from bondcal.dem.compression import run_compression

    r = 1e-3
    m = _model(tmp_path, [[0, 0, 0]], [r], **{"loading.max_travel": 2e-5, "loading.platen_speed": 0.01,
                                             "loading.record_every": 1})
    y, = get_engine("yade", bonded=False).evaluate(m, [{}])
    assert y.status == "no-crush" and y.diagnostics["n_particles"] == 1
    e_star = effective_youngs_modulus(m["particle.shear_modulus"], m["particle.poisson_ratio"],
                                      m["platen.shear_modulus"], m["platen.poisson_ratio"])
    d = y.travel_m + y.diagnostics["first_contact_travel_m"] - m["loading.initial_gap"]
    hertz = 4 / 3 * e_star * math.sqrt(r) * np.clip(d / 2, 0, None) ** 1.5
    loaded = hertz > 0.1 * hertz.max()
    assert loaded.sum() > 100
    np.testing.assert_allclose(y.force_top_N[loaded], hertz[loaded], rtol=0.03)
    np.testing.assert_allclose(y.force_bottom_N[loaded], y.force_top_N[loaded], rtol=0.01)

    b, _ = run_compression(m)
    fb = np.interp(y.travel_m, b.travel_m, b.force_top_N)
    both = loaded & (y.travel_m <= b.travel_m.max())
    assert both.sum() > 100
    np.testing.assert_allclose(y.force_top_N[both], fb[both], rtol=0.03)


@pytest.mark.yade
@needs_yade
def test_bonded_cube_forms_the_contact_radius_bonds_stress_free(tmp_path):
    """A 2x2x2 cube of touching spheres: 12 edge bonds (ratio 1 < 1.1), no diagonals (1.41);
    bonds are stress-free at formation, so nothing moves before the top platen arrives."""
    r = 0.25e-3
    pos = [[(i - 0.5) * 2 * r, (j - 0.5) * 2 * r, (k - 0.5) * 2 * r] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    m = _model(tmp_path, pos, [r] * 8, **{"loading.max_travel": 0.1e-3, "loading.initial_gap": 2e-5,
                                         "loading.record_every": 20})
    y, = get_engine("yade").evaluate(m, [{}])
    assert y.status in ("ok", "no-crush"), y.message
    assert y.diagnostics["n_bonds_formed"] == 12
    assert 0 <= y.diagnostics["n_bonds_broken"] <= 12
    travel = y.travel_m + y.diagnostics["first_contact_travel_m"]  # from the start of the top platen
    before = travel < 0.9 * m["loading.initial_gap"]  # the top platen has not reached the cube yet
    assert before.sum() > 3
    assert np.max(np.abs(y.force_bottom_N[before])) < 1e-9
    assert y.force_top_N.max() > 0.05


@pytest.mark.yade
@needs_yade
def test_timeout_gives_a_failed_run(tmp_path):
    m = _model(tmp_path, [[0, 0, 0]], [1e-3], **{"loading.platen_speed": 1e-5})
    y, = get_engine("yade", timeout_s=1.0).evaluate(m, [{}])
    assert y.status == "failed" and "timed out" in y.message


def test_missing_yade_through_the_cli_exits_2(tmp_path, capsys):
    from bondcal.cli import main

    d = tmp_path / "study"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    toml = d / "study.toml"
    text = toml.read_text().replace('name = "builtin"', 'name = "yade"\nbinary = "no-such-yade-binary"')
    toml.write_text(re.sub(r"(?ms)^\[model\]\n.*?(?=^\[)", "", text))  # the built-in engine's granule
    capsys.readouterr()
    assert main(["run", str(toml), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Yade is not installed" in err and "apt-get install -y yade python3-yade" in err


@pytest.mark.parametrize("script,match", [
    ("exit 0", r"Yade exited 0 but wrote no output\.json \(is '.*fake-yade' Yade\?\)"),  # was "exit status 0"
    ('echo \'{"travel_m": "abc"}\' > "$last"', r"output\.json cannot be read \(ValueError"),
    ('echo \'{"force_top_N": []}\' > "$last"', r"output\.json cannot be read \(KeyError"),
    ('printf "%0100000d" 0 | tr 0 "[" > "$last"', r"output\.json cannot be read \(RecursionError"),
])
def test_a_binary_that_is_not_yade_gives_failed_runs_with_the_reason(tmp_path, script, match):
    """Any binary may be configured; what it writes is a failed run with a reason, point by point."""
    fake = tmp_path / "fake-yade"
    # `--version` (the engine's version probe) answers and writes nothing: "$last" would be a file
    # named --version in the working folder
    fake.write_text(f'#!/bin/sh\n[ "$1" = --version ] && echo "fake 0" && exit 0\nfor last; do :; done\n{script}\n')
    fake.chmod(0o755)
    m = _model(tmp_path, [[0, 0, 0]], [1e-3])
    res = get_engine("yade", binary=str(fake), timeout_s=30.0).evaluate(m, [{}, {"bond.radius": 1e-4}])
    assert [r.status for r in res] == ["failed", "failed"]
    assert all(re.search(match, r.message) for r in res)


def _fake_yade(tmp_path, output: dict, version: str = 'echo "Yade version: fake 0"'):
    """A binary answering ``--version`` and writing ``output`` as output.json (its last argument)."""
    import json

    (tmp_path / "out.json").write_text(json.dumps(output))
    fake = tmp_path / "fake-yade"
    fake.write_text(f'#!/bin/sh\n[ "$1" = --version ] && {{ {version}; exit 0; }}\n'
                    f'for last; do :; done\ncp {tmp_path / "out.json"} "$last"\n')
    fake.chmod(0o755)
    return str(fake)


_X = [i * 1e-5 for i in range(100)]
_F = [1e5 * x if x < 5e-4 else 1.0 for x in _X]


@pytest.mark.parametrize("output,status,match", [
    # NaN travel: was an InputFileError out of evaluate(), stopping the whole batch
    ({"travel_m": [float("nan")] * 100, "force_top_N": _F, "force_bottom_N": _F}, "unstable", "non-finite"),
    # a 1e301 N crushing load was stored as ok
    ({"travel_m": _X, "force_top_N": [f * 1e300 for f in _F], "force_bottom_N": _F}, "failed",
     r"crushing load 4\.9e\+301 N is not within"),
    # curves of different lengths: was an IndexError traceback
    ({"travel_m": _X, "force_top_N": _F, "force_bottom_N": _F[:10]}, "failed", "differ in shape"),
])
def test_bad_output_from_the_binary_is_one_points_result(tmp_path, output, status, match):
    m = _model(tmp_path, [[0, 0, 0]], [1e-3])
    r, = get_engine("yade", binary=_fake_yade(tmp_path, output), timeout_s=30.0).evaluate(m, [{}])
    assert r.status == status and re.search(match, r.message), r.message


def test_a_warning_before_the_version_line_is_not_the_version(tmp_path):
    from bondcal.engines.yade import yade_version

    fake = _fake_yade(tmp_path, {}, version='echo "WARNING: numpy version 1.24 is older"; echo "Yade version: 2023.02a"')
    assert yade_version(fake) == "2023.02a"  # was 'numpy version 1.24 is older'


def test_the_version_probe_does_not_read_bondcals_stdin(tmp_path):
    import os
    import subprocess
    import sys

    fake = _fake_yade(tmp_path, {}, version='cat >/dev/null; echo "Yade version: 1"')
    code = f"from bondcal.engines.yade import yade_version; print(yade_version({fake!r}))"
    # stdin is a pipe bondcal's caller never closes (a terminal): the probe waited 60 s on it
    read_end, write_end = os.pipe()
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=read_end, stdout=subprocess.PIPE)
    os.close(read_end)
    try:
        out, _ = proc.communicate(timeout=20)
    finally:
        proc.kill()
        os.close(write_end)
    assert out.strip() == b"1"


def test_a_quoted_false_is_refused_not_read_as_true(tmp_path):
    fake = _fake_yade(tmp_path, {})
    with pytest.raises(ConfigError, match=r"'bonded' option of the Yade engine must be true or false .*'false'"):
        get_engine("yade", binary=fake, bonded="false")  # bool("false") is True: bonded granules ran
    with pytest.raises(ConfigError, match="'keep_workdirs' option"):
        get_engine("command", command=["/bin/true", "{result_json}"], keep_workdirs="no")


@pytest.mark.parametrize("engine,opts,match", [
    ("yade", {"binary": 5}, "'binary' must be a program name or path"),  # was TypeError
    ("yade", {"binary": ["yade"]}, "'binary' must be a program name or path"),
    ("command", {"command": ["/bin/true", "{result_json}"], "work_root": 5}, "'work_root' option .* folder path"),
])
def test_options_of_the_wrong_type_are_one_line(engine, opts, match):
    with pytest.raises((ConfigError, EngineError), match=match) as exc:
        get_engine(engine, **opts)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("kind, words", [("folder", "is a folder"), ("plain", "is not executable"),
                                         ("missing", "does not exist")])
def test_a_yade_binary_path_that_is_no_program_says_what_it_is(tmp_path, kind, words):
    """A folder or a non-executable file given as `binary` read "Yade is not installed (no ... on PATH)"."""
    from bondcal.core.errors import EngineError
    from bondcal.engines.yade import find_yade

    p = tmp_path / "yade"
    if kind == "folder":
        p.mkdir()
    elif kind == "plain":
        p.write_text("#!/bin/sh\n")
        p.chmod(0o644)
    with pytest.raises(EngineError, match=words):
        find_yade(str(p))


def test_a_binary_that_prints_instead_of_its_version_is_not_held_in_memory(tmp_path):
    """The version probe captured all of a binary's output (300 MB here; one that prints until its
    60 s timeout, gigabytes); only its tail is kept now, the version line at the end found."""
    import tracemalloc

    from bondcal.engines.yade import yade_version

    fake = _fake_yade(tmp_path, {}, version='head -c 300000000 /dev/zero | tr "\\\\0" x; echo; echo "Yade version: 2023.02a"')
    tracemalloc.start()
    try:
        version = yade_version(fake)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert version == "2023.02a"
    assert peak < 50e6  # was over 600 MB (the bytes and their text)


def _relative_fake(folder):
    """``folder``/tools/yade: answers --version, says it ran on stderr and exits 1."""
    (folder / "tools").mkdir(parents=True)
    fake = folder / "tools" / "yade"
    fake.write_text('#!/bin/sh\n[ "$1" = --version ] && echo "Yade version: fake 0" && exit 0\n'
                    'echo "the fake ran" >&2\nexit 1\n')
    fake.chmod(0o755)
    return fake


def test_a_relative_binary_runs_from_the_runs_own_folders(tmp_path, monkeypatch):
    """binary = "./tools/yade" was found at start-up and then run, relative, from each run's own
    folder: a FileNotFoundError traceback out of subprocess."""
    _relative_fake(tmp_path)
    monkeypatch.chdir(tmp_path)
    m = _model(tmp_path, [[0, 0, 0]], [1e-3])
    r, = get_engine("yade", binary="./tools/yade", timeout_s=30.0).evaluate(m, [{}])
    assert r.status == "failed" and "the fake ran" in r.message


def test_a_relative_binary_in_a_study_is_the_study_folders(tmp_path, monkeypatch, capsys):
    """In a study, binary = "tools/yade" was looked for in the folder bondcal started in ('does not
    exist'); it is the study folder's, as the command engine's program is."""
    from bondcal.cli import main

    d = tmp_path / "study"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    toml = d / "study.toml"
    text = toml.read_text().replace('name = "builtin"', 'name = "yade"\nbinary = "tools/yade"\ntimeout_s = 30')
    toml.write_text(re.sub(r"(?ms)^\[model\]\n.*?(?=^\[)", "", text))
    _relative_fake(d)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    capsys.readouterr()
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 2  # its runs failed: no ANOVA
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "the fake ran" in err, err
