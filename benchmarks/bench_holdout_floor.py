"""How well can any parameter set predict a held-out size class? The floor of issue 20's check.

``bench_identifiability.py`` and ``bench_grainlearning.py`` ask whether a calibrated set predicts a
size class it was not fitted to (3.6 mm) within 5 % on each held-out feature (crushing
displacement and load, secant stiffness at 50 %, work to crushing). This benchmark asks what that
check can give at best, case by case, with no calibration at all. For each case it makes the truth
and the held-out class's 20 measured repeats exactly as those benchmarks make them, then simulates
the held-out class (3 packings) at:

* ``truth``: the true parameters on the packings the repeats were made from (seeds 1-3). Its error
  is the repeats' own noise (scatter and load-cell noise over 20 repeats), the floor of any set;
* ``truth, other packings``: the true parameters on packings 4-6. A real granule is none of the
  model's packings, so this is the floor a user meets: the model's granule-to-granule spread;
* ``r = R``: points at coded distance R from the truth (geometric coding over the paper's box, in
  the box; ``--points`` directions each, drawn with ``default_rng([seed, case, 99])``) on packings
  1-3: how fast a set's prediction degrades as it leaves the truth.

With ``--bondcal-results RESULTS.json`` (of ``bench_identifiability.py --out``) it also prints the
coded distance of the series study's calibrated set from the truth, and its held-out errors.

Usage::

    python benchmarks/bench_holdout_floor.py [--cases 0,1,...,7] [--radii 0.02,0.05,0.1] [--points 6]
        [--bondcal-results RESULTS.json] [--json OUT.json]

Prints, per case and point kind, the worst of the four errors and whether all four are within 5 %.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_grainlearning as bgl  # noqa: E402  (the same truth, classes and held-out class)
import bench_identifiability as bi  # noqa: E402

from bondcal.engines import get_engine  # noqa: E402
from bondcal.inference.loggp import Box  # noqa: E402
from bondcal.study.template import PAPER_FACTORS  # noqa: E402

SIZES_MM, HOLDOUT = bgl.SIZES_MM, bgl.HOLDOUT


def held_runs(engine, model: dict, d_m: float, point: dict, seeds) -> list:
    one = {**model, "granule.diameter": d_m, "packing.ensemble": 1,
           "loading.stop_travel_after_crush": bi.RECORD_AFTER_CRUSH_M}
    return [engine.evaluate({**one, "packing.seed": s}, [point])[0] for s in seeds]


def errors(engine, model, d_m, point, seeds, measured, contact) -> dict | None:
    sim = bi.simulated_features(held_runs(engine, model, d_m, point, seeds), contact)
    if sim is None:
        return None
    return {k: abs(sim[k] - measured[k]) / abs(measured[k]) for k in bi.HELD_OUT_FEATURES}


def sphere_points(rng, t: np.ndarray, r: float, n: int) -> np.ndarray:
    """``n`` coded points at distance ``r`` from ``t`` inside [0, 1]^d (directions redrawn until
    the point is in the box, at most 200 tries each)."""
    out = []
    for _ in range(n):
        for _ in range(200):
            v = rng.standard_normal(len(t))
            u = t + r * v / np.linalg.norm(v)
            if np.all((u >= 0) & (u <= 1)):
                out.append(u)
                break
    return np.array(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="0,1,2,3,4,5,6,7")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--radii", default="0.02,0.05,0.1", help="coded distances from the truth")
    ap.add_argument("--points", type=int, default=6, help="points per radius")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--packings", type=int, default=3)
    ap.add_argument("--scatter", type=float, default=0.05)
    ap.add_argument("--noise-N", type=float, default=0.01)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--bondcal-results", action="append", default=[],
                    help="results.json of bench_identifiability.py --out (repeatable)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    cases = [int(c) for c in a.cases.split(",") if c.strip()]
    radii = [float(r) for r in a.radii.split(",") if r.strip()]
    bondcal = {}
    for f in a.bondcal_results:
        doc = json.loads(Path(f).read_text())
        bondcal.update({c["case"]: c for c in doc["cases"] if "skipped" not in c})
    engine = get_engine("builtin", workers=a.workers)
    box = Box(PAPER_FACTORS)
    name_h, d_h = bi.class_name(SIZES_MM[HOLDOUT] * 1e-3), SIZES_MM[HOLDOUT] * 1e-3
    P = a.packings
    print(f"held-out class {name_h}; cases {cases} (seed {a.seed}); {a.repeats} repeats; {P} packings; "
          f"radii {radii} coded, {a.points} points each; within 5 % on all of {', '.join(bi.HELD_OUT_FEATURES)}",
          flush=True)
    docs = []
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-floor-") as tmp:
        for case in cases:
            t0 = time.perf_counter()
            _, model, truth, runs, _ = bgl.truth_runs(SimpleNamespace(seed=a.seed, packings=P), case, engine)
            if runs is None:
                print(f"case {case}: skipped (no crushing draw)")
                continue
            contact = bi.contact_threshold_N(model)
            folder = Path(tmp) / f"case{case:02d}" / name_h
            bi.make_class(folder, runs[name_h], a.repeats, np.random.default_rng([a.seed, case, HOLDOUT]),
                          a.scatter, a.noise_N)
            measured = bi.measured_features(folder, contact)
            t = box.encode(np.array([[truth[k] for k in box.keys]]))[0]
            rows = [("truth", 0.0, errors(engine, model, d_h, truth, range(1, P + 1), measured, contact)),
                    ("truth, other packings", 0.0,
                     errors(engine, model, d_h, truth, range(P + 1, 2 * P + 1), measured, contact))]
            rng = np.random.default_rng([a.seed, case, 99])
            for r in radii:
                for u in sphere_points(rng, t, r, a.points):
                    p = box.points(box.decode(u[None, :]))[0]
                    rows.append((f"r = {r:g}", r, errors(engine, model, d_h, p, range(1, P + 1), measured, contact)))
            doc = {"case": case, "truth": truth, "rows": [{"kind": k, "r": r, "rel_error": e} for k, r, e in rows]}
            b = bondcal.get(case)
            if b is not None:
                cal = np.array([[b["series"]["factors"][k]["median"] for k in box.keys]])
                doc["bondcal"] = {"median_distance_coded": float(np.linalg.norm(box.encode(cal)[0] - t)),
                                  "held_out_rel_error": b["series"].get("held_out_rel_error")}
            docs.append(doc)
            print(f"case {case} ({time.perf_counter() - t0:.0f} s):")
            kinds = dict.fromkeys(k for k, _, _ in rows)
            for kind in kinds:
                es = [e for k, _, e in rows if k == kind]
                worst = [max(e.values()) * 100 if e else float("nan") for e in es]
                within = sum(1 for w in worst if w <= bi.GOAL_HELD_OUT * 100)
                each = ", ".join(f"{w:.1f}" for w in worst)
                if len(es) == 1 and es[0]:
                    each += " (" + ", ".join(f"{v * 100:.1f}" for v in es[0].values()) + ")"
                print(f"  {kind:24s} worst error % {each}; within 5 %: {within}/{len(es)}")
            if b is not None:
                he = b["series"].get("held_out_rel_error") or {}
                print(f"  bondcal series median: {doc['bondcal']['median_distance_coded']:.3f} coded from the truth; "
                      f"held-out worst {max(he.values()) * 100 if he else float('nan'):.1f} %")
    print()
    print("| point | within 5 % (cases or points) | median worst error % |")
    print("|---|---|---|")
    kinds = dict.fromkeys(r["kind"] for d in docs for r in d["rows"])
    for kind in kinds:
        w = [max(r["rel_error"].values()) * 100 for d in docs for r in d["rows"]
             if r["kind"] == kind and r["rel_error"]]
        print(f"| {kind} | {sum(x <= bi.GOAL_HELD_OUT * 100 for x in w)}/{len(w)} | {np.median(w):.1f} |")
    print(f"\n{time.perf_counter() - t_all:.0f} s in all")
    if a.json:
        Path(a.json).write_text(json.dumps({"settings": vars(a), "cases": docs}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
