"""Engines are found through the ``bondcal.engines`` entry points and made by one contract."""

import inspect
import json
import re
import subprocess
import sys
import textwrap

import pytest

from bondcal import engines
from bondcal.core.errors import ConfigError, EngineError
from bondcal.core.model import Model
from bondcal.engines import ENGINES, make_engine


def _fake_distribution(root, body: str, name: str = "fake-dem") -> None:
    """A distribution installed in ``root`` (as pip would) registering an engine ``name``."""
    (root / "fake_dem.py").write_text(textwrap.dedent(body))
    info = root / "fake_dem-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-dem\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[bondcal.engines]\n{name} = fake_dem:FakeEngine\n")


FAKE = """
    from bondcal.engines.analytic import AnalyticEngine

    class FakeEngine(AnalyticEngine):
        name = "fake-dem"
        version = "9"
        OPTIONS = AnalyticEngine.OPTIONS + ("scale",)

        def __init__(self, *, scale: float = 1.0, workers=None, progress=False, **options):
            super().__init__(workers=workers, progress=progress, **options)
            self.scale = scale
            self.workers = workers
"""


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """Install a fake engine distribution for the duration of a test."""
    def install(body: str = FAKE, name: str = "fake-dem"):
        _fake_distribution(tmp_path, body, name)
        monkeypatch.syspath_prepend(str(tmp_path))
        ENGINES.refresh()

    yield install
    sys.modules.pop("fake_dem", None)
    monkeypatch.undo()
    ENGINES.refresh()


def test_bondcal_registers_its_engines_as_entry_points():
    assert {"builtin", "analytic", "yade", "external", "command"} <= set(ENGINES)
    for name in ("builtin", "analytic", "external", "command"):
        assert engines.engine_class(name).name == name


@pytest.mark.parametrize("name", ["builtin", "analytic", "yade", "external", "command"])
def test_options_are_the_keyword_arguments_of_the_constructor(name):
    cls = engines.engine_class(name)
    params = inspect.signature(cls.__init__).parameters
    keywords = [p for p, v in params.items() if v.kind is inspect.Parameter.KEYWORD_ONLY]
    assert set(keywords) == set(cls.OPTIONS) | {"workers", "progress"}
    assert isinstance(cls.simulates, bool)


def test_a_pip_installed_engine_is_found_and_made(installed):
    installed()
    assert "fake-dem" in ENGINES
    eng = make_engine("fake-dem", {"scale": 2.0, "n_samples": 50}, workers=3)
    assert (eng.name, eng.scale, eng.n_samples, eng.workers) == ("fake-dem", 2.0, 50, 3)
    (res,) = eng.evaluate(Model(), [{"bond.radius": 2.1e-4}])
    assert res.ok and res.travel_m.size == 50


def test_a_new_process_sees_an_installed_engine(tmp_path):
    _fake_distribution(tmp_path, FAKE)
    code = "from bondcal.engines import ENGINES, make_engine; print(sorted(ENGINES)); make_engine('fake-dem')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(tmp_path), "PATH": ""}).stdout
    assert "fake-dem" in json.loads(out.replace("'", '"'))


def test_unknown_option_is_one_line_with_the_nearest_key(installed):
    installed()
    with pytest.raises(ConfigError, match=r"Unknown key 'scael' in study.toml \[engine\] for engine 'fake-dem'\. "
                                          r"Did you mean 'scale'\? Valid keys: .*n_samples.*scale"):
        make_engine("fake-dem", {"scael": 1}, where="study.toml [engine]")
    with pytest.raises(ConfigError, match="Valid keys: none"):
        make_engine("builtin", {"workers": 2})  # workers is the executors' to give, not an option


def test_unknown_engine_names_the_nearest(installed):
    installed()
    with pytest.raises(ConfigError, match="Did you mean 'fake-dem'"):
        make_engine("fake-dme")


def test_broken_or_foreign_entry_points_are_one_line(installed):
    installed("raise ImportError('no module named dem_core')\n")
    with pytest.raises(EngineError, match=r"engine 'fake-dem' \(fake_dem:FakeEngine\) cannot be loaded: "
                                          r"no module named dem_core"):
        make_engine("fake-dem")


def test_an_entry_point_that_is_not_an_engine_is_refused(installed):
    installed("class FakeEngine:\n    name = 'fake-dem'\n")
    with pytest.raises(EngineError, match="not an engine class.*version, OPTIONS, evaluate, settings_key"):
        make_engine("fake-dem")


@pytest.mark.slow
def test_a_study_stage_runs_on_a_pip_installed_engine(tmp_path):
    """A new process with the fake distribution on its path: `[engine] name` takes it, options and all."""
    from bondcal.cli import main
    from bondcal.study.store import Store

    _fake_distribution(tmp_path, FAKE)
    d = tmp_path / "study"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    toml = d / "study.toml"
    toml.write_text(toml.read_text().replace('name = "builtin"', 'name = "fake-dem"\nscale = 3.0\nn_samples = 40'))
    env = {"PYTHONPATH": str(tmp_path), "PATH": "", "HOME": str(tmp_path)}
    argv = [sys.executable, "-m", "bondcal", "run", str(toml), "--until", "screening", "--no-progress"]
    # the profile's EDEM-equivalent [model] means nothing to the (analytic) fake engine: refused
    done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 2 and "'fake-dem' engine" in done.stderr and done.stderr.count("\n") == 1
    toml.write_text(re.sub(r"(?ms)^\[model\]\n.*?(?=^\[)", "", toml.read_text()))
    done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    with Store.open(d, readonly=True) as store:
        assert store.counts("screening") == {"ok": 12}
    toml.write_text(toml.read_text().replace("scale = 3.0", "scael = 3.0"))
    done = subprocess.run([sys.executable, "-m", "bondcal", "run", str(toml), "--no-progress"],
                          capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 2 and "Did you mean 'scale'?" in done.stderr and done.stderr.count("\n") == 1


@pytest.mark.parametrize("opts,match", [
    ({"n_samples": 10**11}, r"'n_samples' .* range \[10, 100000\]"),  # was a 559 GiB MemoryError at the first point
    ({"delay_s": 1e9}, r"'delay_s' .* range \[0, 3600\] s"),  # slept 31 years per point
])
def test_analytic_options_that_would_exhaust_memory_or_time_are_refused(opts, match):
    with pytest.raises(ConfigError, match=match):
        make_engine("analytic", opts)
