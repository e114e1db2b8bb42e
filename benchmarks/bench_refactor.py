"""Side-by-side speed of the built-in engine in two source trees (issue 19: kernel refactors).

Each trial is a fresh subprocess with ``PYTHONPATH`` set to one tree's ``src`` (and one numba
thread); it loads that tree's numba cache with a short warm-up run, then times ``--repeats`` compressions
of the default granule for a fixed number of loading steps (no initial gap, so every step loads
the granule and breaks bonds) and keeps the fastest. Trials alternate old, new, old, new, ... so that both trees see
the same load on a shared machine; the figures are the median over the pairs of particle-steps
per CPU second (the fairer measure beside other jobs; wall seconds are printed too), the best
trial of each tree (the least disturbed) and the median of the pairs' CPU-time ratios.

Usage::

    python benchmarks/bench_refactor.py --old /path/to/main/src --new src --pairs 5

Cases (``--case``, repeatable; default both): ``formation`` (bondcal's bond, formed once) and
``contact`` (EDEM's legacy bond in the contact lifecycle: global frame, no torques, |sigma|).
The first run of a tree compiles its kernels (a minute or more); run once to warm both trees.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CASES = {
    "formation": {},
    "contact": {"bond.lifecycle": "contact", "bond.rotate_stored": 0, "bond.apply_torques": 0,
                "bond.breakage": "edem-legacy"},
}

CHILD = r"""
import json, sys, time
from bondcal.core.parameters import resolve
from bondcal.dem.compression import bond_radius_of, granule_for, run_compression
from bondcal.dem.materials import time_step

over = json.loads(sys.argv[1])
steps = int(sys.argv[2])
repeats = int(sys.argv[3])
run_compression({**over, "granule.diameter": 2.4e-3, "loading.platen_speed": 0.5})  # load the cache
model = resolve(over)
g = granule_for(model)
dt = time_step(model, g.radii, bond_radius_of(model)).dt_s
m = {**over, "loading.initial_gap": 0.0,
     "loading.max_travel": steps * model["loading.platen_speed"] * dt}
best_w = best_c = float("inf")
for _ in range(repeats):  # the fastest of the repeats: the least disturbed by other jobs
    w0, c0 = time.perf_counter(), time.process_time()
    res, _ = run_compression(m)
    w1, c1 = time.perf_counter(), time.process_time()
    best_w, best_c = min(best_w, w1 - w0), min(best_c, c1 - c0)
d = res.diagnostics
print(json.dumps({"steps": d["steps"], "n": d["n_particles"], "wall_s": best_w, "cpu_s": best_c,
                  "broken": d["n_bonds_broken"], "status": res.status}))
"""


def trial(src: str, over: dict, steps: int, repeats: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(Path(src).resolve()), "NUMBA_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(over), str(steps), str(repeats)], env=env,
                         capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    ps = r["steps"] * r["n"]
    r["ps_cpu"] = ps / r["cpu_s"]
    r["ps_wall"] = ps / r["wall_s"]
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--old", required=True, help="the reference tree's src folder")
    ap.add_argument("--new", required=True, help="the changed tree's src folder")
    ap.add_argument("--pairs", type=int, default=5, help="old/new pairs per case (>= 3)")
    ap.add_argument("--steps", type=int, default=3000, help="loading steps per run")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per trial (the fastest is kept)")
    ap.add_argument("--case", action="append", choices=sorted(CASES))
    args = ap.parse_args(argv)
    for case in args.case or list(CASES):
        rows = {"old": [], "new": []}
        for k in range(args.pairs):
            order = ("old", "new") if k % 2 == 0 else ("new", "old")
            for which in order:
                r = trial(getattr(args, which), CASES[case], args.steps, args.repeats)
                rows[which].append(r)
                print(f"{case} pair {k} {which}: {r['ps_cpu']:.4g} particle-steps/s (cpu), "
                      f"{r['ps_wall']:.4g} (wall), {r['steps']} steps x {r['n']} spheres, "
                      f"{r['broken']} bonds broken", flush=True)
        med = {w: statistics.median(x["ps_cpu"] for x in rows[w]) for w in rows}
        best = {w: max(x["ps_cpu"] for x in rows[w]) for w in rows}
        medw = {w: statistics.median(x["ps_wall"] for x in rows[w]) for w in rows}
        ratios = [n["cpu_s"] / o["cpu_s"] for o, n in zip(rows["old"], rows["new"], strict=True)]
        print(f"== {case}: median particle-steps/s (cpu) old {med['old']:.4g}, new {med['new']:.4g} "
              f"(new/old {med['new'] / med['old']:.3f}); best old {best['old']:.4g}, new {best['new']:.4g} "
              f"(new/old {best['new'] / best['old']:.3f}); wall median old {medw['old']:.4g}, "
              f"new {medw['new']:.4g}; cpu time new/old per pair {', '.join(f'{x:.3f}' for x in ratios)} "
              f"(median {statistics.median(ratios):.3f})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
