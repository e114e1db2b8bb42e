"""``bondcal simulate`` through the CLI: a quick run, and bad input as one line with exit 2."""

from __future__ import annotations

import json

import pytest

from bondcal.cli import main

SMALL = ["--set", "granule.diameter=2.4e-3", "--set", "loading.platen_speed=0.2"]


def test_simulate_json_and_plot(tmp_path, capsys):
    png = tmp_path / "curve.png"
    assert main(["simulate", *SMALL, "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("status", "message", "crushing_displacement_mm", "crushing_load_N", "n_particles",
                "n_bonds_formed", "n_bonds_broken", "dt_s", "steps", "simulated_time_s",
                "kinetic_to_work_ratio", "wall_s"):
        assert key in out
    assert out["status"] == "ok" and out["crushing_load_N"] > 0 and out["crushing_displacement_mm"] > 0
    assert png.stat().st_size > 1000


def test_simulate_vtk_and_gif(tmp_path, capsys):
    gif = tmp_path / "crush.gif"
    assert main(["simulate", *SMALL, "--vtk", str(tmp_path / "vtk"), "--gif", str(gif),
                 "--snapshot-every", "200"]) == 0
    assert "status" in capsys.readouterr().out
    assert (tmp_path / "vtk" / "granule.pvd").exists()
    assert len(list((tmp_path / "vtk").glob("granule_*.vtp"))) >= 5
    assert gif.read_bytes()[:3] == b"GIF"


def test_config_file_nested_and_dotted(tmp_path, capsys):
    cfg = tmp_path / "m.toml"
    cfg.write_text('[model]\n"loading.platen_speed" = 0.2\n[model.granule]\ndiameter = 2.4e-3\n')
    assert main(["simulate", str(cfg), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_particles"] < 150


@pytest.mark.parametrize("engine", ["analytic", "yade", "command", "external"])
def test_a_study_config_of_another_engine_is_said_to_run_on_the_builtin_one(tmp_path, capsys, engine):
    """`bondcal simulate study.toml` of an analytic study printed the built-in engine's 3.3 N
    beside runs of 55 N without a word: the config's engine is named, the run is still the built-in
    engine's (as documented); a builtin study's config is run without a note."""
    cfg = tmp_path / "study.toml"
    body = '[model]\n"loading.platen_speed" = 0.2\n"granule.diameter" = 2.4e-3\n[engine]\nname = "{}"\n'
    cfg.write_text(body.format(engine))
    assert main(["simulate", str(cfg), "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["engine"] == "builtin"
    assert [ln for ln in err.splitlines() if "note:" in ln and repr(engine) in ln and "built-in" in ln]
    cfg.write_text(body.format("builtin"))
    assert main(["simulate", str(cfg), "--json"]) == 0
    assert "note:" not in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--set", "bond.raduis=2e-4"], ["bond.raduis", "bond.radius"]),
        (["--set", "bond.radius=abc"], ["bond.radius", "abc"]),
        (["--set", "particle.poisson_ratio=0.5"], ["particle.poisson_ratio", "0.5"]),
        (["--set", "particle.restitution=0"], ["particle.restitution"]),
        (["--set", "particle.density=1e300"], ["particle.density", "1e+300", "kg/m^3"]),
        (["--set", "bond.normal_stiffness_per_area=-1"], ["bond.normal_stiffness_per_area", "-1"]),
        (["--set", "loading.platen_speed=0"], ["loading.platen_speed"]),
        (["--set", "bond.radius=3e-3"], ["bond.radius", "half the granule"]),
        (["--set", "nonsense"], ["KEY=VALUE"]),
        (["/nonexistent/m.toml"], ["m.toml", "not found"]),
        (["--curve", "/nonexistent/dir/sim.csv"], ["--curve", "does not exist"]),
    ],
)
def test_bad_input_is_one_line_exit_2(argv, words, capsys):
    assert main(["simulate", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("bondcal simulate: error:") and "\n" not in err
    for w in words:
        assert w in err


def test_bad_config_value_names_the_file(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[model.bond]\nradius = -2e-4\n")
    assert main(["simulate", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "bond.radius" in err and err.count("\n") == 1
    cfg.write_text("[study]\nname = 'x'\n")
    assert main(["simulate", str(cfg)]) == 2
    assert "[model]" in capsys.readouterr().err


def test_bad_packing_file(tmp_path, capsys):
    csv = tmp_path / "p.csv"
    csv.write_text("x,y,z\n0,0,0\n")
    assert main(["simulate", "--set", f"packing.file={csv}"]) == 2
    err = capsys.readouterr().err
    assert "p.csv" in err and "r" in err and err.count("\n") == 1


def test_simulate_mp4_needs_ffmpeg_or_writes_a_video(tmp_path, capsys, monkeypatch):
    import shutil

    mp4 = tmp_path / "crush.mp4"
    if shutil.which("ffmpeg") is None:
        assert main(["simulate", *SMALL, "--mp4", str(mp4)]) == 2
        assert "ffmpeg" in capsys.readouterr().err and not mp4.exists()
    else:
        assert main(["simulate", *SMALL, "--mp4", str(mp4), "--snapshot-every", "400"]) == 0
        assert mp4.stat().st_size > 1000 and mp4.read_bytes()[4:8] == b"ftyp"
    monkeypatch.setenv("PATH", str(tmp_path))  # no ffmpeg here: refused before simulating
    assert main(["simulate", *SMALL, "--mp4", str(tmp_path / "x.mp4")]) == 2
    assert "apt-get install ffmpeg" in capsys.readouterr().err


def test_curve_file_reads_back_to_the_reported_crushing_point(tmp_path, capsys):
    """``simulate --curve`` writes SI columns that ``bondcal target`` reads back to the same point."""
    curve = tmp_path / "sim.csv"
    assert main(["simulate", *SMALL, "--json", "--curve", str(curve)]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert curve.read_text().splitlines()[0] == "travel_m,force_top_N,force_bottom_N"
    assert main(["target", str(curve), "--json", "--features"]) == 0
    back = json.loads(capsys.readouterr().out)
    assert back["displacement_m"] * 1e3 == pytest.approx(sim["crushing_displacement_mm"], rel=1e-12)
    assert back["load_N"] == pytest.approx(sim["crushing_load_N"], rel=1e-12)
    assert back["features"]["work_to_crushing_J"]["mean"] > 0


def test_an_unstable_run_of_an_absurd_material_names_the_material(capsys):
    """A granule of 1 Pa passes through the platen at any time step: the advice named
    loading.time_step_fraction, not the shear modulus."""
    assert main(["simulate", "--set", "particle.shear_modulus=1", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "unstable"
    assert "particle.shear_modulus = 1 Pa" in out["message"] and "time_step_fraction" not in out["message"]


@pytest.mark.parametrize("speed", ["100", "1e300"])
def test_an_unstable_run_of_a_runaway_platen_names_the_speed(capsys, speed):
    """A platen speed of 1e300 m/s ended 'reduce loading.time_step_fraction or loading.platen_speed',
    without the value or why; it now names the speed and the platen's travel per step."""
    assert main(["simulate", "--set", f"loading.platen_speed={speed}", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "unstable"
    assert f"loading.platen_speed = {float(speed):.4g} m/s moves the top platen" in out["message"]
    assert "smallest sphere radius" in out["message"]


def _inputs(d):
    """A packing CSV (written by `bondcal packing`) and a config that loads it."""
    pk = d / "pk.csv"
    assert main(["packing", *SMALL, "-o", str(pk)]) == 0
    cfg = d / "m.toml"
    cfg.write_text(f'[model]\n"packing.file" = "{pk}"\n"loading.platen_speed" = 0.2\n')
    return cfg, pk


@pytest.mark.parametrize("argv, victim", [
    (["simulate", "{cfg}", "--curve", "{cfg}"], "cfg"),
    (["simulate", "{cfg}", "--curve", "{pk}"], "pk"),
    (["simulate", "{cfg}", "--plot", "{d}/./m.toml"], "cfg"),
    (["simulate", "--set", "packing.file={pk}", "--curve", "{pk}"], "pk"),
    (["packing", "--set", "packing.file={pk}", "-o", "{pk}"], "pk"),
    (["packing", "{cfg}", "--picture", "{cfg}"], "cfg"),
])
def test_an_output_that_is_an_input_file_is_refused_and_kept(tmp_path, capsys, argv, victim):
    """simulate m.toml --curve m.toml replaced the config with the curve (--curve PK.csv the packing)."""
    cfg, pk = _inputs(tmp_path)
    files = {"cfg": cfg, "pk": pk}
    before = files[victim].read_bytes()
    capsys.readouterr()
    rc = main([a.format(cfg=cfg, pk=pk, d=tmp_path) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2 and "overwrite the input" in err and err.count("\n") == 1, err
    assert files[victim].read_bytes() == before


@pytest.mark.parametrize("name", ["curve.csv", "curve", "curve.txt"])
def test_a_plot_name_matplotlib_cannot_write_is_refused_before_simulating(tmp_path, capsys, name):
    """--plot curve.csv was a ValueError traceback from matplotlib after the whole simulation."""
    rc = main(["simulate", *SMALL, "--plot", str(tmp_path / name)])
    cap = capsys.readouterr()
    assert rc == 2 and "--plot" in cap.err and ".png" in cap.err and cap.err.count("\n") == 1, cap.err
    assert cap.out == "" and not (tmp_path / name).exists()  # nothing simulated, nothing written


def _two_packings(d):
    """Two different packings named packing.csv: one in ``d/cfg`` (beside a config that names it
    relatively), one in ``d/cwd`` (the folder the command is started in)."""
    from bondcal.dem.packing import load_packing_csv

    hashes = {}
    for sub, radius in (("cfg", "0.4e-3"), ("cwd", "0.3e-3")):
        (d / sub).mkdir()
        assert main(["packing", *SMALL, "--set", f"packing.sphere_radius={radius}",
                     "-o", str(d / sub / "packing.csv")]) == 0
        hashes[sub] = load_packing_csv(d / sub / "packing.csv").sha256
    assert hashes["cfg"] != hashes["cwd"]
    (d / "cfg" / "m.toml").write_text('[model]\n"packing.file" = "packing.csv"\n"granule.diameter" = 2.4e-3\n')
    return hashes


@pytest.mark.parametrize("where", ["cwd", "elsewhere"])
def test_a_relative_packing_file_of_a_config_is_the_config_folders(tmp_path, capsys, monkeypatch, where):
    """`packing cfg/m.toml` read the config's relative packing.file from the current folder: not
    found, or another packing.csv there (another granule, silently)."""
    hashes = _two_packings(tmp_path)
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / where)
    capsys.readouterr()
    assert main(["packing", str(tmp_path / "cfg" / "m.toml"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["sha256"] == hashes["cfg"]


def test_a_relative_packing_file_of_set_is_the_current_folders(tmp_path, capsys, monkeypatch):
    """A --set path is the shell's: relative to the current folder, over the config's."""
    hashes = _two_packings(tmp_path)
    monkeypatch.chdir(tmp_path / "cwd")
    capsys.readouterr()
    assert main(["packing", str(tmp_path / "cfg" / "m.toml"), "--set", "packing.file=packing.csv", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["sha256"] == hashes["cwd"]


def test_simulate_reads_the_config_folders_packing(tmp_path, capsys, monkeypatch):
    """`simulate cfg/m.toml` from another folder simulates the granule of the config's folder."""
    hashes = _two_packings(tmp_path)
    monkeypatch.chdir(tmp_path / "cwd")
    capsys.readouterr()
    main(["simulate", str(tmp_path / "cfg" / "m.toml"), *SMALL, "--json"])
    assert json.loads(capsys.readouterr().out)["packing_hash"] == hashes["cfg"]
