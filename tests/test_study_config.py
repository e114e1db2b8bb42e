"""Study config: validation up front, one-line errors through the CLI, the init templates."""

import tomllib
from pathlib import Path

import pytest

from bondcal.cli import main
from bondcal.core.errors import ConfigError
from bondcal.study.config import SCHEMA, load, validate
from bondcal.study.template import PROFILES, render

from study_helpers import write_study

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "coated-fertilizer" / "study.toml"


def _raw(tmp_path):
    return tomllib.loads(write_study(tmp_path).read_text())


def test_defaults_filled_and_both_factor_forms(tmp_path):
    c = validate(_raw(tmp_path), tmp_path / "study.toml")
    assert c["screening"]["runs"] == 12 and c["factorial"]["levels"] == 3
    assert list(c.factors)[0] == "bond.normal_stiffness_per_area"
    nested = {"target": {"crushing_displacement_m": 1e-3, "crushing_load_N": 10.0},
              "factors": {"bond": {"radius": {"low": 1e-4, "high": 2e-4},
                                   "normal_stiffness_per_area": [1e9, 2e9]}}}
    quoted = {"target": nested["target"],
              "factors": {"bond.radius": {"low": 1e-4, "high": 2e-4}, "bond.normal_stiffness_per_area": [1e9, 2e9]}}
    assert validate(nested).factors == validate(quoted).factors


@pytest.mark.parametrize("edit, words", [
    (lambda r: r.update(screning={}), ["screning", "Did you mean 'screening'"]),
    (lambda r: r["study"].update(seed="one"), ["study.seed", "'one'"]),
    (lambda r: r["factors"]["bond.radius"].update(low=3e-4), ["bond.radius", "low must be < high", "0.0003"]),
    (lambda r: r["factors"]["bond.radius"].update(low=-1e-4), ["bond.radius", "-0.0001"]),
    (lambda r: r.setdefault("model", {}).update({"bond.radiu": 1e-4}), ["bond.radiu", "Did you mean 'bond.radius'"]),
    (lambda r: r["executor"].update(name="dusk"), ["executor.name", "dusk"]),
    (lambda r: r["executor"].update(name="dask://h:1\n"), ["executor.name", "'dask://h:1\\n'"]),  # `$` let it by
    (lambda r: r["factorial"].update(levels=1), ["factorial.levels", "1"]),
    (lambda r: r.setdefault("screening", {}).update(runs=10), ["screening.runs", "10"]),
    (lambda r: r["target"].pop("crushing_load_N"), ["crushing_load_N", "missing"]),
    (lambda r: r.setdefault("screening", {}).update(significant_factors=["bond.radus"]), ["bond.radus", "bond.radius"]),
    (lambda r: r["inverse"].update(weights=[1.0]), ["inverse.weights"]),
    (lambda r: r["surrogate"].update(model="svm"), ["surrogate.model", "svm"]),
])
def test_each_bad_value_is_one_named_error(tmp_path, edit, words):
    raw = _raw(tmp_path)
    edit(raw)
    with pytest.raises(ConfigError) as e:
        validate(raw, "study.toml")
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg


