"""The registries of design kinds, surrogate kinds and stages: each new kind is one registration,
and the config validation, the CLI, the pipeline, the results reader and the report follow."""

import json

import numpy as np
import pandas as pd
import pytest

from bondcal.cli import main
from bondcal.core.errors import ConfigError
from bondcal.doe.designs import plackett_burman
from bondcal.doe.registry import DESIGNS, register_design
from bondcal.study import config as config_mod
from bondcal.study import stages as stages_mod
from bondcal.study.stage import ReportSection, Stage
from bondcal.study.stages import pipeline, register_stage, unregister_stage
from bondcal.surrogate.baselines import QuadraticRSM
from bondcal.surrogate.registry import SURROGATES, register_surrogate

from study_helpers import write_study


# -- a toy design kind ------------------------------------------------------------------------
@pytest.fixture
def toy_design():
    calls = []

    def build(factors, *, runs=None, seed=None, randomize=False, **_):
        calls.append({"runs": runs, "seed": seed})
        return plackett_burman(factors, n_runs=runs or 12, randomize=False)

    register_design("toy-design", build, doc="a toy: Plackett-Burman under another name")
    yield calls
    DESIGNS.unregister("toy-design")


def test_builtin_design_kinds_in_their_order():
    assert tuple(DESIGNS)[:6] == ("pb", "factorial", "lhs", "sobol", "ccd", "bbd")


