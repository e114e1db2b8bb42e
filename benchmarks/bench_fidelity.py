"""Fidelity of the built-in engine to the paper's EDEM granule (issue 10): every figure of
docs/engine.md, "Fidelity to EDEM".

Parts (``--part``, repeatable; default ``table2 heldout cost``):

* ``table2``     the paper's 12 Plackett-Burman points (Table 2) on the EDEM-equivalent model
                 (``bondcal.study.template.EDEM_MODEL``): both responses beside the paper's,
                 median |relative error|, Pearson r, the significant factors of the engine's own
                 screening ANOVA against Table 3's, and the force scale Table 2 alone would fit;
* ``heldout``    Tables 4 (steepest ascent) and 6 (verification), never used to fit: median
                 |relative error| of each response (X3 held at its centre, 5e5 Pa, as the paper
                 holds its non-significant factor);
* ``cost``       CPU seconds of one run of the model (its 3 packings) and of one packing, and the
                 particle-steps per CPU second against bondcal's own granule;
* ``hypotheses`` the evidence behind the model form: each hypothesis of the issue as a variant
                 of the model, its Table 2 figures with the force scale refitted to it (long:
                 about 12 PB tables of 36 runs);
* ``stiffness``  where the granule's compliance sits: the platen force at 0.2, 0.3 and 0.45 mm of
                 travel with unbreakable bonds on bondcal's own granule, with the bond stiffnesses,
                 the particle shear modulus, the contact radius and the sphere size varied, and
                 the elastic exponents on Sn, St and RB (compare the paper's secant stiffness
                 exponents 0.16, 0.40 and 1.41);
* ``resolution`` the load and displacement at the paper's centre point against the sphere radius
                 at the paper's absolute bond radius (the model, one packing), and the power law.

``--seeds S`` shifts the packing seeds (default 1: packings 1-3) to show what another set of
packings gives. ``--json`` prints the figures as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from bondcal.core.parameters import PAPER_FACTORS, resolve
from bondcal.dem.compression import granule_for, run_batch
from bondcal.doe.anova import screening_anova
from bondcal.study.template import EDEM_MODEL

DATA = Path(__file__).resolve().parent.parent / "tests" / "data" / "paper"
KEYS = [PAPER_FACTORS[f"X{i}"] for i in range(1, 6)]
#: Table 3's significant factors (p < 0.05).
TABLE3 = {"Y1": ["X1", "X2", "X5"], "Y2": ["X1", "X4", "X5"]}
X3_CENTRE = 5e5


def _table(name: str) -> pd.DataFrame:
    return pd.read_csv(DATA / name)


def _points(df: pd.DataFrame) -> list[dict]:
    out = []
    for r in df.itertuples():
        x3 = getattr(r, "X3", X3_CENTRE)
        out.append(dict(zip(KEYS, (float(r.X1), float(r.X2), float(x3), float(r.X4), float(r.X5) * 1e-3))))
    return out


def _run(model: dict, points: list[dict]) -> tuple[np.ndarray, np.ndarray, float, list[str]]:
    t0 = time.process_time()
    res = run_batch(model, points)
    cpu = time.process_time() - t0
    y1 = np.array([r.crushing_displacement_m * 1e3 for r in res])
    y2 = np.array([r.crushing_load_N for r in res])
    return y1, y2, cpu, [r.status for r in res]


def _significant(y: np.ndarray, name: str, pb: pd.DataFrame) -> list[str] | str:
    coded = pd.DataFrame({f"X{i}": np.where(pb[f"X{i}"] > pb[f"X{i}"].median(), 1.0, -1.0) for i in range(1, 6)})
    if not np.all(np.isfinite(y)):
        return "not every run crushed"
    t = screening_anova(coded, y, factors=list(coded.columns), response_name=name).table
    return [f for f in coded.columns if bool(t.loc[f, "significant"])]


def figures_table2(model: dict) -> dict:
    pb = _table("table2_plackett_burman.csv")
    y1, y2, cpu, status = _run(model, _points(pb))
    scale = float(model.get("granule.force_scale", 1.0))
    fitted = float(np.exp(np.nanmedian(np.log(pb.Y2.to_numpy() / (y2 / scale)))))
    e1, e2 = np.abs(y1 / pb.Y1 - 1), np.abs(y2 / pb.Y2 - 1)
    ok = np.isfinite(y1) & np.isfinite(y2)
    return {
        "runs": [{"run": int(r.run), "paper_Y1_mm": float(r.Y1), "engine_Y1_mm": float(a),
                  "paper_Y2_N": float(r.Y2), "engine_Y2_N": float(b), "status": s}
                 for r, a, b, s in zip(pb.itertuples(), y1, y2, status)],
        "median_rel_error_Y1": float(np.nanmedian(e1)), "median_rel_error_Y2": float(np.nanmedian(e2)),
        "pearson_r_Y1": float(np.corrcoef(y1[ok], pb.Y1[ok])[0, 1]),
        "pearson_r_Y2": float(np.corrcoef(y2[ok], pb.Y2[ok])[0, 1]),
        "significant": {"Y1": _significant(y1, "Y1", pb), "Y2": _significant(y2, "Y2", pb)},
        "table3_significant": TABLE3,
        "force_scale_used": scale, "force_scale_table2_fits": fitted, "cpu_s": cpu,
    }


def figures_heldout(model: dict) -> dict:
    out = {}
    for name, file in (("table4", "table4_steepest_ascent.csv"), ("table6", "table6_verification.csv")):
        t = _table(file)
        y1, y2, cpu, status = _run(model, _points(t))
        out[name] = {"engine_Y1_mm": y1.tolist(), "paper_Y1_mm": t.Y1.tolist(),
                     "engine_Y2_N": y2.tolist(), "paper_Y2_N": t.Y2.tolist(), "status": status,
                     "median_rel_error_Y1": float(np.nanmedian(np.abs(y1 / t.Y1 - 1))),
                     "median_rel_error_Y2": float(np.nanmedian(np.abs(y2 / t.Y2 - 1))), "cpu_s": cpu}
    return out


def figures_cost(model: dict) -> dict:
    full = resolve(model)
    g = granule_for(full)
    _run(model, [{}])  # compiled and packings cached before timing
    one = {**model, "packing.ensemble": 1}
    _, _, cpu_ens, _ = _run(model, [{}])
    res = run_batch(one, [{}])[0]
    t0 = time.process_time()
    res = run_batch(one, [{}], workers=1)[0]
    cpu1 = time.process_time() - t0
    own = run_batch({}, [{}], workers=1)[0]
    t0 = time.process_time()
    own = run_batch({}, [{}], workers=1)[0]
    cpu_own = time.process_time() - t0
    steps, n = res.diagnostics["steps"], g.packing.n
    return {"cpu_s_per_run": cpu_ens, "ensemble": int(full["packing.ensemble"]), "cpu_s_one_packing": cpu1,
            "particle_steps_per_cpu_s": steps * n / cpu1,
            "own_granule_particle_steps_per_cpu_s": own.diagnostics["steps"] * granule_for(resolve({})).packing.n / cpu_own,
            "n_particles": n, "steps": steps}


#: Each hypothesis of the issue as a change to the model (its force scale refitted on Table 2).
HYPOTHESES = [
    ("bondcal's own bond (formed once, eq. 3 breakage)", {"bond.lifecycle": "formation", "bond.breakage": "bondcal",
                                                           "bond.rotate_stored": 1, "packing.contact_radius_ratio": 1.1}),
    ("  + bonds part beyond the contact radius", {"bond.lifecycle": "formation", "bond.breakage": "bondcal",
                                                  "bond.rotate_stored": 1, "packing.contact_radius_ratio": 1.1,
                                                  "packing.break_beyond_contact_radius": 1}),
    ("bonds in their contacts (EDEM API), eq. 3 breakage, c 1.1", {"bond.breakage": "bondcal", "bond.rotate_stored": 1,
                                                                   "packing.contact_radius_ratio": 1.1}),
    ("  + EDEM breakage |-|Fn|/A + 2|Mt|RB/J|", {"bond.rotate_stored": 1, "packing.contact_radius_ratio": 1.1}),
    ("  + stored vectors in the global frame", {"packing.contact_radius_ratio": 1.1}),
    ("  + bond moments not applied", {"packing.contact_radius_ratio": 1.1, "bond.apply_torques": 0}),
    ("contact radius 1.08", {"packing.contact_radius_ratio": 1.08}),
    ("contact radius 1.06 (the model)", {}),
    ("formed compacted to solid fraction 0.59", {"packing.formation": "compacted", "packing.compacted_fraction": 0.59}),
    ("finer spheres, r 0.2 mm (1.9x the spheres)", {"packing.sphere_radius": 0.2e-3}),
    ("one packing instead of 3", {"packing.ensemble": 1}),
]


def figures_hypotheses(model: dict) -> list[dict]:
    rows = []
    for label, change in HYPOTHESES:
        m = {**model, **change, "granule.force_scale": 1.0}
        f = figures_table2(m)
        pb = _table("table2_plackett_burman.csv")
        y2 = np.array([r["engine_Y2_N"] for r in f["runs"]]) * f["force_scale_table2_fits"]
        rows.append({"hypothesis": label, "force_scale_fitted": f["force_scale_table2_fits"],
                     "median_rel_error_Y1": f["median_rel_error_Y1"],
                     "median_rel_error_Y2_scaled": float(np.nanmedian(np.abs(y2 / pb.Y2 - 1))),
                     "pearson_r_Y1": f["pearson_r_Y1"], "pearson_r_Y2": f["pearson_r_Y2"],
                     "significant": f["significant"], "cpu_s": f["cpu_s"],
                     "unscaled_Y2_range_N": [float(np.nanmin(y2 / f["force_scale_table2_fits"])),
                                             float(np.nanmax(y2 / f["force_scale_table2_fits"]))]})
        print(f"  {label}: done", file=sys.stderr, flush=True)
    return rows


_ELASTIC = {"bond.critical_normal_stress": 1e14, "bond.critical_shear_stress": 1e14, "loading.max_travel": 0.46e-3}


def _elastic(change: dict) -> list[float]:
    r = run_batch({**_ELASTIC, **change}, [{}])[0]
    x, f = r.travel_m * 1e3, r.force_top_N
    return [float(np.interp(d, x, f)) for d in (0.2, 0.3, 0.45)]


def figures_stiffness(model: dict) -> dict:
    rows = []
    probes = [("bondcal's own granule (282 spheres, c 1.1)", {})]
    probes += [(f"Sn, St x{k}", {"bond.normal_stiffness_per_area": 8e9 * k, "bond.shear_stiffness_per_area": 1.6e10 * k})
               for k in (10, 100)]
    probes += [(f"particle shear modulus x{k}", {"particle.shear_modulus": 1.528e8 * k}) for k in (10, 100)]
    probes += [(f"contact radius ratio {c}", {"packing.contact_radius_ratio": c}) for c in (1.5, 2.0)]
    probes += [(f"sphere radius {r * 1e3:g} mm", {"packing.sphere_radius": r}) for r in (0.18e-3, 0.125e-3)]
    for label, change in probes:
        rows.append({"probe": label, "force_N_at_0.2_0.3_0.45_mm": _elastic(change)})
    base = _elastic({})[2]
    exps = {}
    for name, change, factor in (("Sn", {"bond.normal_stiffness_per_area": 16e9}, 2.0),
                                 ("St", {"bond.shear_stiffness_per_area": 3.2e10}, 2.0),
                                 ("RB", {"bond.radius": 0.24e-3}, 1.2)):
        exps[name] = math.log(_elastic(change)[2] / base) / math.log(factor)
    return {"probes": rows, "elastic_exponents": exps, "paper_secant_exponents": {"Sn": 0.16, "St": 0.40, "RB": 1.41}}


def figures_resolution(model: dict) -> dict:
    rows = []
    for r in (0.25e-3, 0.2e-3, 0.15e-3, 0.125e-3):
        m = {**model, "packing.ensemble": 1, "packing.sphere_radius": r}
        t0 = time.process_time()
        res = run_batch(m, [{}])[0]
        rows.append({"sphere_radius_mm": r * 1e3, "n_particles": res.diagnostics.get("n_particles"),
                     "Y1_mm": res.crushing_displacement_m * 1e3, "Y2_N": res.crushing_load_N,
                     "cpu_s": time.process_time() - t0})
    r = np.log([row["sphere_radius_mm"] for row in rows])
    y2 = np.log([row["Y2_N"] for row in rows])
    y1 = np.log([row["Y1_mm"] for row in rows])
    return {"runs": rows, "Y2_exponent_on_r": float(np.polyfit(r, y2, 1)[0]),
            "Y1_exponent_on_r": float(np.polyfit(r, y1, 1)[0])}


def _print(name: str, f) -> None:
    if name == "table2":
        print("\nTable 2 on the EDEM-equivalent model (paper vs engine)")
        print("| run | paper Y1 (mm) | engine Y1 (mm) | paper Y2 (N) | engine Y2 (N) |")
        print("|---|---|---|---|---|")
        for r in f["runs"]:
            print(f"| {r['run']} | {r['paper_Y1_mm']:.3f} | {r['engine_Y1_mm']:.3f} | {r['paper_Y2_N']:.3f} | "
                  f"{r['engine_Y2_N']:.2f} |")
        print(f"median |rel. error|: Y1 {f['median_rel_error_Y1']:.1%} (<= 10 %), Y2 {f['median_rel_error_Y2']:.1%} (<= 15 %)")
        print(f"Pearson r: Y1 {f['pearson_r_Y1']:.3f}, Y2 {f['pearson_r_Y2']:.3f} (>= 0.9)")
        print(f"significant factors (engine / Table 3): Y1 {f['significant']['Y1']} / {TABLE3['Y1']}, "
              f"Y2 {f['significant']['Y2']} / {TABLE3['Y2']}")
        print(f"force scale used {f['force_scale_used']:g}; Table 2 alone fits {f['force_scale_table2_fits']:.2f}; "
              f"{f['cpu_s']:.1f} CPU s for the 12 points")
    elif name == "heldout":
        for t, g in f.items():
            print(f"\n{t} (held out)")
            print("| point | paper Y1 (mm) | engine Y1 (mm) | paper Y2 (N) | engine Y2 (N) |")
            print("|---|---|---|---|---|")
            for k, (a, b, c, d) in enumerate(zip(g["paper_Y1_mm"], g["engine_Y1_mm"], g["paper_Y2_N"], g["engine_Y2_N"]), 1):
                print(f"| {k} | {a:.3f} | {b:.3f} | {c:.3f} | {d:.2f} |")
            print(f"median |rel. error|: Y1 {g['median_rel_error_Y1']:.1%}, Y2 {g['median_rel_error_Y2']:.1%} (<= 20 % each)")
    elif name == "cost":
        print(f"\ncost: {f['cpu_s_per_run']:.2f} CPU s per run ({f['ensemble']} packings; <= 30), "
              f"{f['cpu_s_one_packing']:.2f} CPU s per packing, {f['n_particles']} spheres, {f['steps']} steps; "
              f"{f['particle_steps_per_cpu_s']:.3g} particle-steps per CPU s "
              f"(bondcal's own granule: {f['own_granule_particle_steps_per_cpu_s']:.3g})")
    elif name == "stiffness":
        print("\nWhere the compliance sits (unbreakable bonds; platen force at 0.2 / 0.3 / 0.45 mm)")
        print("| probe | F at 0.2 mm (N) | F at 0.3 mm (N) | F at 0.45 mm (N) |")
        print("|---|---|---|---|")
        for r in f["probes"]:
            a, b, c = r["force_N_at_0.2_0.3_0.45_mm"]
            print(f"| {r['probe']} | {a:.2f} | {b:.2f} | {c:.2f} |")
        e, p = f["elastic_exponents"], f["paper_secant_exponents"]
        print("elastic exponents of the force at 0.45 mm: " + ", ".join(f"{k} {e[k]:.2f} (paper secant {p[k]:.2f})" for k in e))
    elif name == "resolution":
        print("\nSphere size at the paper's absolute bond radius (the model, one packing, centre point)")
        print("| sphere radius (mm) | spheres | Y1 (mm) | Y2 (N) | CPU s |")
        print("|---|---|---|---|---|")
        for r in f["runs"]:
            print(f"| {r['sphere_radius_mm']:g} | {r['n_particles']} | {r['Y1_mm']:.3f} | {r['Y2_N']:.2f} | {r['cpu_s']:.0f} |")
        print(f"power laws: Y2 ~ r^{f['Y2_exponent_on_r']:.2f}, Y1 ~ r^{f['Y1_exponent_on_r']:.2f}")
    elif name == "hypotheses":
        print("\nHypotheses (each a variant of the model, force scale refitted on Table 2)")
        print("| variant | force scale fitted | Y2 range unscaled (N) | med. err. Y1 | med. err. Y2 | r Y1 | r Y2 | "
              "significant Y1 | significant Y2 | CPU s |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for r in f:
            lo, hi = r["unscaled_Y2_range_N"]
            print(f"| {r['hypothesis']} | {r['force_scale_fitted']:.1f} | {lo:.2f}-{hi:.2f} | {r['median_rel_error_Y1']:.1%} | "
                  f"{r['median_rel_error_Y2_scaled']:.1%} | {r['pearson_r_Y1']:.2f} | {r['pearson_r_Y2']:.2f} | "
                  f"{', '.join(r['significant']['Y1']) if isinstance(r['significant']['Y1'], list) else r['significant']['Y1']} | "
                  f"{', '.join(r['significant']['Y2']) if isinstance(r['significant']['Y2'], list) else r['significant']['Y2']} | "
                  f"{r['cpu_s']:.0f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", action="append",
                    choices=("table2", "heldout", "cost", "hypotheses", "stiffness", "resolution"))
    ap.add_argument("--seeds", type=int, default=1, help="first packing seed of the ensemble (default 1)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    parts = args.part or ["table2", "heldout", "cost"]
    model = {**EDEM_MODEL, "packing.seed": args.seeds}
    out = {}
    for p in parts:
        out[p] = {"table2": figures_table2, "heldout": figures_heldout, "cost": figures_cost,
                  "hypotheses": figures_hypotheses, "stiffness": figures_stiffness,
                  "resolution": figures_resolution}[p](model)
        if not args.json:
            _print(p, out[p])
    if args.json:
        print(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
