"""Peak memory and time of the read-only commands on a large study (docs/report.md, Cost).

    python benchmarks/bench_report_scale.py --runs 100000 --store /tmp/big-study
    python benchmarks/bench_report_scale.py --runs 100000 --failed --store /tmp/big-failed

Makes the quick study (``bondcal init --profile quick``) on the analytic engine, then writes
``--runs`` more analytic runs into its store with the store's own API (``Store.plan`` as stage
``extra``, ``Store.record``; ``--failed``: stored ``failed`` with a message, no curve), once: a
``--store`` folder that already holds a store is reused as it is. Then runs each command
(``redraw``: ``report`` with every figure drawn, its ``figures/inputs.json`` removed first; then
``report`` again, which keeps the figures that are up to date; ``status``, ``export``,
``sensitivity``, ``advise``) on it in a process of its own and
prints one line per command: wall and CPU seconds and peak resident memory (``wait4``'s
``ru_maxrss``). ``advise`` stores the runs of its candidate tests (stages ``advise@<name>``), so
it runs last, and a store measured again after it holds them too. ``sensitivity`` is over the
report's 2000-run sample; every run's curve (``bondcal sensitivity DIR``) takes minutes.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMMANDS = {"redraw": ["report"], "report": ["report"], "status": ["status"], "export": ["export"],
            "sensitivity": ["sensitivity", "--max-runs", "2000"], "advise": ["advise"]}
CHUNK = 5000  # runs recorded per transaction while the store is made


def make_study(d: Path, runs: int, failed: bool) -> None:
    """The quick study on the analytic engine in ``d``, and ``runs`` more runs in its store."""
    import numpy as np

    from bondcal.core.results import RunResult
    from bondcal.engines.analytic import AnalyticEngine
    from bondcal.report import build_report
    from bondcal.study import Study
    from bondcal.study.config import load
    from bondcal.study.store import Store
    from bondcal.study.template import write_study

    cfg = write_study(d, "quick")
    text = cfg.read_text().replace('name = "builtin"', 'name = "analytic"')
    cfg.write_text(re.sub(r"(?ms)^\[model\]\n.*?(?=^\[)", "", text))  # the analytic engine has no granule
    Study.from_toml(cfg, report=build_report).run(progress=False)
    c = load(cfg)
    rng = np.random.default_rng(0)
    lo, hi = (np.array([b[i] for b in c.factors.values()]) for i in (0, 1))
    points = [dict(zip(c.factors, map(float, row))) for row in lo + rng.uniform(size=(runs, len(lo))) * (hi - lo)]
    engine = AnalyticEngine()
    real_fsync = os.fsync
    os.fsync = lambda fd: None  # 100,000 curve files: durability is not what is measured here
    try:
        with Store.open(d) as store:
            (sh,) = store._conn.execute("SELECT settings_hash FROM runs LIMIT 1").fetchone()
            planned = store.plan("extra", points, sh)
            for i in range(0, runs, CHUNK):
                part = planned[i:i + CHUNK]
                if failed:
                    results = [RunResult(point=p.point, status="failed", message=f"exit status 1 (run {p.run})")
                               for p in part]
                else:
                    results = engine.evaluate(c.model, [p.point for p in part])
                store.record([(p.run_key, r) for p, r in zip(part, results)])
    finally:
        os.fsync = real_fsync


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}


def measure(d: Path, args: list[str]) -> tuple[float, float, float, int]:
    """(wall s, CPU s, peak resident MB, exit status) of ``bondcal ARGS DIR`` in a process of its own."""
    env = _env()
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "bondcal", *args, str(d)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace").strip().splitlines()
    proc.stderr.close()
    if proc.returncode not in (0, 4) and err:
        print(f"  {' '.join(args)}: exit {proc.returncode}: {err[-1]}")
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024, proc.returncode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100_000, help="runs written into the quick study's store")
    ap.add_argument("--failed", action="store_true", help="store those runs as failed (no curve)")
    ap.add_argument("--store", type=Path, default=None,
                    help="study folder to make once and reuse (default: a temporary one, removed)")
    ap.add_argument("--commands", default=",".join(COMMANDS), help="comma-separated: " + ", ".join(COMMANDS))
    ap.add_argument("--make-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.make_only:
        make_study(args.store, args.runs, args.failed)
        return
    d = args.store or Path(tempfile.mkdtemp(prefix="bench-report-scale-")) / "study"
    try:
        if not (d / "store.sqlite").is_file():
            t0 = time.perf_counter()
            # in a process of its own: a child's peak resident memory counts its parent's at the fork
            subprocess.run([sys.executable, __file__, "--make-only", "--store", str(d), "--runs", str(args.runs)]
                           + ["--failed"] * args.failed, env=_env(), check=True)
            print(f"made {d}: quick study + {args.runs} {'failed' if args.failed else 'analytic'} runs "
                  f"in {time.perf_counter() - t0:.0f} s")
        print(f"bench_report_scale: {d}, {os.cpu_count()} cores")
        for name in args.commands.split(","):
            if name == "redraw":  # every figure drawn: without the last build's record (docs/report.md)
                (d / "report" / "figures" / "inputs.json").unlink(missing_ok=True)
            wall, cpu, rss, rc = measure(d, COMMANDS[name])
            print(f"{name:12s} {wall:7.1f} s wall {cpu:7.1f} s CPU {rss:7.0f} MB resident (exit {rc})")
    finally:
        if args.store is None:
            shutil.rmtree(d.parent, ignore_errors=True)


if __name__ == "__main__":
    main()