def test_toy_design_is_a_cli_kind_and_a_config_value(tmp_path, capsys, toy_design):
    assert main(["design", "toy-design", "--factor", "a=0:1", "--factor", "b=2:4"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("run,a,b") and len(out.splitlines()) == 13
    assert toy_design == [{"runs": None, "seed": 0}]  # the CLI's default seed: the same command, the same design
    p = write_study(tmp_path / "s", extra='[screening]\ndesign = "toy-design"')
    cfg = config_mod.load(p)
    assert cfg["screening"]["design"] == "toy-design"
    assert cfg.select("screening")["design"] == "toy-design"  # a design that is not the default is hashed


def test_default_design_is_left_out_of_the_inputs_hash(tmp_path):
    cfg = config_mod.load(write_study(tmp_path / "s"))
    assert cfg["screening"]["design"] == "pb"
    assert "design" not in cfg.select("screening")  # study folders written before the key stay done
    assert "design" not in cfg.select("*")["screening"]


def test_bad_design_name_is_one_line_naming_the_key_and_the_kinds(tmp_path, toy_design):
    p = write_study(tmp_path / "s", extra='[screening]\ndesign = "plackett"')
    with pytest.raises(ConfigError) as e:
        config_mod.load(p)
    msg = str(e.value)
    assert "\n" not in msg and "'screening.design'" in msg and "'pb'" in msg and "'toy-design'" in msg
    assert main(["run", str(p)]) == 2


def test_screening_stage_builds_the_configured_design(tmp_path, toy_design):
    from bondcal.study import Study

    p = write_study(tmp_path / "s", extra='[screening]\ndesign = "toy-design"')
    Study.from_toml(p).run(until="screening")
    assert toy_design == [{"runs": 12, "seed": 0}]
    assert len(pd.read_csv(tmp_path / "s" / "stages" / "screening" / "design.csv")) == 12


# -- a toy surrogate kind ---------------------------------------------------------------------
class ToyRSM(QuadraticRSM):
    """a toy: the quadratic response surface under another name"""

    kind = "toy-rsm"


@pytest.fixture
def toy_surrogate():
    register_surrogate("toy-rsm", ToyRSM, check_state="bondcal.surrogate.serialize:check_rsm_state", doc="a toy")
    yield
    SURROGATES.unregister("toy-rsm")


def test_builtin_surrogate_kinds_in_their_order():
    assert tuple(SURROGATES)[:4] == ("pso-bp", "bp", "gp", "rsm")


def test_toy_surrogate_is_a_config_value(tmp_path, toy_surrogate):
    p = write_study(tmp_path / "t")
    text = p.read_text().replace('baselines = ["rsm"]', 'baselines = ["rsm", "toy-rsm"]\nmodel = "toy-rsm"')
    p.write_text(text)
    cfg = config_mod.load(p)
    assert cfg["surrogate"]["model"] == "toy-rsm" and cfg["surrogate"]["baselines"] == ["rsm", "toy-rsm"]
    p.write_text(text.replace('model = "toy-rsm"', 'model = "toy-rs"'))
    with pytest.raises(ConfigError, match="'toy-rsm'"):
        config_mod.load(p)


def test_toy_surrogate_trains_from_the_cli_and_loads_back(tmp_path, capsys, toy_surrogate):
    from bondcal.surrogate import load_surrogate

    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (20, 2))
    df = pd.DataFrame({"a": X[:, 0], "b": X[:, 1], "y": 1 + X[:, 0] + 2 * X[:, 1] ** 2})
    df.to_csv(tmp_path / "runs.csv", index=False)
    out = tmp_path / "model.json"
    assert main(["train", str(tmp_path / "runs.csv"), "--factors", "a,b", "--responses", "y", "--model", "toy-rsm",
                 "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["kind"] == "toy-rsm"
    model = load_surrogate(out)
    assert isinstance(model, ToyRSM)
    assert model.predict(X[:3])[:, 0] == pytest.approx(df["y"][:3].to_numpy(), rel=1e-9)
    doc = json.loads(out.read_text())  # its state is checked by its own check_state
    doc["state"]["terms"] = doc["state"]["terms"][:2]
    out.write_text(json.dumps(doc))
    from bondcal.core.errors import InputFileError

    with pytest.raises(InputFileError, match="state.terms"):
        load_surrogate(out)
    # --model auto cross-validates every registered kind
    assert main(["train", str(tmp_path / "runs.csv"), "--factors", "a,b", "--responses", "y", "--model", "auto",
                 "--folds", "3", "--out", str(out), "--json", "--hidden", "3"]) == 0
    kinds = [r["kind"] for r in json.loads(capsys.readouterr().out)["comparison"]["table"]]
    assert kinds == list(SURROGATES) and "toy-rsm" in kinds


# -- a toy stage ------------------------------------------------------------------------------
def _toy_run(ctx):
    t = ctx.result("targets")
    ctx.folder.write_json("toy.json", {"load_N": t.values["crushing_load_N"]})
    return _toy_load(ctx.folder)


def _toy_load(folder):
    return folder.json("toy.json", required=folder.strict)


def _toy_section(ctx):
    from bondcal.report.html import Section

    sec = Section("toy", "Toy stage")
    doc = ctx.results.result("toy")
    sec.add(f"<p>toy load {doc['load_N'] if doc else '—'} N</p>")
    return sec


@pytest.fixture
def toy_stage():
    register_stage(Stage("toy", run=_toy_run, load=_toy_load, needs=("targets",), config=("target",),
                         sections=(ReportSection("toy", "Toy stage", _toy_section),)), after="targets")
    yield
    unregister_stage("toy")


def test_toy_stage_is_in_the_pipeline_the_report_stage_and_the_report(tmp_path, toy_stage):
    from bondcal.report import build_report
    from bondcal.report.build import section_ids
    from bondcal.study import Study
    from bondcal.study.results import StudyResults

    assert stages_mod.STAGES[:2] == ("targets", "toy") and pipeline()[-1].name == "report"
    assert "toy" in pipeline()[-1].needs  # the report needs every stage before it
    assert section_ids()[:4] == ("summary", "targets", "model", "toy")
    p = write_study(tmp_path / "s")
    study = Study.from_toml(p)
    assert study.stages[:2] == ("targets", "toy")
    summary = study.run(until="toy")
    assert summary["stages"] == {"targets": "done", "toy": "done"}
    assert StudyResults(tmp_path / "s").result("toy") == {"load_N": 58.668}
    html = build_report(tmp_path / "s").read_text()
    assert '<section id="toy"' in html and "toy load 58.668 N" in html


def test_builtin_pipeline_sections_and_report_needs_as_before():
    from bondcal.report.build import section_ids
    from bondcal.report.sections import method_sections

    assert stages_mod.STAGES == ("targets", "screening", "ascent", "factorial", "surrogate", "inverse", "verification",
                      "sequential", "uncertainty", "report")
    assert pipeline()[-1].needs == stages_mod.STAGES[:-1]
    assert section_ids() == ("summary", "targets", "model", "screening", "ascent", "factorial", "surrogate",
                             "inverse", "sequential", "calibrated", "uncertainty", "runlog")
    assert method_sections() == {
        "screening": ("Plackett-Burman screening", ("screening",)),
        "ascent": ("Steepest ascent", ("ascent",)),
        "factorial": ("Full factorial", ("factorial",)),
        "surrogate": ("Surrogate model (PSO-BP network)", ("surrogate",)),
        "inverse": ("Inverse calibration and DEM verification", ("inverse", "verification")),
        "sequential": ("Sequential calibration", ("sequential",)),
    }


def test_registering_twice_or_out_of_order_is_refused(toy_stage):
    with pytest.raises(ValueError, match="registered already"):
        register_design("pb", lambda factors, **_: None)
    with pytest.raises(ValueError, match="registered already"):
        register_surrogate("rsm", QuadraticRSM)
    with pytest.raises(ValueError, match="registered already"):
        register_stage(Stage("toy", run=_toy_run, load=_toy_load))
    with pytest.raises(ValueError, match="needs"):
        register_stage(Stage("early", run=_toy_run, load=_toy_load, needs=("factorial",)), before="screening")
    assert "early" not in stages_mod.STAGES


# -- entry points ---------------------------------------------------------------------------
def test_installed_packages_register_design_and_surrogate_kinds(tmp_path, monkeypatch):
    (tmp_path / "fake_kinds.py").write_text(
        "from bondcal.doe.designs import build_latin_hypercube\n"
        "from bondcal.surrogate.baselines import QuadraticRSM\n\n"
        "class FakeRSM(QuadraticRSM):\n    kind = 'fake-rsm'\n\n"
        "def build(factors, **options):\n    return build_latin_hypercube(factors, **options)\n")
    info = tmp_path / "fake_kinds-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-kinds\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[bondcal.designs]\nfake-lhs = fake_kinds:build\n\n"
                                           "[bondcal.surrogates]\nfake-rsm = fake_kinds:FakeRSM\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    DESIGNS.refresh()
    SURROGATES.refresh()
    try:
        assert "fake-lhs" in DESIGNS and "fake-rsm" in SURROGATES
        from bondcal.doe.designs import Factor

        assert DESIGNS["fake-lhs"].build([Factor("a", 0, 1)], runs=5, seed=1).n_runs == 5
        assert SURROGATES["fake-rsm"].cls.kind == "fake-rsm"
    finally:
        monkeypatch.undo()
        DESIGNS.refresh()
        SURROGATES.refresh()
    assert "fake-lhs" not in DESIGNS and "fake-rsm" not in SURROGATES
