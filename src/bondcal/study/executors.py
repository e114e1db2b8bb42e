"""Executors: run a campaign of planned points and stream the results into the store.

A campaign is cut into chunks; each chunk is marked ``running``, simulated, and its results are
stored in one transaction the moment it finishes, so an interruption loses at most the chunks in
flight (which are queued again on the next run). Only this coordinating process writes to the
store; the work itself is a pure function ``(engine name, options, model, points) -> results``
(:func:`evaluate_chunk`), which is what Dask ships to its workers.

* :class:`LocalExecutor` calls the engine in this process; the built-in engine spreads each chunk
  over all cores itself.
* :class:`DaskExecutor` submits chunks to a ``dask.distributed`` cluster — a ``LocalCluster``
  bound to 127.0.0.1 (``"dask"``) or an existing scheduler (``"dask://HOST:PORT"``) — and stores
  futures as they complete; a campaign whose scheduler is lost, or has had no worker for
  ``DaskExecutor.worker_wait_s`` (60 s), stops with one line naming the address, what came back stored.

Engines are deterministic, so the same points give the same stored numbers whichever executor or
chunking is used.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from .. import engines
from ..core.errors import BondcalError, ConfigError, EngineError
from ..core.model import Model
from ..core.results import RunResult
from .store import PlannedRun, Store

_ENGINES: dict[str, Any] = {}  # per-process engine cache (Dask workers build each engine once)


def make_engine(name: str, options: dict[str, Any] | None = None, where: str = "[engine]", *,
                workers: int | None = None):
    """:func:`bondcal.engines.make_engine` (the engine's options checked against its ``OPTIONS``)."""
    return engines.make_engine(name, options, workers=workers, where=where)


def local_workers(workers: int | None) -> int:
    """The cores :class:`LocalExecutor` gives its engine: ``workers``, else all the machine has."""
    return int(workers or os.cpu_count() or 1)


def evaluate_chunk(engine_name: str, options: dict[str, Any], model: dict[str, Any],
                   points: list[dict[str, Any]], workers: int = 1) -> list[RunResult]:
    """Simulate ``points`` with a (cached) engine: the pure function Dask workers run.

    ``model`` is the coordinator's :class:`~bondcal.core.model.Model` (validated there, and
    trusted as it arrives: the engine does not validate it again) or a plain dict (validated by
    the engine).
    """
    cache_key = f"{engine_name}/{workers}" + json.dumps(options, sort_keys=True, default=str)
    engine = _ENGINES.get(cache_key)
    if engine is None:
        engine = _ENGINES[cache_key] = make_engine(engine_name, options, workers=workers)
    return evaluate_safely(engine, engine_name, model, points)


def warm_engine(engine_name: str, options: dict[str, Any], workers: int = 1) -> str:
    """Build the (cached) engine of :func:`evaluate_chunk` and call its ``warmup()``, if it has one.

    Run once on each Dask worker before a campaign, so that the first chunks do not pay the
    compilation (the built-in engine's numba kernels, compiled or loaded from the on-disk cache
    shared by the processes of one install). Returns the engine's one-line account ("" if none).
    """
    cache_key = f"{engine_name}/{workers}" + json.dumps(options, sort_keys=True, default=str)
    engine = _ENGINES.get(cache_key)
    if engine is None:
        engine = _ENGINES[cache_key] = make_engine(engine_name, options, workers=workers)
    warmup = getattr(engine, "warmup", None)
    return str(warmup() or "") if callable(warmup) else ""


#: Exceptions of one point that make that point ``failed`` instead of stopping the campaign.
POINT_ERRORS = (BondcalError, MemoryError, ArithmeticError, ValueError, IndexError)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    text = text if isinstance(exc, BondcalError) else f"{type(exc).__name__}: {text}".rstrip(": ")
    return text[:300]


def evaluate_safely(engine, engine_name: str, model: dict[str, Any], points: list[dict[str, Any]]) -> list[RunResult]:
    """``engine.evaluate(model, points)``, where one failing point never stops the others.

    Engines report a point that fails as a ``failed`` result; when a chunk raises instead
    (:data:`POINT_ERRORS`: an allocation, a value error...), its points are simulated one by one
    and each point that raises on its own is ``failed`` with the one-line reason. When every point
    raises, the problem concerns them all (the base model, the program): it is raised as one line.
    """
    try:
        return engine.evaluate(model, points)
    except POINT_ERRORS as exc:
        first = exc
    results: list[RunResult] = []
    errors: list[BaseException] = []
    for pt in points if len(points) > 1 else []:
        try:
            results.extend(engine.evaluate(model, [pt]))
        except POINT_ERRORS as exc:
            errors.append(exc)
            results.append(RunResult(point=pt, status="failed", message=_one_line(exc),
                                     diagnostics={"engine": engine_name}))
    if len(errors) == len(points) or not points or len(points) == 1:
        if isinstance(first, BondcalError):
            raise first
        if len(points) == 1:
            return [RunResult(point=points[0], status="failed", message=_one_line(first),
                              diagnostics={"engine": engine_name})]
        raise EngineError(f"Engine '{engine_name}' failed on every point of a chunk ({_one_line(first)}).") from None
    return results


class _NoWorker(Exception):
    """The Dask scheduler has had no worker for too long."""


@dataclass
class CampaignStats:
    """What an executor did."""

    n_runs: int = 0
    n_chunks: int = 0
    wall_s: float = 0.0
    statuses: dict[str, int] = field(default_factory=dict)

    def add(self, results: Sequence[RunResult]) -> None:
        self.n_runs += len(results)
        self.n_chunks += 1
        for r in results:
            self.statuses[r.status] = self.statuses.get(r.status, 0) + 1


def _chunks(todo: Sequence[PlannedRun], size: int) -> list[list[PlannedRun]]:
    return [list(todo[i:i + size]) for i in range(0, len(todo), size)]


def _check_results(chunk: list[PlannedRun], results: list[RunResult], engine: str) -> list[tuple[str, RunResult]]:
    if len(results) != len(chunk):
        raise EngineError(f"Engine '{engine}' returned {len(results)} results for {len(chunk)} points.")
    return [(p.run_key, r) for p, r in zip(chunk, results)]


class _Progress:
    """A rich progress bar with ETA on stderr, plain lines (``enabled == "lines"``: stderr is a file
    or a pipe, e.g. a batch job's log), or nothing."""

    def __init__(self, enabled: bool | str, label: str, total: int):
        self.bar = None
        self.lines = None
        if enabled == "lines" and total:
            self.lines = _ProgressLines(label, total)
        elif enabled and total:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                console=Console(stderr=True), transient=False)
            self.bar.start()
            self.task = self.bar.add_task(label, total=total)

    def advance(self, n: int) -> None:
        if self.bar is not None:
            self.bar.advance(self.task, n)
        if self.lines is not None:
            self.lines.advance(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
        if self.lines is not None:
            self.lines.close()


class _ProgressLines:
    """One line on stderr at the start, at each further tenth of the runs or minute, and at the end."""

    def __init__(self, label: str, total: int):
        self.label, self.total, self.done = label, total, 0
        self.t0 = self.last_t = time.monotonic()
        self.last_tenth = 0
        self._say(f"{label}: {total} run(s) to simulate")

    def _say(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def advance(self, n: int) -> None:
        self.done += n
        now = time.monotonic()
        tenth = 10 * self.done // self.total
        if self.done < self.total and (tenth > self.last_tenth or now - self.last_t >= 60.0):
            el = now - self.t0
            left = el / self.done * (self.total - self.done)
            self._say(f"{self.label}: {self.done}/{self.total} runs, {el:.0f} s, about {left:.0f} s left")
            self.last_tenth, self.last_t = tenth, now

    def close(self) -> None:
        self._say(f"{self.label}: {self.done}/{self.total} runs in {time.monotonic() - self.t0:.0f} s")


class LocalExecutor:
    """Run chunks in this process (the engine may use all cores for each chunk).

    Parameters
    ----------
    engine_name : str
    engine_options : dict
        The engine's options (``[engine]`` keys besides ``name``).
    workers : int, optional
        Cores for the engine (default: all), passed to it as ``workers``.
    chunk_size : int, optional
        Points stored together (default: 2 x workers).
    progress : bool
        Show a progress bar with ETA on stderr.
    engine : Engine, optional
        The engine, already built from ``engine_name`` and ``engine_options`` with
        ``workers=local_workers(workers)`` (a study's :class:`~bondcal.study.campaign.Campaigns`
        builds it once); default: built here.
    """

    name = "local"

    def __init__(self, engine_name: str, engine_options: dict[str, Any] | None = None, *,
                 workers: int | None = None, chunk_size: int | None = None, progress: bool = False,
                 engine=None):
        self.workers = local_workers(workers)
        self.chunk_size = int(chunk_size or 2 * self.workers)
        self.engine_name = engine_name
        self.engine_options = dict(engine_options or {})
        self.engine = engine if engine is not None else make_engine(engine_name, self.engine_options,
                                                                    workers=self.workers)
        self.progress = progress

    def run(self, store: Store, model: dict[str, Any], todo: Sequence[PlannedRun], label: str = "runs",
            on_chunk: Callable[[int], None] | None = None) -> CampaignStats:
        """Simulate ``todo`` chunk by chunk, storing each chunk as it finishes."""
        stats = CampaignStats()
        t0 = time.perf_counter()
        bar = _Progress(self.progress, label, len(todo))
        try:
            for chunk in _chunks(todo, self.chunk_size):
                keys = [p.run_key for p in chunk]
                store.mark_running(keys)
                try:
                    results = evaluate_safely(self.engine, self.engine_name, model, [p.point for p in chunk])
                except BaseException:
                    store.release(keys)
                    raise
                store.record(_check_results(chunk, results, self.engine_name))
                stats.add(results)
                bar.advance(len(chunk))
                if on_chunk:
                    on_chunk(stats.n_runs)
        finally:
            bar.close()
        stats.wall_s = time.perf_counter() - t0
        return stats

    def close(self) -> None:
        pass


class DaskExecutor:
    """Run chunks on a Dask cluster and store futures as they complete.

    Parameters
    ----------
    address : str
        ``"dask"`` starts a ``LocalCluster(host="127.0.0.1", n_workers=workers,
        threads_per_worker=1, processes=True)``; ``"dask://HOST:PORT"`` (or ``tcp://``) joins an
        existing scheduler.
    workers : int, optional
        Workers of the local cluster (default 2); ignored when joining a scheduler.
    chunk_size : int, optional
        Points per task (default 2).
    warm : bool
        Warm every worker once before the first campaign (:func:`warm_engine`, one task pinned to
        each worker); ``warmed`` then maps each worker's address to the engine's account.
    engine : Engine, optional
        The engine already built here from ``engine_name`` and ``engine_options`` (its options
        are valid then); default: one is built here to check them, not on a worker.
    """

    name = "dask"
    #: Seconds to wait for a scheduler named by ``dask://HOST:PORT`` before the one-line error.
    connect_timeout_s = 10.0

    def __init__(self, engine_name: str, engine_options: dict[str, Any] | None = None, *,
                 address: str = "dask", workers: int | None = None, chunk_size: int | None = None,
                 progress: bool = False, warm: bool = True, engine=None):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - dask is a dependency
            raise EngineError("The Dask executor needs dask.distributed: pip install 'dask[distributed]'.") from None
        self.engine_name = engine_name
        self.engine_options = dict(engine_options or {})
        self.address = address
        if engine is None:
            make_engine(engine_name, self.engine_options, workers=1)  # validate the options here, not on a worker
        self.chunk_size = int(chunk_size or 2)
        self.progress = progress
        self.cluster = None
        if address == "dask":
            self.workers = int(workers or 2)
            # dashboard_address=None still binds the scheduler's HTTP server to 8787, warning on the terminal
            # when another cluster holds that port; ":0" takes a free one, silently
            self.cluster = LocalCluster(host="127.0.0.1", n_workers=self.workers, threads_per_worker=1,
                                        processes=True, dashboard_address=":0")
            self.client = Client(self.cluster)
        else:
            import logging

            # a scheduler lost mid-campaign: the client logs each reconnection try as a traceback on
            # the terminal; the campaign's own line says what happened and what was stored
            logging.getLogger("distributed.client").setLevel(logging.CRITICAL)
            target = "tcp://" + address.split("://", 1)[1]
            try:
                self.client = Client(target, timeout=f"{self.connect_timeout_s}s")
            except (OSError, TimeoutError) as exc:
                raise EngineError(f"executor {address} (--executor or [executor] name): cannot reach the Dask scheduler "
                                  f"({exc}).") from None
            self.workers = len(self.client.scheduler_info().get("workers", {})) or 1
        self.warm = warm
        self.warmed: dict[str, str] = {}

    def warm_workers(self) -> dict[str, str]:
        """Warm each worker not warmed yet by this executor (a task pinned to it); their accounts.

        One worker per host goes first and the others of that host follow: processes of one
        install share numba's on-disk cache, so only the first compiles and the rest load its
        result instead of compiling the same kernels side by side. Engine errors on a worker
        surface here, before any point is marked running.
        """
        from dask.distributed import wait

        todo = [a for a in self.client.scheduler_info().get("workers", {}) if a not in self.warmed]
        first: dict[str, str] = {}
        for a in todo:
            first.setdefault(a.rsplit(":", 1)[0], a)
        for wave in (list(first.values()), [a for a in todo if a not in first.values()]):
            futures = {self.client.submit(warm_engine, self.engine_name, self.engine_options, workers=[a],
                                          allow_other_workers=False, pure=False,
                                          key=f"bondcal-warm-{a}-{time.time_ns()}"): a for a in wave}
            wait(list(futures))
            for fut, a in futures.items():
                self.warmed[a] = fut.result()
        return self.warmed

    def run(self, store: Store, model: dict[str, Any], todo: Sequence[PlannedRun], label: str = "runs",
            on_chunk: Callable[[int], None] | None = None) -> CampaignStats:
        """Submit every chunk; store each as its future completes."""
        stats = CampaignStats()
        t0 = time.perf_counter()
        if self.warm and todo:
            self.warm_workers()
        bar = _Progress(self.progress, label, len(todo))
        chunks = _chunks(todo, self.chunk_size)
        store.mark_running([p.run_key for p in todo])
        # small: shipped with each task (scattering a dict would scatter its values); a Model travels as
        # one (Dask's own transport of this in-memory object), so the workers trust it instead of
        # validating it again for every chunk
        model = model if isinstance(model, Model) else dict(model)
        if self.engine_name == "builtin" and todo:
            from ..dem import announce_compilation, kernels

            # the workers compile what numba has not cached beside the kernels (a fresh clone): say so here,
            # once, since a worker's stderr is not the user's
            announce_compilation(kernels.compress_point)
        futures = {}
        for i, chunk in enumerate(chunks):
            fut = self.client.submit(evaluate_chunk, self.engine_name, self.engine_options, model,
                                     [p.point for p in chunk], pure=False, key=f"bondcal-{label}-{i}-{time.time_ns()}")
            futures[fut] = chunk
        done_keys: set[str] = set()

        def store_chunk(fut, results) -> None:
            chunk = futures[fut]
            store.record(_check_results(chunk, results, self.engine_name))
            done_keys.update(p.run_key for p in chunk)
            stats.add(results)
            store.heartbeat()
            bar.advance(len(chunk))
            if on_chunk:
                on_chunk(stats.n_runs)

        try:
            self._collect(futures, store_chunk)
        except BondcalError:
            self._stop(futures, store, todo, done_keys)
            raise
        except Exception as exc:  # the cluster's, not the engine's: the scheduler gone, a worker killed...
            self._stop(futures, store, todo, done_keys)
            raise EngineError(self._lost_line(exc, len(done_keys), len(todo) - len(done_keys))) from None
        except BaseException:  # Ctrl-C, SIGTERM
            self._stop(futures, store, todo, done_keys)
            raise
        finally:
            bar.close()
        stats.wall_s = time.perf_counter() - t0
        return stats

    #: Seconds a campaign waits while the scheduler has no worker (none started yet, or every one
    #: died) before it stops with one line; the runs stored so far are kept.
    worker_wait_s = 60.0
    #: Seconds between two looks at the scheduler while no chunk completes.
    poll_s = 1.0

    def _collect(self, futures: dict, store_chunk: Callable) -> None:
        """Store each chunk as its future completes; raise :class:`EngineError` when the scheduler
        has had no worker for :attr:`worker_wait_s` (Dask itself would wait forever, silently)."""
        from dask.distributed import wait

        pending = set(futures)
        idle_since = None
        while pending:
            try:
                done, pending = wait(pending, timeout=self.poll_s, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            for fut in done:
                try:  # a finished task's result lives on its worker: killed, Dask computes it again
                    results = fut.result(timeout=max(self.poll_s, 5.0))
                except TimeoutError:
                    pending.add(fut)
                    continue
                store_chunk(fut, results)
            if done or self.client.nthreads():
                idle_since = None
                continue
            idle_since = idle_since or time.monotonic()
            if time.monotonic() - idle_since >= self.worker_wait_s:
                raise _NoWorker(f"the scheduler has had no worker for {self.worker_wait_s:g} s (start `dask worker "
                                f"{self.scheduler_address}`)")

    @property
    def scheduler_address(self) -> str:
        try:
            return str(self.client.scheduler.address)
        except Exception:  # noqa: BLE001 - a client that lost its scheduler
            return self.address

    def _lost_line(self, exc: BaseException, stored: int, left: int) -> str:
        import asyncio
        import concurrent.futures

        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        lost = (asyncio.CancelledError, concurrent.futures.CancelledError, OSError)  # FuturesCancelledError, CommClosedError
        if isinstance(exc, lost):
            why = f"the connection to the Dask scheduler was lost ({type(exc).__name__})"
        elif not isinstance(exc, _NoWorker):
            why = f"{type(exc).__name__}: {why}"[:300]
        where = self.address if self.cluster is None else f"dask (LocalCluster {self.scheduler_address})"
        return (f"executor {where}: the campaign stopped: {why}; {stored} run(s) of it stored, {left} queued again "
                f"for the next `bondcal run`.")

    @staticmethod
    def _stop(futures: dict, store: Store, todo: Sequence[PlannedRun], done_keys: set[str]) -> None:
        """Cancel what is in flight and put its runs back to pending (what came back is stored)."""
        for fut in futures:
            try:
                fut.cancel()
            except Exception:  # noqa: BLE001 - a client that lost its scheduler cannot cancel
                pass
        store.release([p.run_key for p in todo if p.run_key not in done_keys])

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_executor(name: str, engine_name: str, engine_options: dict[str, Any] | None = None, *,
                  workers: int | None = None, chunk_size: int | None = None, progress: bool = False,
                  engine=None):
    """``"local"``, ``"dask"`` or ``"dask://HOST:PORT"`` -> an executor.

    ``engine``: the engine the caller built already (:func:`executor_engine`), used instead of
    building another one.
    """
    if name == "local":
        return LocalExecutor(engine_name, engine_options, workers=workers, chunk_size=chunk_size, progress=progress,
                             engine=engine)
    if name == "dask" or "://" in name:
        return DaskExecutor(engine_name, engine_options, address=name, workers=workers, chunk_size=chunk_size,
                            progress=progress, engine=engine)
    raise ConfigError(f"Unknown executor {name!r}: use 'local', 'dask' or 'dask://HOST:PORT'.")


def executor_engine(name: str, engine_name: str, engine_options: dict[str, Any] | None = None, *,
                    workers: int | None = None, where: str = "[engine]"):
    """The engine of a campaign on executor ``name``, built once: the coordinator's (settings keys)
    and the one :func:`make_executor` uses with ``engine=`` (the local executor simulates with it,
    on ``local_workers(workers)`` cores; Dask's workers build their own)."""
    return make_engine(engine_name, engine_options, where, workers=local_workers(workers) if name == "local" else None)


def progress_default() -> bool:
    """Show progress bars when stderr is a terminal."""
    return sys.stderr.isatty()
