"""GrainLearning side by side with bondcal's series study (issue 20): the same multi-series cases,
the same observations, and the DEM runs GrainLearning needs for the same interval widths.

The cases are those of ``bench_identifiability.py`` (imported, not copied): for case ``c`` and
``--seed s`` the truth of ``draw_truth(s, c)`` (redrawn as there when it does not crush), its
tester curves for the size classes 3.2, 3.6, 3.98 and 4.75 mm (``--repeats`` 20 per class,
``--packings`` 3 packings, the same scatter and load-cell noise), the class 3.6 mm held out, the
classes 3.2, 3.98 and 4.75 mm fitted. bondcal's side is read from the ``results.json`` that
``bench_identifiability.py --out DIR`` writes (``--bondcal-results FILE``; run it with
``--engine builtin --sizes 3.2,3.6,3.98,4.75 --holdout 1 --packings 3 --repeats 20 --features
crushing_displacement_m,crushing_load_N,secant_stiffness_25_N_per_m,secant_stiffness_50_N_per_m,
secant_stiffness_75_N_per_m --max-runs 40``); the truth of each case is checked against it.

GrainLearning (the real package, ``grainlearning.BayesianCalibration``, its iterative Bayesian
filter: sequential Monte Carlo weights, then a Gaussian mixture fitted to the weighted ensemble
proposes the next iteration's samples) gets:

* **parameters**: the five bond factors of the paper's box, coded to [0, 1] by
  :class:`bondcal.inference.loggp.Box` (log scale, as bondcal's prior is log-uniform); the callback
  decodes them. Its first iteration is its Halton set over the box.
* **observations**: ``obs_data`` of shape (5 features, 3 classes): per fitted class the mean over
  its 20 measured repeats of each feature of the series study (crushing displacement and load,
  the secant stiffnesses at 25, 50 and 75 % of the crushing load), read by bondcal's reader and
  detector (:func:`bondcal.experiment.compute_targets`), in mm, N and N/mm (:data:`UNIT_SCALE`); ``ctrl_data`` the three diameters (mm).
  Its filter multiplies the three classes' likelihoods, so its posterior conditions on all of them.
* **observation error**: GrainLearning's likelihood is normal with covariance ``sigma x W x
  obs^2`` (relative errors; ``W`` from ``inv_obs_weight``, one per feature, normalised to det 1),
  ``sigma`` chosen each iteration to give ``ess_target`` of the samples' weight. ``W`` is set to
  bondcal's variance of each feature (docs/calibration.md's likelihood, less its surrogate term):
  the squared relative standard error of the mean of the repeats plus the squared relative
  packing s.d. over the packings (median over the first iteration's samples, as
  :func:`bondcal.inference.posterior.packing_rel_sd_from` takes it over a study's runs) / 3; GrainLearning
  has one weight per feature, so the geometric mean over the classes. ``sigma_tol`` is that
  variance's geometric mean over the features: GrainLearning never weights with a smaller error
  than the measured one (it takes ``max(sigma, sigma_tol)``) and stops when its ESS-tuned ``sigma``
  falls below it, its own stopping rule.
* **callback**: every sample of an iteration at once on bondcal's built-in engine
  (``get_engine("builtin", workers=2)``, one batch per class and packing), per class the base
  model of ``bench_identifiability.base_model`` with the class's ``granule.diameter``, packings
  of seeds 1..3 recorded as ``engine_curves`` records them; the features of each sample are
  ``simulated_features``'s: the mean over the packings of each packing curve's features. A sample
  whose run fails or does not crush on some class gets 10 x the observations there (weight ~0).

A "run" here counts as bondcal counts a stored run: one parameter point on one size class, its
3 packings together (bondcal's series study: 40 points x 3 classes = 120 runs). After each
iteration: per parameter the 95 % interval of GrainLearning's weighted samples (weighted 2.5 and
97.5 % quantiles) as a fraction of the coded box, as bondcal's ``width_fraction``; pinned
(<= 0.5), coverage of the truth, the runs so far, the wall time. Per case: the first iteration at
which every GrainLearning width is at most bondcal's on that case, and the same per parameter.

Install: ``pip install --no-deps grainlearning==2.0.5`` (it needs numpy, scipy, scikit-learn and
matplotlib, which bondcal's environment has).

Held-out class: after the last iteration, GrainLearning's estimate (each factor's weighted median
over that iteration's samples) is simulated on the 3.6 mm class (3 packings) and its curve features
(``bench_identifiability.HELD_OUT_FEATURES``) are compared with the mean of that class's measured
repeats, made as ``bench_identifiability`` makes them; bondcal's series study's errors beside
them. ``--held-out-from GL_RESULTS.json`` does only this check for the cases of an earlier run.

Usage::

    python benchmarks/bench_grainlearning.py --bondcal-results RESULTS.json [--cases 0,1] [--seed 0]
        [--samples 30] [--iterations 5] [--out DIR]
    python benchmarks/bench_grainlearning.py --held-out-from GL_RESULTS.json --bondcal-results RESULTS.json

Deterministic for a given seed: Halton's first set, the mixture's ``random_state = seed``, the
engine's numbers (same for any ``workers``).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import tempfile
import time
from importlib.metadata import version
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_identifiability as bi  # noqa: E402

from bondcal.engines import get_engine  # noqa: E402
from bondcal.experiment import compute_targets, read_curves  # noqa: E402
from bondcal.inference.loggp import Box  # noqa: E402
from bondcal.inference.posterior import PINNED_WIDTH  # noqa: E402
from bondcal.study.template import PAPER_FACTORS  # noqa: E402

#: The series study's features (bench_identifiability's last run, ``--features``).
FEATURES = ("crushing_displacement_m", "crushing_load_N", "secant_stiffness_25_N_per_m",
            "secant_stiffness_50_N_per_m", "secant_stiffness_75_N_per_m")
#: Units GrainLearning gets them in (mm, N, N/mm): its likelihood's covariance is diag(obs^2) times a
#: scalar, and scipy's multivariate normal calls it singular when the features span 20 decades (m, N/m).
UNIT_SCALE = np.array([1e3, 1.0, 1e-3, 1e-3, 1e-3])
SIZES_MM = (3.2, 3.6, 3.98, 4.75)
HOLDOUT = 1
#: A failed sample's simulated features, as a multiple of the observations (weight ~0).
FAILED_FACTOR = 10.0


def measured(folder: Path, contact_N: float) -> dict:
    """Per feature the mean, s.d. and count of the repeats in ``folder`` (bondcal's detector)."""
    t = compute_targets(read_curves(sorted(folder.glob("*.csv"))), features=True, contact_threshold_N=contact_N)
    return {k: (float(t.per_curve[k].mean()), float(t.per_curve[k].std(ddof=1)), int(t.per_curve[k].count()))
            for k in FEATURES}


def features_per_packing(runs: list, contact_N: float):
    """(mean, s.d.) over the packings of each feature, as ``simulated_features`` takes the mean; None
    when a run is not ok or has no crushing point."""
    each = bi.packing_features(runs, contact_N)
    if each is None:
        return None
    v = np.array([[e[k] for k in FEATURES] for e in each], float)
    return v.mean(axis=0), v.std(axis=0, ddof=1) if len(each) > 1 else np.zeros(len(FEATURES))


def weighted_quantiles(x: np.ndarray, w: np.ndarray, qs) -> np.ndarray:
    """Quantiles of samples ``x`` with weights ``w`` (the mid-point rule of the weighted CDF)."""
    o = np.argsort(x)
    x, w = x[o], w[o] / w.sum()
    cdf = np.cumsum(w) - 0.5 * w
    return np.interp(qs, cdf, x)


def score_iteration(coded: np.ndarray, w: np.ndarray, box: Box, truth: dict) -> dict:
    """Per factor: weighted 2.5/50/97.5 % quantiles (natural units), width (coded), covered."""
    t = box.encode(np.array([[truth[k] for k in box.keys]]))[0]
    out = {}
    for j, k in enumerate(box.keys):
        lo, med, hi = weighted_quantiles(coded[:, j], w, [0.025, 0.5, 0.975])
        nat = box.decode(np.array([[lo] * box.d, [med] * box.d, [hi] * box.d]))[:, j]
        out[k] = {"width_fraction": float(hi - lo), "median": float(nat[1]), "ci95": [float(nat[0]), float(nat[2])],
                  "covered": bool(lo <= t[j] <= hi), "pinned": bool(hi - lo <= PINNED_WIDTH)}
    return out


def held_out_check(a, case: int, engine, model: dict, curves: Path, runs: dict, point: dict,
                   bondcal: dict | None) -> dict:
    """The held-out class (3.6 mm) predicted at ``point`` (GrainLearning's estimate, SI): per
    feature of ``bench_identifiability.HELD_OUT_FEATURES`` the relative error against the mean of
    the class's measured repeats, made as bench_identifiability makes them; bondcal's series study's
    errors on the same case beside them (from its results), or None."""
    name, d = bi.class_name(SIZES_MM[HOLDOUT] * 1e-3), SIZES_MM[HOLDOUT] * 1e-3
    contact = bi.contact_threshold_N(model)
    bi.make_class(curves / name, runs[name], a.repeats, np.random.default_rng([a.seed, case, HOLDOUT]),
                  a.scatter, a.noise_N)
    measured = bi.measured_features(curves / name, contact)
    held = bi.simulated_features(bi.engine_curves(engine, {**model, "granule.diameter": d}, point, a.packings), contact)
    err = None if held is None else {k: abs(held[k] - measured[k]) / abs(measured[k]) for k in bi.HELD_OUT_FEATURES}
    theirs = None if bondcal is None else bondcal["series"].get("held_out_rel_error")
    return {"class": name, "point": point, "measured": measured, "simulated": held, "rel_error": err,
            "within_5pct": None if err is None else bool(max(err.values()) <= bi.GOAL_HELD_OUT),
            "bondcal_rel_error": theirs}


def median_point(iteration: dict) -> dict:
    """GrainLearning's estimate of one iteration: each factor's weighted median (SI)."""
    return {k: float(iteration["factors"][k]["median"]) for k in PAPER_FACTORS}


def truth_runs(a, case: int, engine):
    """The size classes, the base model and case ``case``'s truth with its runs per class
    (``bench_identifiability.class_curves``; runs None when no draw crushes)."""
    sizes = [(bi.class_name(d * 1e-3), d * 1e-3) for d in SIZES_MM]
    model = bi.base_model("builtin", a.packings)
    truth, runs, attempt = bi.class_curves(SimpleNamespace(seed=a.seed, packings=a.packings), case, engine, model, sizes)
    return sizes, model, truth, runs, attempt


def run_case(a, case: int, out: Path, engine, bondcal: dict | None) -> dict:
    from grainlearning import BayesianCalibration

    t0 = time.perf_counter()
    sizes, model, truth, runs, attempt = truth_runs(a, case, engine)
    fit = [(i, name, d) for i, (name, d) in enumerate(sizes) if i != HOLDOUT]
    contact = bi.contact_threshold_N(model)
    if runs is None:
        return {"case": case, "skipped": f"no crushing in {bi.MAX_DRAWS} draws"}
    if bondcal is not None:
        bt = bondcal["truth"]
        if not all(math.isclose(truth[k], bt[k], rel_tol=1e-9) for k in PAPER_FACTORS):
            raise SystemExit(f"case {case}: the truth differs from the bondcal results' ({truth} vs {bt})")
    curves = out / f"case{case:02d}" / "curves"
    obs = {}
    for i, name, _ in fit:
        bi.make_class(curves / name, runs[name], a.repeats, np.random.default_rng([a.seed, case, i]),
                      a.scatter, a.noise_N)
        obs[name] = measured(curves / name, contact)
    truth_s = time.perf_counter() - t0
    obs_data = np.array([[obs[n][k][0] for _, n, _ in fit] for k in FEATURES]) * UNIT_SCALE[:, None]  # (features, classes)
    rel_sem = np.array([[obs[n][k][1] / math.sqrt(obs[n][k][2]) / obs[n][k][0] for _, n, _ in fit] for k in FEATURES])

    box = Box(PAPER_FACTORS)
    one = {**model, "packing.ensemble": 1, "loading.stop_travel_after_crush": bi.RECORD_AFTER_CRUSH_M}
    log = {"iterations": [], "failed": 0}
    t_gl = time.perf_counter()

    def callback(calib):
        system = calib.system
        coded = np.asarray(system.param_data, float)
        points = box.points(box.decode(coded))
        sim = np.empty((len(points), len(FEATURES), len(fit)))
        rel_pack = np.full((len(points), len(FEATURES), len(fit)), np.nan)
        t1 = time.perf_counter()
        for c, (_, _, d) in enumerate(fit):
            per_seed = [engine.evaluate({**one, "granule.diameter": d, "packing.seed": s}, points)
                        for s in range(1, a.packings + 1)]
            for p in range(len(points)):
                f = features_per_packing([per_seed[s][p] for s in range(a.packings)], contact)
                if f is None:
                    sim[p, :, c] = FAILED_FACTOR * obs_data[:, c]
                    log["failed"] += 1
                else:
                    sim[p, :, c] = f[0] * UNIT_SCALE
                    rel_pack[p, :, c] = f[1] / f[0]
        if system.curr_iter == 0:
            # bondcal's variance per feature and class: SEM^2 + packing s.d.^2 / N (relative), the
            # packing s.d. the median over this iteration's samples; one weight per feature (GL)
            with np.errstate(all="ignore"):
                pack = np.nan_to_num(np.nanmedian(rel_pack, axis=0))  # (features, classes)
            var = rel_sem ** 2 + pack ** 2 / a.packings
            w = np.exp(np.log(var).mean(axis=1))
            system.inv_obs_weight = list(w)
            system.compute_inv_normalized_sigma()
            system.sigma_tol = float(np.exp(np.log(w).mean()))
            log["obs_rel_sd"] = {k: float(math.sqrt(v)) for k, v in zip(FEATURES, w)}
            log["packing_rel_sd"] = {k: [float(x) for x in pack[j]] for j, k in enumerate(FEATURES)}
            log["sigma_tol"] = system.sigma_tol
        system.set_sim_data(sim)
        log["iterations"].append({"samples": len(points), "dem_s": time.perf_counter() - t1})

    calib = BayesianCalibration.from_dict({
        "num_iter": a.iterations,
        "callback": callback,
        "system": {"param_names": list(PAPER_FACTORS), "param_min": [0.0] * box.d, "param_max": [1.0] * box.d,
                   "num_samples": a.samples, "obs_data": obs_data.tolist(), "obs_names": list(FEATURES),
                   "ctrl_data": [d * 1e3 for _, _, d in fit], "ctrl_name": "granule.diameter_mm",
                   "sim_name": f"case{case:02d}"},
        "inference": {"Bayes_filter": {"ess_target": a.ess_target},
                      "sampling": {"max_num_components": a.components, "random_state": a.seed}},
        "save_fig": -1,
    })
    iters, runs_so_far = [], 0
    # BayesianCalibration.run's loop, one iteration at a time, to score each (its own stopping rule kept)
    calib.system.backup_sim_data()
    for it in range(a.iterations):
        with contextlib.redirect_stdout(io.StringIO()):
            stop = calib.run_one_iteration()
        n = log["iterations"][it]["samples"]
        runs_so_far += n * len(fit)
        coded = np.asarray(calib.system.param_data, float)
        w = np.asarray(calib.inference.posterior, float)
        fac = score_iteration(coded, w, box, truth)
        row = {"iteration": it, "samples": n, "runs": runs_so_far, "sigma": float(np.ravel(calib.system.sigma_max)[0]),
               "ess": float(calib.inference.Bayes_filter.ess[-1, 0]), "factors": fac,
               "pinned": sum(r["pinned"] for r in fac.values()), "covered": sum(r["covered"] for r in fac.values()),
               "wall_s": time.perf_counter() - t_gl, "dem_s": log["iterations"][it]["dem_s"]}
        iters.append(row)
        print(f"  case {case} iteration {it}: {runs_so_far} runs, widths "
              + " ".join(f"{r['width_fraction']:.2f}" for r in fac.values())
              + f", pinned {row['pinned']}, covered {row['covered']}/5, sigma {row['sigma']:.3g}, "
              f"{row['wall_s']:.0f} s", flush=True)
        if stop:
            break
    doc = {"case": case, "draw": attempt, "truth": truth, "truth_runs_s": truth_s, "observations": {
        n: {k: {"mean": obs[n][k][0], "sd": obs[n][k][1], "n": obs[n][k][2]} for k in FEATURES} for _, n, _ in fit},
        "obs_rel_sd": log["obs_rel_sd"], "packing_rel_sd": log["packing_rel_sd"], "sigma_tol": log["sigma_tol"],
        "stopped_by_sigma_tol": bool(stop), "failed_class_runs": log["failed"], "iterations": iters,
        "wall_s": time.perf_counter() - t_gl}
    if bondcal is not None:
        s = bondcal["series"]
        bw = {k: s["factors"][k]["width_fraction"] for k in PAPER_FACTORS}
        doc["bondcal"] = {"widths": bw, "pinned": s["pinned"], "covered": s["covered"], "runs": s["runs"],
                          "wall_s": s["wall_s"]}
        first = {}
        for k in PAPER_FACTORS:
            hit = next((r for r in iters if r["factors"][k]["width_fraction"] <= bw[k]), None)
            first[k] = None if hit is None else {"iteration": hit["iteration"], "runs": hit["runs"]}
        hit = next((r for r in iters if all(r["factors"][k]["width_fraction"] <= bw[k] for k in PAPER_FACTORS)), None)
        doc["first_match"] = {"per_factor": first, "all": None if hit is None else
                              {"iteration": hit["iteration"], "runs": hit["runs"]}}
    doc["held_out"] = held_out_check(a, case, engine, model, curves, runs, median_point(iters[-1]), bondcal)
    return doc


def held_out_only(a, stored: dict, out: Path, engine, bondcal: dict) -> dict:
    """The held-out check of a case GrainLearning already ran (``--held-out-from``): the truth runs
    and curves made again (deterministic), nothing of GrainLearning re-run."""
    case = stored["case"]
    _, model, truth, runs, _ = truth_runs(a, case, engine)
    if not all(math.isclose(truth[k], stored["truth"][k], rel_tol=1e-9) for k in PAPER_FACTORS):
        raise SystemExit(f"case {case}: the truth differs from the stored GrainLearning run's")
    doc = dict(stored)
    doc["held_out"] = held_out_check(a, case, engine, model, out / f"case{case:02d}" / "curves", runs,
                                     median_point(stored["iterations"][-1]), bondcal)
    return doc


def print_case(doc: dict) -> None:
    if "skipped" in doc:
        print(f"case {doc['case']}: skipped, {doc['skipped']}")
        return
    keys = list(PAPER_FACTORS)
    short = ["kn", "ks", "sig_c", "tau_c", "R_b"]
    print(f"\ncase {doc['case']} (draw {doc['draw']}): truth " + ", ".join(f"{doc['truth'][k]:.4g}" for k in keys))
    print("observation rel. s.d. per feature (SEM and packings / sqrt(3)): "
          + ", ".join(f"{v:.3f}" for v in doc["obs_rel_sd"].values()) + f"; failed class runs {doc['failed_class_runs']}")
    print("| method | iteration | DEM runs | " + " | ".join(f"width {s}" for s in short)
          + " | pinned | covered | wall s |")
    print("|---|---|---|" + "---|" * len(short) + "---|---|---|")
    if "bondcal" in doc:
        b = doc["bondcal"]
        print(f"| bondcal series | - | {b['runs']} | " + " | ".join(f"{b['widths'][k]:.2f}" for k in keys)
              + f" | {b['pinned']} | {b['covered']}/5 | {b['wall_s']:.0f} |")
    for r in doc["iterations"]:
        print(f"| GrainLearning | {r['iteration']} | {r['runs']} | "
              + " | ".join(f"{r['factors'][k]['width_fraction']:.2f}" for k in keys)
              + f" | {r['pinned']} | {r['covered']}/5 | {r['wall_s']:.0f} |")
    if "first_match" in doc:
        fm = doc["first_match"]
        per = ", ".join(f"{s} " + ("never" if fm["per_factor"][k] is None else
                                   f"it. {fm['per_factor'][k]['iteration']} ({fm['per_factor'][k]['runs']} runs)")
                        for s, k in zip(short, keys))
        allm = "never" if fm["all"] is None else f"iteration {fm['all']['iteration']} ({fm['all']['runs']} runs)"
        print(f"GrainLearning's widths first <= bondcal's: all five {allm}; per parameter: {per}")
    if doc["stopped_by_sigma_tol"]:
        print("GrainLearning stopped itself: its ESS-tuned sigma fell below the observation error (sigma_tol)")
    if "held_out" in doc:
        h = doc["held_out"]
        fmt = lambda e: "not ok" if e is None else ", ".join(f"{100 * v:.1f}" for v in e.values()) + " %"  # noqa: E731
        print(f"held-out class {h['class']} ({', '.join(bi.HELD_OUT_FEATURES)}): GrainLearning's last iteration's "
              f"median {fmt(h['rel_error'])}" + ("" if h["bondcal_rel_error"] is None else
                                                 f"; bondcal series {fmt(h['bondcal_rel_error'])}"))
    sys.stdout.flush()


def parse(argv) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default=None, help="case indices, comma-separated (default 0,1; with "
                    "--held-out-from: its cases)")
    ap.add_argument("--seed", type=int, default=0, help="truth of case c: default_rng([seed, c]); the mixture's seed")
    ap.add_argument("--samples", type=int, default=30, help="GrainLearning samples per iteration (default 30)")
    ap.add_argument("--iterations", type=int, default=5, help="GrainLearning iterations at most (default 5)")
    ap.add_argument("--ess-target", type=float, default=0.3, help="GrainLearning's ess_target (its default 0.3)")
    ap.add_argument("--components", type=int, default=2, help="GrainLearning's max_num_components (default 2)")
    ap.add_argument("--bondcal-results", default=None, help="results.json of bench_identifiability.py --out DIR "
                    "(the series study on the same cases and seed)")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--packings", type=int, default=3)
    ap.add_argument("--scatter", type=float, default=0.05)
    ap.add_argument("--noise-N", type=float, default=0.01)
    ap.add_argument("--workers", type=int, default=2, help="built-in engine threads (numbers do not depend on it)")
    ap.add_argument("--out", default=None, help="write results.json (and the cases' curves) here")
    ap.add_argument("--held-out-from", default=None, help="results.json of an earlier run of this benchmark: only "
                    "the held-out check of its cases (GrainLearning is not run again)")
    a = ap.parse_args(argv)
    a.cases_given = a.cases is not None
    a.cases = [int(c) for c in (a.cases or "0,1").split(",") if c.strip()]
    return a


