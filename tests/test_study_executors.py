"""Executors: local chunks and a real Dask LocalCluster store identical results."""

import pandas as pd
import pytest

from bondcal.core.errors import ConfigError
from bondcal.core.parameters import resolve
from bondcal.study.executors import DaskExecutor, LocalExecutor, make_executor
from bondcal.study.store import Store, settings_hash

MODEL = resolve()
POINTS = [{"bond.radius": 1.6e-4 + i * 2e-6, "bond.shear_stiffness_per_area": 1.3e10 + i * 1e8} for i in range(23)]


def _campaign(d, executor):
    with Store.open(d) as s:
        s.plan("factorial", POINTS, settings_hash({"engine": "analytic"}, MODEL))
        stats = executor.run(s, MODEL, s.pending("factorial"))
        assert stats.n_runs == len(POINTS) and not s.pending("factorial")
        return s.runs("factorial").drop(columns="wall_s")


def test_chunking_and_workers_do_not_change_results(tmp_path):
    a = _campaign(tmp_path / "a", LocalExecutor("analytic", workers=1, chunk_size=1))
    b = _campaign(tmp_path / "b", LocalExecutor("analytic", workers=2, chunk_size=7))
    pd.testing.assert_frame_equal(a, b)


def test_dask_local_cluster_matches_local(tmp_path):
    local = _campaign(tmp_path / "local", LocalExecutor("analytic", chunk_size=4))
    ex = DaskExecutor("analytic", address="dask", workers=2, chunk_size=3)
    try:
        assert len(ex.client.scheduler_info()["workers"]) == 2
        assert all(addr.startswith("tcp://127.0.0.1") for addr in ex.client.scheduler_info()["workers"])
        dask = _campaign(tmp_path / "dask", ex)
        # each worker was warmed once before the campaign (the analytic engine has no warmup: "")
        assert ex.warmed == dict.fromkeys(ex.client.scheduler_info()["workers"], "")
    finally:
        ex.close()
    pd.testing.assert_frame_equal(local, dask)


def test_warm_engine_calls_the_engines_warmup(monkeypatch):
    from bondcal.engines.builtin import BuiltinEngine
    from bondcal.study import executors

    monkeypatch.setattr(BuiltinEngine, "warmup", lambda self: "warmed")
    monkeypatch.setattr(executors, "_ENGINES", {})
    assert executors.warm_engine("builtin", {}) == "warmed"
    assert executors.warm_engine("analytic", {}) == ""
    assert len(executors._ENGINES) == 2  # the engines evaluate_chunk then reuses


def test_interrupted_chunk_is_released(tmp_path):
    class Boom(LocalExecutor):
        calls = 0

        def __init__(self):
            super().__init__("analytic", chunk_size=5)
            inner = self.engine.evaluate

            def evaluate(model, points):
                Boom.calls += 1
                if Boom.calls == 3:
                    raise KeyboardInterrupt
                return inner(model, points)

            self.engine.evaluate = evaluate

    with Store.open(tmp_path) as s:
        s.plan("factorial", POINTS, "h")
        with pytest.raises(KeyboardInterrupt):
            Boom().run(s, MODEL, s.pending("factorial"))
        assert s.counts("factorial") == {"ok": 10, "pending": 13}


def test_bad_executor_name():
    with pytest.raises(ConfigError, match="dusk"):
        make_executor("dusk", "analytic")