def test_cli_bad_config_exit_2_one_line(tmp_path, capsys):
    p = write_study(tmp_path, extra='[bogus]\nx = 1')
    assert main(["run", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("bondcal run: error:") and "bogus" in err and "\n" not in err
    assert not (tmp_path / "store.sqlite").exists()  # validated before anything is created


def test_cli_toml_syntax_error(tmp_path, capsys):
    p = tmp_path / "study.toml"
    p.write_text("[study\nname = 1\n")
    assert main(["run", str(p)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_unknown_engine_option_named(tmp_path, capsys):
    p = write_study(tmp_path, engine="n_sample = 50")
    assert main(["run", str(p), "--until", "screening"]) == 2
    err = capsys.readouterr().err
    assert "n_sample" in err and "n_samples" in err


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_profiles_render_every_key_and_validate(tmp_path, profile):
    text = render(profile)
    for section, keys in SCHEMA.items():
        assert f"[{section}]" in text
        for name in keys:
            assert name in text, (section, name)
    raw = tomllib.loads(text)
    raw["target"] = {"crushing_displacement_m": 0.45e-3, "crushing_load_N": 58.668}
    c = validate(raw)
    assert len(c.factors) == 5
    assert c["factorial"]["levels"] == {"paper": 4, "paper-replay": 4, "edem": 4, "quick": 3, "reach": 5,
                                        "fast": 4, "series": 4}[profile]
    assert c["calibration"]["method"] == ("sequential" if profile in ("fast", "series") else "paper")
    if profile == "reach":  # screened around where the built-in model meets the target
        assert all(lo < v < hi for v, (lo, hi) in zip((8e11, 1.6e12, 8e6, 1.6e7, 0.25e-3),
                                                      c.factors.values()))
        # its own walk toward the target, capped at the largest sphere; not the paper's Table 4 steps
        a = c["ascent"]
        assert a["method"] == "target" and not a["step"] and not a["base"]
        assert a["limits"]["bond.radius"] == pytest.approx((0.05e-3, 0.27e-3))
        assert c.model_overrides == {}
    else:  # the paper's Table 2 ranges
        assert c.factors["bond.radius"] == pytest.approx((0.16e-3, 0.24e-3))
    a = c["ascent"]
    if profile == "paper-replay":  # the paper's own Table 4 steps, from X5 = 0.18 mm
        assert a["method"] == "steepest" and a["base"] == {"bond.radius": pytest.approx(0.18e-3)}
        assert a["step"]["bond.radius"] == pytest.approx(0.01e-3) and a["min_span"] == 0
    elif c["calibration"]["method"] == "paper":  # derived from the study's screening and target
        assert a["method"] == "target" and not a["step"]


def test_init_help_offers_every_profile(capsys):
    from bondcal.cli import main

    with pytest.raises(SystemExit):
        main(["init", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for profile in PROFILES:
        assert f"{profile}:" in out
    # the help says the fast profile's own budget
    assert f"at most {PROFILES['fast']['sequential']['max_runs']} runs" in out


def test_example_study_is_the_paper_profile():
    assert EXAMPLE.read_text() == render("paper")


def test_init_writes_curves_and_refuses_overwrite(tmp_path, capsys):
    d = tmp_path / "s"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    c = load(d / "study.toml")
    assert len(c.curve_paths()) == 20 and c["study"]["profile"] == "quick"
    assert main(["init", str(d)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["init", str(d), "--force", "--profile", "paper"]) == 0
    assert load(d).sections["factorial"]["levels"] == 4


@pytest.mark.parametrize("link,force", [("study.toml", True), ("study.toml", False), ("tests", False),
                                        ("tests/Specimen_RawData_3.csv", True)])
def test_init_never_writes_through_a_symbolic_link(tmp_path, capsys, link, force):
    """A study folder from someone else: a link in it must not make init write outside it."""
    d, outside = tmp_path / "s", tmp_path / "outside"
    outside.mkdir()
    victim = outside / ("keep.txt" if link != "tests" else "")
    if link == "tests":
        (d).mkdir()
        (d / "tests").symlink_to(outside)
    else:
        (d / "tests").mkdir(parents=True)
        victim.write_text("precious")
        if not force:  # a dangling link: init would have created the file it names
            victim.unlink()
        (d / link).symlink_to(victim)
    assert main(["init", str(d), "--profile", "quick"] + (["--force"] if force else [])) == 2
    err = capsys.readouterr().err
    assert "is a symbolic link inside the study folder" in err and err.count("\n") == 1
    if link == "tests":
        assert list(outside.iterdir()) == []
    elif force:
        assert victim.read_text() == "precious"
    else:
        assert not victim.exists()


def test_a_config_saved_with_a_byte_order_mark_reads_as_without(tmp_path):
    """Windows Notepad saves UTF-8 with a BOM; tomllib alone calls it 'Invalid statement'."""
    plain = write_study(tmp_path / "plain")
    bom = tmp_path / "bom" / "study.toml"
    bom.parent.mkdir()
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    assert load(bom).sections == load(plain).sections
    bom.write_bytes(b"\xef\xbb\xbf\xef\xbb\xbf" + plain.read_bytes())  # only one mark is a mark
    with pytest.raises(ConfigError, match="not valid TOML"):
        load(bom)


def test_a_step_table_with_the_target_walk_is_refused(tmp_path):
    """[ascent.step] sets a steepest path; with method = 'target' it would replace the walk unseen."""
    p = write_study(tmp_path)
    p.write_text(p.read_text().replace("steps = 5\n", 'steps = 5\nmethod = "target"\n')
                 + '[ascent.step]\n"bond.radius" = 1e-5\n')
    with pytest.raises(ConfigError, match=r"\[ascent\].*method is 'target'.*delete the \[ascent.step\] table"):
        load(p)


def test_inverse_weights_are_stored_normalised_without_overflow(tmp_path):
    from study_helpers import write_study

    p = write_study(tmp_path / "s", extra="")
    p.write_text(p.read_text().replace("[inverse]\n", "[inverse]\nweights = [1e308, 1e308]\n"))
    assert load(p)["inverse"]["weights"] == [0.5, 0.5]


def test_a_granule_smaller_than_its_spheres_is_refused_naming_the_file_and_key(tmp_path):
    from bondcal.core.errors import ConfigError
    from bondcal.study.config import load

    from study_helpers import write_study

    p = write_study(tmp_path / "s", extra="")
    text = p.read_text()
    p.write_text(text.replace("[model]", '[model]\n"granule.diameter" = 3.98e-6', 1) if "[model]" in text
                 else text + '\n[model]\n"granule.diameter" = 3.98e-6\n')
    with pytest.raises(ConfigError, match=r"study\.toml \[model\]: granule\.diameter = 3\.98e-06 m is not larger"):
        load(p)