def main(argv=None) -> int:
    a = parse(argv)
    bondcal = {}
    if a.bondcal_results:
        doc = json.loads(Path(a.bondcal_results).read_text())
        st = doc["settings"]
        want = {"seed": a.seed, "repeats": a.repeats, "packings": a.packings, "holdout": HOLDOUT,
                "sizes": ",".join(f"{d:g}" for d in SIZES_MM), "features": list(FEATURES)}
        bad = {k: (st.get(k), v) for k, v in want.items() if st.get(k) != v}
        if bad or st.get("engine") != "builtin":
            print(f"error: the bondcal results were made with other settings: {bad}", file=sys.stderr)
            return 2
        bondcal = {d["case"]: d for d in doc["cases"] if "skipped" not in d}
    engine = get_engine("builtin", workers=a.workers)
    tmp = None if a.out else tempfile.TemporaryDirectory(prefix="bench-gl-")
    out = Path(a.out or tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    print(f"GrainLearning {version('grainlearning')}; cases {a.cases} (seed {a.seed}); "
          f"{a.samples} samples x at most {a.iterations} iterations; ess_target {a.ess_target}; "
          f"classes {SIZES_MM} mm, {SIZES_MM[HOLDOUT]} held out; {a.packings} packings", flush=True)
    docs = []
    if a.held_out_from:
        prev = json.loads(Path(a.held_out_from).read_text())
        bad = {k: (prev["settings"].get(k), getattr(a, k)) for k in ("seed", "repeats", "packings", "scatter", "noise_N")
               if prev["settings"].get(k) != getattr(a, k)}
        if bad:
            print(f"error: {a.held_out_from} was made with other settings: {bad}", file=sys.stderr)
            return 2
        stored = {d["case"]: d for d in prev["cases"] if "iterations" in d}
        a.cases = [c for c in a.cases if c in stored] if a.cases_given else sorted(stored)
    for case in a.cases:
        if a.held_out_from:
            docs.append(held_out_only(a, stored[case], out, engine, bondcal.get(case)))
        else:
            docs.append(run_case(a, case, out, engine, bondcal.get(case)))
        print_case(docs[-1])
        (out / "results.json").write_text(json.dumps({"settings": vars(a), "cases": docs}, indent=1, default=str))
    if tmp:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
