"""Fresh against warm Dask workers (issue 21, part 3): the first campaign of a new `dask worker`.

    python benchmarks/bench_warm.py                  # 12 default-granule runs, 1 worker process
    python benchmarks/bench_warm.py --nworkers 2     # two worker processes, one thread each
    python benchmarks/bench_warm.py --cold           # the workers get an empty NUMBA_CACHE_DIR
    python benchmarks/bench_warm.py --no-warm        # the executor does not warm the workers

Starts ``dask scheduler`` and ``dask worker`` as separate processes (as on a cluster), then times
the same 12-run campaign three times, each from connecting (``DaskExecutor``, which warms every
worker once) to the last stored result, into a fresh store:

* ``fresh``: the workers' first campaign (they import bondcal and compile the kernels or load
  them from numba's on-disk cache);
* ``warm 1``, ``warm 2``: the same campaign again on the same worker processes.

Prints the three wall times and fresh / mean(warm) (issue 21: within 1.5x). ``--cold`` measures a
worker whose cache is empty (a machine that never ran bondcal: it compiles). Wall seconds on a
shared machine are noisy: compare figures of one run of this script.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# Table 2's low and high levels of X1..X5 (SI): the paper profiles' screening box
from bondcal.study.template import PAPER_FACTORS as PB_RANGES  # noqa: E402


def campaign_points(n: int, seed: int = 21) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [{k: float(rng.uniform(lo, hi)) for k, (lo, hi) in PB_RANGES.items()} for _ in range(n)]


def _start_cluster(tmp: Path, nworkers: int, env: dict) -> tuple[str, list[subprocess.Popen]]:
    """A scheduler and ``nworkers`` worker processes (one thread each); returns its address."""
    dask = str(Path(sys.executable).with_name("dask"))
    sched_file = tmp / "scheduler.json"
    log = (tmp / "cluster.log").open("w")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], stdout=log, stderr=log, env=env)]
    t0 = time.time()
    while not sched_file.exists():
        if time.time() - t0 > 60:
            raise SystemExit(f"bench_warm: the scheduler did not start (see {tmp / 'cluster.log'})")
        time.sleep(0.2)
    time.sleep(0.5)
    address = json.loads(sched_file.read_text())["address"]
    procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", str(nworkers), "--nthreads", "1",
                                   "--no-dashboard", "--memory-limit", "0"], stdout=log, stderr=log, env=env))
    return address, procs


def _wait_workers(address: str, n: int) -> None:
    from dask.distributed import Client

    with Client(address, timeout="30s") as c:
        c.wait_for_workers(n, timeout=120)


def _campaign(address: str, points: list[dict], warm: bool) -> float:
    """Wall seconds from connecting to the last stored result of one campaign in a fresh store."""
    from bondcal.core.parameters import resolve
    from bondcal.study.executors import DaskExecutor
    from bondcal.study.store import Store

    model = resolve()
    with tempfile.TemporaryDirectory() as d, Store.open(d) as s:
        s.plan("bench", points, "bench")
        t0 = time.perf_counter()
        ex = DaskExecutor("builtin", {}, address="dask://" + address.split("://", 1)[1], warm=warm)
        try:
            stats = ex.run(s, model, s.pending("bench"))
        finally:
            ex.close()
        wall = time.perf_counter() - t0
    if stats.statuses.get("ok", 0) + stats.statuses.get("no-crush", 0) != len(points):
        raise SystemExit(f"bench_warm: unexpected statuses {stats.statuses}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=12, help="runs of the campaign (default 12)")
    ap.add_argument("--nworkers", type=int, default=1, help="dask worker processes, one thread each (default 1)")
    ap.add_argument("--cold", action="store_true", help="the workers start with an empty NUMBA_CACHE_DIR")
    ap.add_argument("--no-warm", action="store_true", help="the executor does not warm the workers (as before issue 21)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench-warm-"))
    env = dict(os.environ)
    if args.cold:
        env["NUMBA_CACHE_DIR"] = str(tmp / "numba-cache")
    points = campaign_points(args.runs)
    address, procs = _start_cluster(tmp, args.nworkers, env)
    try:
        _wait_workers(address, args.nworkers)
        walls = [_campaign(address, points, not args.no_warm) for _ in range(3)]
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        shutil.rmtree(tmp, ignore_errors=True)
    fresh, warm = walls[0], (walls[1] + walls[2]) / 2
    fig = {"runs": args.runs, "nworkers": args.nworkers, "cold_cache": args.cold, "executor_warms": not args.no_warm,
           "fresh_s": fresh, "warm_s": walls[1:], "ratio": fresh / warm}
    if args.json:
        print(json.dumps(fig))
        return
    print(f"bench_warm: {args.runs}-run campaign on {args.nworkers} fresh `dask worker` process(es), "
          f"{'empty' if args.cold else 'shared'} numba cache, executor warm-up {'on' if not args.no_warm else 'off'}")
    print(f"fresh {fresh:.1f} s, warm {walls[1]:.1f} s and {walls[2]:.1f} s: fresh / warm {fresh / warm:.2f} "
          f"(target <= 1.5)")


if __name__ == "__main__":
    main()
