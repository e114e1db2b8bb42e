"""Executors: local chunks and a real Dask LocalCluster store identical results."""

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


def test_one_engine_is_built_and_a_model_is_validated_once(monkeypatch):
    """The executor simulates with the engine it is given; a Model crosses to a Dask worker as a
    Model (cloudpickle, as Dask sends it) and is not validated there again."""
    import cloudpickle

    from bondcal.core import model as model_mod
    from bondcal.study import executors

    model = model_mod.Model({"bond.radius": 1.7e-4})
    engine = executors.executor_engine("local", "analytic", {}, workers=2)
    ex = make_executor("local", "analytic", {}, workers=2, engine=engine)
    assert ex.engine is engine and ex.workers == 2
    monkeypatch.setattr(executors, "_ENGINES", {})
    sent = cloudpickle.loads(cloudpickle.dumps(("analytic", {}, model, POINTS[:3])))
    assert type(sent[2]) is model_mod.Model

    def refuse(self, *a, **k):
        raise AssertionError("validated again on the worker")

    monkeypatch.setattr(model_mod.Model, "__init__", refuse)
    got = executors.evaluate_chunk(*sent)
    want = engine.evaluate(model, POINTS[:3])
    assert [(r.status, r.crushing_displacement_m, r.crushing_load_N) for r in got] == \
        [(r.status, r.crushing_displacement_m, r.crushing_load_N) for r in want]


def _scheduler(n_workers):
    from dask.distributed import LocalCluster

    return LocalCluster(host="127.0.0.1", n_workers=n_workers, threads_per_worker=1, processes=True,
                        dashboard_address=":0")


def test_a_scheduler_without_workers_stops_the_campaign_in_one_line(tmp_path):
    """Dask waits for a worker forever, silently: the campaign stops after ``worker_wait_s``,
    naming the address, with its runs queued again."""
    import threading

    from bondcal.core.errors import EngineError

    cluster = _scheduler(0)
    address = "dask://" + cluster.scheduler_address.split("://", 1)[1]
    ex = DaskExecutor("analytic", address=address, chunk_size=4)
    ex.worker_wait_s, ex.poll_s = 2.0, 0.2
    out = {}

    def campaign():
        with Store.open(tmp_path) as s:
            s.plan("factorial", POINTS, settings_hash({"engine": "analytic"}, MODEL))
            try:
                ex.run(s, MODEL, s.pending("factorial"))
            except EngineError as exc:
                out["error"] = str(exc)
            out["counts"] = s.counts("factorial")

    t = threading.Thread(target=campaign, daemon=True)
    try:
        t.start()
        t.join(60)
        assert not t.is_alive(), "the campaign waited for a worker with no end"
    finally:
        ex.close()
        cluster.close()
    assert address in out["error"] and "no worker for 2 s" in out["error"] and "\n" not in out["error"]
    assert out["counts"] == {"pending": len(POINTS)}


def test_a_scheduler_lost_mid_campaign_keeps_what_came_back(tmp_path):
    """The scheduler goes away after some chunks: those are stored, the rest queued again, and
    the error is one line naming the address (it was a FutureCancelledError traceback)."""
    from bondcal.core.errors import EngineError

    cluster = _scheduler(1)
    address = "dask://" + cluster.scheduler_address.split("://", 1)[1]
    ex = DaskExecutor("analytic", {"delay_s": 0.1}, address=address, chunk_size=2)
    seen = []

    def on_chunk(n):
        seen.append(n)
        if len(seen) == 2:
            cluster.close()  # the scheduler and its worker go away

    try:
        with Store.open(tmp_path) as s:
            s.plan("factorial", POINTS, settings_hash({"engine": "analytic", "delay_s": 0.1}, MODEL))
            with pytest.raises(EngineError) as err:
                ex.run(s, MODEL, s.pending("factorial"), on_chunk=on_chunk)
            counts = s.counts("factorial")
    finally:
        ex.close()
        cluster.close()
    line = str(err.value)
    assert address in line and "\n" not in line and f"{seen[-1]} run(s) of it stored" in line
    assert counts.get("ok") == seen[-1] and counts.get("ok", 0) + counts.get("pending", 0) == len(POINTS)


def test_a_scheduler_that_does_not_answer_is_one_line_naming_it(monkeypatch):
    from bondcal.core.errors import EngineError

    monkeypatch.setattr(DaskExecutor, "connect_timeout_s", 1.0)  # the same refusal, after 1 s instead of 10 s
    with pytest.raises(EngineError) as err:
        DaskExecutor("analytic", address="dask://127.0.0.1:1")
    line = str(err.value)
    assert line.startswith("executor dask://127.0.0.1:1 ") and "cannot reach the Dask scheduler" in line
    assert "\n" not in line


@settings(max_examples=15, deadline=None)
@given(port=st.one_of(st.integers(0, 0), st.integers(65536, 10**7)), scheme=st.sampled_from(["dask", "tcp"]))
def test_an_executor_port_no_scheduler_can_have_is_refused_at_load(tmp_path_factory, port, scheme):
    """executor.name = "dask://HOST:99999" passed load and was refused only after the 10 s connect
    timeout, as a scheduler that cannot be reached; now load (and --executor) names the port."""
    from bondcal.study.config import load, parse_executor

    from study_helpers import write_study

    name = f"{scheme}://127.0.0.1:{port}"
    p = write_study(tmp_path_factory.mktemp("ex"))
    p.write_text(p.read_text().replace('name = "local"', f'name = "{name}"'))
    with pytest.raises(ConfigError) as e:
        load(p)
    assert "executor.name" in str(e.value) and str(p) in str(e.value) and repr(name) in str(e.value)
    assert f"port {port}" in str(e.value)
    with pytest.raises(ConfigError, match="--executor .*port"):
        parse_executor(name)


@pytest.mark.parametrize("port", [1, 8786, 65535])
def test_an_executor_port_in_range_still_loads(tmp_path, port):
    from bondcal.study.config import load, parse_executor

    from study_helpers import write_study

    name = f"dask://127.0.0.1:{port}"
    p = write_study(tmp_path)
    p.write_text(p.read_text().replace('name = "local"', f'name = "{name}"'))
    assert load(p)["executor"]["name"] == name and parse_executor(name) == name
