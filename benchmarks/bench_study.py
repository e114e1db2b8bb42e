"""Benchmark of the study machinery: store overhead, Dask against local, a whole study.

    python benchmarks/bench_study.py            # paper-size study with the builtin engine (minutes)
    python benchmarks/bench_study.py --quick    # short: small campaigns, whole study on the analytic engine

Prints one line per figure:

* store overhead per run (plan + mark running + record with curves, chunks of 4), ms;
* the factorial campaign on the local executor (engine over all cores) and on a 2-worker Dask
  ``LocalCluster`` (1 thread each), wall seconds and their ratio (issue 5: within 1.3x);
* the paper-size study (12 + 5 + 256 + 5 runs) end to end: wall seconds per stage and in all
  (issue 5: < 15 min on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import tempfile
import time
from pathlib import Path


def store_overhead(n: int = 500) -> float:
    """Mean seconds of store work per run."""
    from bondcal.core.parameters import resolve
    from bondcal.engines.analytic import AnalyticEngine
    from bondcal.study.store import Store, settings_hash

    model, engine = resolve(), AnalyticEngine()
    points = [{"bond.radius": 1.5e-4 + i * 1e-7} for i in range(n)]
    results = engine.evaluate(model, points)
    with tempfile.TemporaryDirectory() as d:
        with Store.open(d) as s:
            t0 = time.perf_counter()
            plan = s.plan("factorial", points, settings_hash(engine.settings_key(model), model))
            for i in range(0, n, 4):
                keys = [p.run_key for p in plan[i:i + 4]]
                s.mark_running(keys)
                s.record(list(zip(keys, results[i:i + 4])))
            return (time.perf_counter() - t0) / n


def _factorial_points(levels: int):
    import numpy as np

    grid = {"bond.normal_stiffness_per_area": np.linspace(8e9, 1.04e10, levels),
            "bond.shear_stiffness_per_area": np.linspace(1.12e10, 1.6e10, levels),
            "bond.critical_shear_stress": np.linspace(1e6, 1.3e6, levels),
            "bond.radius": np.linspace(0.18e-3, 0.21e-3, levels)}
    mesh = np.meshgrid(*grid.values(), indexing="ij")
    return [dict(zip(grid, map(float, row))) for row in np.column_stack([m.ravel() for m in mesh])]


def dask_vs_local(engine: str, levels: int, options: dict) -> tuple[float, float, int]:
    """Wall seconds of one factorial campaign, local then Dask (fresh stores)."""
    from bondcal.core.parameters import resolve
    from bondcal.study.executors import DaskExecutor, LocalExecutor
    from bondcal.study.store import Store

    model = resolve()
    points = _factorial_points(levels)
    walls = []
    for make in (lambda: LocalExecutor(engine, options, workers=2),
                 lambda: DaskExecutor(engine, options, address="dask", workers=2)):
        ex = make()
        try:
            with tempfile.TemporaryDirectory() as d, Store.open(d) as s:
                # warm-up outside the timing (numba compile / cached code loaded on each worker)
                s.plan("warmup", [{"bond.radius": 0.15e-3}, {"bond.radius": 0.151e-3}], "bench")
                ex.run(s, model, s.pending("warmup"))
                s.plan("factorial", points, "bench")
                t0 = time.perf_counter()
                ex.run(s, model, s.pending("factorial"))
                walls.append(time.perf_counter() - t0)
        finally:
            ex.close()
    return walls[0], walls[1], len(points)


def whole_study(profile: str, engine: str) -> dict:
    """Run ``bondcal init --profile PROFILE`` + the whole study; stage wall times from log.jsonl."""
    from bondcal.report import build_report
    from bondcal.study import Study
    from bondcal.study.template import write_study

    d = Path(tempfile.mkdtemp(prefix=f"bench-{profile}-"))
    try:
        cfg = write_study(d, profile)
        if engine != "builtin":  # without the built-in engine's granule, which other engines refuse
            text = cfg.read_text().replace('name = "builtin"', f'name = "{engine}"')
            cfg.write_text(re.sub(r"(?ms)^\[model\]\n.*?(?=^\[)", "", text))
        study = Study.from_toml(cfg, report=build_report)  # the report is the last stage, as in `bondcal run`
        t0 = time.perf_counter()
        study.run(progress=False)
        total = time.perf_counter() - t0
        stages = {}
        for line in (d / "log.jsonl").read_text().splitlines():
            e = json.loads(line)
            if e["event"] == "stage-done":
                stages[e["stage"]] = e["wall_s"]
        runs = sum(study.status()["all_runs"].values())
        best = json.loads((d / "stages/verification/best.json").read_text())
        return {"total_s": total, "stages": stages, "runs": runs, "best_error": best["rel_error_weighted"]}
    finally:
        shutil.rmtree(d, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run (CI): small campaigns, analytic engine for the study")
    ap.add_argument("--engine", default=None, help="engine of the campaigns (default builtin, analytic with --quick)")
    args = ap.parse_args()
    engine = args.engine or ("analytic" if args.quick else "builtin")
    print(f"bench_study: {os.cpu_count()} cores, engine {engine}{' (quick)' if args.quick else ''}")

    per_run = store_overhead(200 if args.quick else 1000)
    print(f"store overhead per run: {per_run * 1e3:.2f} ms (target < 5 ms)")

    levels = 2 if args.quick else 4
    opts = {"delay_s": 0.02} if engine == "analytic" else {}
    local, dask, n = dask_vs_local(engine, levels, opts)
    print(f"factorial {n} runs: local {local:.1f} s, dask 2 workers {dask:.1f} s, ratio {dask / local:.2f} (target <= 1.3)")

    profile = "paper"
    res = whole_study(profile, engine if not args.quick else "analytic")
    stages = ", ".join(f"{k} {v:.1f}" for k, v in res["stages"].items())
    print(f"{profile} study end to end ({res['runs']} stored runs, engine "
          f"{engine if not args.quick else 'analytic'}): {res['total_s']:.1f} s (target < 900 s); "
          f"stages [s]: {stages}; best weighted relative error {100 * res['best_error']:.2f} %")


if __name__ == "__main__":
    main()
