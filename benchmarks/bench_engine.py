"""Benchmark and evidence runs of the built-in DEM engine (issue 2).

Parts (``--part``, repeatable; default ``perf batch scaling memory``):

* ``perf``       one default-granule run on one core: particle-steps per second per core;
* ``batch``      batches of 16 and 64 points on 1 and on 2 cores (``--quick``: 16 only);
* ``scaling``    cost per particle-step on granules of about 1k, 8k and 32k spheres
                 (a fixed number of steps of the loading phase; the least CPU time of 5 runs
                 of each, interleaved: the 32k case is memory-bound, and other jobs on a
                 shared host moved the least of 3 by up to 25 %);
* ``memory``     peak resident memory of a batch of 256 default-granule points;
* ``quasistatic`` the default run at the default platen speed and at half of it;
* ``resolution`` the paper's centre point at several sphere sizes (bond radius scaled);
* ``pb``         the paper's 12 Plackett-Burman points (Table 2) on the default granule;
* ``yade``       (also ``--vs-yade``) the default granule's packing on the built-in engine and on
                 Yade, one core each, ``--pairs`` alternating pairs in one run: particle-steps per
                 second of each and their ratio (median over the pairs). Needs Yade on PATH
                 (``apt-get install -y yade python3-yade``, as ``.ci/run`` does). Yade's rate is
                 counted over its own loop (``yade_wall_s``: scene, bonds and loading, without the
                 interpreter's start-up); the built-in engine's over the whole call (bonds, loading,
                 detection), so the ratio is the conservative one.

Both wall and CPU seconds are printed: on a shared machine the CPU seconds of the process are
the fairer measure of cost. ``--json`` prints every figure as JSON instead of tables.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

from bondcal.core.model import Model
from bondcal.core.parameters import PAPER_FACTORS, resolve
from bondcal.dem.compression import granule_for, run_batch, run_compression
from bondcal.dem.packing import generate_packing

HERE = Path(__file__).resolve().parent
TABLE2 = [HERE.parent / "tests" / "data" / "paper" / "table2_plackett_burman.csv"]  # the repository's copy

# Table 2's low and high levels of X1..X5 (SI): the paper profiles' screening box
from bondcal.study.template import PAPER_FACTORS as PB_RANGES  # noqa: E402


def _clock():
    return time.perf_counter(), time.process_time()


def _since(t):
    w, c = _clock()
    return w - t[0], c - t[1]


def random_points(n: int, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [{k: float(rng.uniform(lo, hi)) for k, (lo, hi) in PB_RANGES.items()} for _ in range(n)]


def warm_up() -> None:
    """Compile (or load the numba cache) and build the default packing outside the timings."""
    run_batch({"granule.diameter": 2.4e-3, "loading.platen_speed": 0.5}, [{}], workers=1)
    granule_for(resolve({}))


def part_perf(out: dict) -> None:
    t = _clock()
    res, _ = run_compression({})
    wall, cpu = _since(t)
    d = res.diagnostics
    ps = d["steps"] * d["n_particles"]
    out["perf"] = {"n_particles": d["n_particles"], "steps": d["steps"], "wall_s": wall, "cpu_s": cpu,
                   "particle_steps_per_s_wall": ps / wall, "particle_steps_per_s_cpu": ps / cpu,
                   "status": res.status, "crushing_displacement_mm": res.crushing_displacement_m * 1e3,
                   "crushing_load_N": res.crushing_load_N}


def part_batch(out: dict, quick: bool) -> None:
    rows = []
    for b in (16,) if quick else (16, 64):
        pts = random_points(b)
        for workers in (1, 2):
            t = _clock()
            res = run_batch({}, pts, workers=workers)
            wall, cpu = _since(t)
            ps = sum(r.diagnostics["steps"] * r.diagnostics["n_particles"] for r in res)
            rows.append({"batch": b, "workers": workers, "wall_s": wall, "cpu_s": cpu,
                         "particle_steps_per_s_wall": ps / wall,
                         "ok": sum(r.ok for r in res)})
    for r in rows:
        one = next(x for x in rows if x["batch"] == r["batch"] and x["workers"] == 1)
        r["speedup_vs_1"] = one["wall_s"] / r["wall_s"]
    out["batch"] = rows


def part_scaling(out: dict, steps: int = 1500, repeats: int = 5) -> None:
    """Cost per particle-step at three sizes; each size run ``repeats`` times, the sizes
    interleaved, and the least CPU time kept (the least disturbed run on a shared machine)."""
    from bondcal.dem.compression import bond_radius_of
    from bondcal.dem.materials import time_step

    cases = []
    for diameter in (6.1e-3, 12.2e-3, 19.4e-3):
        t = _clock()
        packing = generate_packing(diameter=diameter)
        gen_wall, _ = _since(t)
        model = resolve({"granule.diameter": diameter})
        g = granule_for(model, packing)
        dt = time_step(model, g.radii, bond_radius_of(model)).dt_s
        v = model["loading.platen_speed"]
        # a fixed number of steps of loading: no gap, stop after `steps` steps of travel
        m = {"granule.diameter": diameter, "loading.initial_gap": 0.0,
             "loading.max_travel": steps * v * dt}
        cases.append((m, packing, gen_wall))
    best: list[dict] = [{} for _ in cases]
    for _ in range(repeats):
        for k, (m, packing, gen_wall) in enumerate(cases):
            t = _clock()
            res, _ = run_compression(m, packing=packing)
            wall, cpu = _since(t)
            if best[k] and best[k]["cpu_s"] <= cpu:
                continue
            n = res.diagnostics["n_particles"]
            ps = res.diagnostics["steps"] * n
            best[k] = {"n_particles": n, "n_bonds": res.diagnostics["n_bonds_formed"],
                       "steps": res.diagnostics["steps"], "wall_s": wall, "cpu_s": cpu,
                       "ns_per_particle_step_cpu": cpu / ps * 1e9, "packing_s": gen_wall, "repeats": repeats}
    for r in best:
        r["cost_vs_smallest"] = r["ns_per_particle_step_cpu"] / best[0]["ns_per_particle_step_cpu"]
    out["scaling"] = best


def part_memory(out: dict, b: int = 256, quick: bool = False) -> None:
    """Peak RSS of a batch of ``b`` default-granule points. With ``quick`` the platen runs 10 times
    faster (10 times fewer steps); the per-point state lives only while a thread runs it, so what
    grows with ``b`` is the recorded curves, whose size at the default speed is added."""
    from bondcal.dem import kernels as K
    from bondcal.dem.compression import _prepare, _record_capacity

    base = {"loading.platen_speed": 0.5} if quick else {}
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t = _clock()
    res = run_batch(base, random_points(b, seed=1), workers=None)
    wall, cpu = _since(t)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    model = Model()  # the defaults, validated (what _prepare's callers pass)
    g = granule_for(model)
    cap = _record_capacity(_prepare(model, {}, g, "bench").prm, g)
    curves_mib = b * cap * K.N_REC_COLS * 8 / 2**20
    out["memory"] = {"batch": b, "platen_speed": resolve(base)["loading.platen_speed"], "peak_rss_MiB": peak,
                     "rss_before_MiB": before, "curves_at_default_speed_MiB": curves_mib,
                     "peak_bound_at_default_MiB": peak + (curves_mib if quick else 0.0),
                     "wall_s": wall, "cpu_s": cpu,
                     "ok": sum(r.ok for r in res), "no_crush": sum(r.status == "no-crush" for r in res)}


def part_quasistatic(out: dict) -> None:
    v = resolve({})["loading.platen_speed"]
    rows = []
    res = run_batch({}, [{"loading.platen_speed": s} for s in (2 * v, v, v / 2)], workers=None)
    for s, r in zip((2 * v, v, v / 2), res, strict=True):
        rows.append({"platen_speed": s, "status": r.status, "crushing_displacement_mm": r.crushing_displacement_m * 1e3,
                     "crushing_load_N": r.crushing_load_N,
                     "kinetic_to_work_ratio": r.diagnostics.get("kinetic_to_work_ratio"),
                     "force_mismatch": r.diagnostics.get("force_mismatch"), "steps": r.diagnostics.get("steps")})
    for a, b in ((0, 1), (1, 2)):
        rows[a]["change_when_halved"] = {
            "displacement": abs(rows[b]["crushing_displacement_mm"] / rows[a]["crushing_displacement_mm"] - 1),
            "load": abs(rows[b]["crushing_load_N"] / rows[a]["crushing_load_N"] - 1)}
    out["quasistatic"] = rows


def part_resolution(out: dict, radii=(0.25e-3, 0.18e-3, 0.125e-3, 0.09e-3)) -> None:
    rows = []
    for r in radii:
        model = {"packing.sphere_radius": r, "packing.bond_radius_reference": 0.25e-3}
        t = _clock()
        granule_for(resolve(model))
        gen_wall, _ = _since(t)
        t = _clock()
        res, _ = run_compression(model)
        wall, cpu = _since(t)
        d = res.diagnostics
        rows.append({"sphere_radius_mm": r * 1e3, "n_particles": d["n_particles"], "n_bonds": d["n_bonds_formed"],
                     "bond_radius_mm": d["bond_radius_m"] * 1e3, "status": res.status,
                     "crushing_displacement_mm": res.crushing_displacement_m * 1e3,
                     "crushing_load_N": res.crushing_load_N, "steps": d["steps"], "wall_s": wall, "cpu_s": cpu,
                     "packing_s": gen_wall})
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    out["resolution"] = rows


def _table2():
    for p in TABLE2:
        if p.exists():
            with p.open() as fh:
                return list(csv.DictReader(fh))
    raise SystemExit("table2_plackett_burman.csv not found")


def part_pb(out: dict, extra: dict | None = None) -> None:
    rows = _table2()
    pts = []
    for r in rows:
        pt = {PAPER_FACTORS[f"X{i}"]: float(r[f"X{i}"]) for i in range(1, 6)}
        pt["bond.radius"] *= 1e-3  # the table gives X5 in mm
        pts.append(pt)
    t = _clock()
    res = run_batch(extra or {}, pts, workers=None)
    wall, cpu = _since(t)
    out["pb"] = {"wall_s": wall, "cpu_s": cpu, "runs": [
        {"run": int(r["run"]), "paper_Y1_mm": float(r["Y1"]), "paper_Y2_N": float(r["Y2"]),
         "status": x.status, "Y1_mm": x.crushing_displacement_m * 1e3, "Y2_N": x.crushing_load_N}
        for r, x in zip(rows, res, strict=True)]}


def part_yade(out: dict, pairs: int = 3) -> None:
    from bondcal.engines import get_engine

    model = resolve({})
    yade = get_engine("yade", workers=1)
    packing = yade.packing(model)
    rows = []
    for i in range(pairs):
        t = _clock()
        res, _ = run_compression({}, packing=packing)
        wall, cpu = _since(t)
        d = res.diagnostics
        b_rate = d["steps"] * d["n_particles"] / wall
        t = _clock()
        y, = yade.evaluate(model, [{}])
        y_call = _since(t)[0]
        yd = y.diagnostics
        if not y.ok:
            raise SystemExit(f"bench_engine: the Yade run failed: {y.message}")
        y_ps = yd["steps"] * yd["n_particles"]
        y_rate = y_ps / yd["yade_wall_s"]
        rows.append({"pair": i + 1, "n_particles": d["n_particles"], "builtin_steps": d["steps"],
                     "builtin_wall_s": wall, "builtin_cpu_s": cpu, "builtin_particle_steps_per_s": b_rate,
                     "yade_steps": yd["steps"], "yade_loop_s": yd["yade_wall_s"], "yade_call_s": y_call,
                     "yade_particle_steps_per_s": y_rate, "ratio": b_rate / y_rate,
                     "ratio_vs_yade_call": b_rate / (y_ps / y_call)})
    ratios = sorted(r["ratio"] for r in rows)
    out["yade"] = rows
    out["yade_summary"] = {"yade_version": yade.version, "pairs": pairs,
                           "median_ratio": float(np.median(ratios)), "min_ratio": ratios[0],
                           "max_ratio": ratios[-1], "goal": 5.0}


def _print_tables(out: dict) -> None:
    def show(title, rows):
        if isinstance(rows, dict):
            rows = [rows]
        keys = list(rows[0].keys())
        print(f"\n## {title}")
        print(" | ".join(keys))
        for r in rows:
            print(" | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r.values()))

    for k, v in out.items():
        if k == "pb":
            show(f"pb (wall {v['wall_s']:.1f} s, cpu {v['cpu_s']:.1f} s)", v["runs"])
        elif k != "machine":
            show(k, v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", action="append", choices=["perf", "batch", "scaling", "memory", "quasistatic",
                                                        "resolution", "pb", "yade", "all"])
    ap.add_argument("--vs-yade", action="store_true", help="the same as --part yade")
    ap.add_argument("--pairs", type=int, default=3, help="builtin/Yade pairs of the yade part (default 3)")
    ap.add_argument("--quick", action="store_true",
                    help="batches of 16 only; the memory batch of 256 with a 10x faster platen")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    parts = list(args.part or ([] if args.vs_yade else ["perf", "batch", "scaling", "memory"]))
    if args.vs_yade and "yade" not in parts:
        parts.append("yade")
    if "all" in parts:
        parts = ["perf", "batch", "scaling", "memory", "quasistatic", "resolution", "pb"]
    out: dict = {"machine": {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}}
    warm_up()
    for p in parts:
        if p == "batch":
            part_batch(out, args.quick)
        elif p == "memory":
            part_memory(out, quick=args.quick)
        elif p == "yade":
            part_yade(out, args.pairs)
        else:
            globals()[f"part_{p}"](out)
    out["machine"]["load_avg_1min_end"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(out, indent=2, default=lambda x: None if isinstance(x, float) and math.isnan(x) else x))
    else:
        print(f"machine: {out['machine']}")
        _print_tables(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
