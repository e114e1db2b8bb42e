"""Benchmark of the PSO-BP surrogate, the hidden-size search, the baselines and the inverse (issue 4).

Data: a smooth nonlinear function of 4 factors on the paper's 4^4 full factorial (Table 5 levels of
X1, X2, X4, X5, SI units), responses of the paper's magnitude (crushing displacement ~0.45 mm,
load ~58 N); the same map as the tests, so figures and tests speak of the same problem.

Parts (``--part``, repeatable; default all):

* ``fit``      PSO-BP, 30 particles x 100 iterations + LM (1000 epochs, early stopping); target < 10 s
* ``hidden``   hidden="auto": eq. 4's 10 sizes, each PSO + LM; target < 60 s
* ``invert``   inverse calibration, 5 candidates; target < 5 s
* ``psoinit``  final training MSE after PSO start vs Nguyen-Widrow random start over ``--seeds``
               seeds: the map without and with 1 % noise, and a rougher map
* ``compare``  5-fold cross-validation of pso-bp, bp, gp, rsm

Runs on one core (BLAS threads pinned to 1 before numpy loads). Wall and CPU seconds are both
printed: on a shared machine CPU seconds are the fairer measure. ``--json`` prints JSON.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from bondcal.inference.calibrate import invert  # noqa: E402
from bondcal.surrogate import PSOBPRegressor, compare_surrogates  # noqa: E402

FACTORS = ["bond.normal_stiffness_per_area", "bond.shear_stiffness_per_area",
           "bond.critical_shear_stress", "bond.radius"]
RESPONSES = ["crushing_displacement_m", "crushing_load_N"]
LEVELS = [(8.0e9, 1.04e10), (1.12e10, 1.6e10), (1.0e6, 1.3e6), (0.18e-3, 0.21e-3)]


def response(U: np.ndarray) -> np.ndarray:
    """Responses of coded factors U in [0, 1] (the tests' map, scaled to the paper's magnitudes)."""
    a, b, c, d = U.T
    y1 = 1 + 0.6 * a + 0.4 * b**2 + 0.3 * a * c + 0.2 * np.sin(np.pi * d)
    y2 = np.exp(0.5 * a - 0.3 * b) + 0.5 * c * d + 0.3 * np.cos(1.5 * c)
    return np.column_stack([0.3e-3 * y1, 40.0 * y2])


def response_hard(U: np.ndarray) -> np.ndarray:
    """A rougher map (oscillating, with a sign change inside the box): where a PSO start pays."""
    a, b, c, d = U.T
    y1 = np.sin(3 * a) * b + c**2 + 0.5 * d
    y2 = np.exp(a * c) + np.cos(2 * b + d)
    return np.column_stack([y1, y2])


def factorial() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    g = np.linspace(0.0, 1.0, 4)
    U = np.array(np.meshgrid(g, g, g, g, indexing="ij")).reshape(4, -1).T
    lo = np.array([low for low, _ in LEVELS])
    hi = np.array([h for _, h in LEVELS])
    return U, lo + U * (hi - lo), response(U)


def timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def part_fit(X, Y):
    m, wall, cpu = timed(lambda: PSOBPRegressor(seed=0).fit(X, Y, FACTORS, RESPONSES))
    rec = m.train_record_
    return m, {"wall_s": wall, "cpu_s": cpu, "target_s": 10, "epochs": len(rec.perf) - 1, "stop": rec.stop,
               "R": m.metrics_["R"], "R_by_output_test": m.metrics_["R_by_output"]["test"]}


def part_hidden(X, Y):
    m, wall, cpu = timed(lambda: PSOBPRegressor(hidden="auto", seed=0).fit(X, Y, FACTORS, RESPONSES))
    t = m.hidden_trials_
    return {"wall_s": wall, "cpu_s": cpu, "target_s": 60, "chosen_hidden": int(m.hidden_),
            "trials": t[["z", "hidden", "mse_validation", "epochs", "seconds"]].to_dict(orient="records")}


def part_invert(model, U, lo, hi):
    u0 = np.array([[0.3, 0.6, 0.4, 0.7]])
    t = response(u0)[0]
    targets = dict(zip(RESPONSES, t))
    r, wall, cpu = timed(lambda: invert(model, targets, n_candidates=5, seed=0))
    Uc = (r.candidates[FACTORS].to_numpy() - lo) / (hi - lo)
    true_err = (np.abs(response(Uc) - t) / t).mean(axis=1) * 100
    return {"wall_s": wall, "cpu_s": cpu, "target_s": 5, "n_evaluations": r.n_evaluations,
            "surrogate_error_pct": r.candidates["error_pct"].tolist(), "true_error_pct": true_err.tolist()}


def part_psoinit(X, Y, U, seeds: int):
    out = {}
    for label, noise, base in (("noise-free", 0.0, Y), ("1% noise", 0.01, Y), ("rougher map", 0.0, response_hard(U))):
        Yn = base * (1 + noise * np.random.default_rng(99).normal(size=base.shape))
        rows = []
        for s in range(seeds):
            r = {}
            for use in (True, False):
                m = PSOBPRegressor(seed=s, use_pso=use).fit(X, Yn)
                rec = m.train_record_
                r["pso" if use else "random"] = (rec.perf[rec.best_epoch], rec.vperf[rec.best_epoch])
            rows.append(r)
        pso_tr = np.array([r["pso"][0] for r in rows])
        rnd_tr = np.array([r["random"][0] for r in rows])
        out[label] = {
            "seeds": seeds,
            "mean_train_mse_pso": float(pso_tr.mean()), "mean_train_mse_random": float(rnd_tr.mean()),
            "geomean_train_mse_pso": float(np.exp(np.log(pso_tr).mean())),
            "geomean_train_mse_random": float(np.exp(np.log(rnd_tr).mean())),
            "pso_lower_in": int((pso_tr < rnd_tr).sum()),
            "mean_val_mse_pso": float(np.mean([r["pso"][1] for r in rows])),
            "mean_val_mse_random": float(np.mean([r["random"][1] for r in rows])),
        }
    return out


def part_compare(X, Y):
    t, wall, cpu = timed(lambda: compare_surrogates(X, Y, k=5, seed=0, factor_names=FACTORS, response_names=RESPONSES))
    cols = ["score", "R"] + [c for c in t.columns if c.startswith(("R_", "MAPE_pct_"))] + ["fit_seconds"]
    return {"wall_s": wall, "cpu_s": cpu, "best": t.attrs["best"], "table": t[cols].reset_index().to_dict(orient="records")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", action="append", choices=["fit", "hidden", "invert", "psoinit", "compare"])
    ap.add_argument("--seeds", type=int, default=10, help="seeds of the psoinit part")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    parts = args.part or ["fit", "hidden", "invert", "psoinit", "compare"]
    U, X, Y = factorial()
    lo = np.array([low for low, _ in LEVELS])
    hi = np.array([h for _, h in LEVELS])
    res: dict = {}
    model = None
    if "fit" in parts or "invert" in parts:
        model, res["fit"] = part_fit(X, Y)
    if "hidden" in parts:
        res["hidden"] = part_hidden(X, Y)
    if "invert" in parts:
        res["invert"] = part_invert(model, U, lo, hi)
    if "psoinit" in parts:
        res["psoinit"] = part_psoinit(X, Y, U, args.seeds)
    if "compare" in parts:
        res["compare"] = part_compare(X, Y)
    if args.json:
        print(json.dumps(res, indent=2, default=float))
        return
    for name, r in res.items():
        if "wall_s" in r:
            ok = "" if "target_s" not in r else f"  (target < {r['target_s']} s: {'ok' if r['wall_s'] < r['target_s'] else 'MISSED'})"
            print(f"{name:8s} wall {r['wall_s']:7.2f} s  cpu {r['cpu_s']:7.2f} s{ok}")
        if name == "fit":
            print(f"         epochs {r['epochs']} ({r['stop']}); R " + ", ".join(f"{k} {v:.5f}" for k, v in r["R"].items()))
        if name == "hidden":
            print(f"         chosen j = {r['chosen_hidden']}; sizes tried " + ", ".join(str(t["hidden"]) for t in r["trials"]))
        if name == "invert":
            print("         true error % of the 5 candidates: " + ", ".join(f"{v:.3f}" for v in r["true_error_pct"]))
        if name == "psoinit":
            for label, s in r.items():
                print(f"psoinit  {label}: final training MSE (scaled), mean over {s['seeds']} seeds: PSO start "
                      f"{s['mean_train_mse_pso']:.3g} vs random {s['mean_train_mse_random']:.3g} (geometric "
                      f"{s['geomean_train_mse_pso']:.3g} vs {s['geomean_train_mse_random']:.3g}); PSO lower in "
                      f"{s['pso_lower_in']}/{s['seeds']}")
        if name == "compare":
            print(f"         best: {r['best']}")
            for row in r["table"]:
                print("         " + "  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))


if __name__ == "__main__":
    main()
