"""Identifiability benchmark (issue 20): does calibrating on several size classes pin more parameters?

Each case is made by the engine itself: true parameters drawn log-uniformly in the paper's Table 2
box (:data:`bondcal.study.template.PAPER_FACTORS`) with ``numpy.random.default_rng([seed, case])``.
For each size class (``--sizes``, granule diameters in mm) the engine simulates the truth on
``--packings`` packings (seeds 1, 2, ...: the granule-to-granule scatter of the model) and
``--repeats`` tester curves are made from them (repeat ``r`` from packing ``r mod P``), dressed as
a tester records them (:func:`tester_record`): travel and force scaled by one log-normal factor
each (``--scatter``, relative s.d., granule-to-granule scatter beyond the packings), resampled at
1 um steps after 30 um of approach, Gaussian load-cell noise (``--noise-N``), written as Instron
Bluehill 2 CSV files that the study's reader detects. Then two studies per case:

(a) ``two-point``: the ``fast`` profile (sequential method, ``bondcal init --profile fast``) on
    the middle size class alone, targets the crushing displacement and load of its repeats;
(b) ``series``: the same with one ``[[target.series]]`` per fitted class (every class but
    ``--holdout``), each with its ``granule.diameter``; ``--features a,b`` writes
    ``[target] features = [...]`` into this study (for when the sequential method fits more
    curve features than the crushing point).

Per study: the parameters pinned (95 % interval <= 0.5 of the box, log scale), the widths, the
coverage (truth inside the 95 % interval), the DEM runs stored and the wall time, and the
held-out check: the calibrated set (``best.json``) simulated on the held-out class on the same
packings, each curve feature of :data:`HELD_OUT_FEATURES` against the mean of that class's
measured repeats. ``bondcal advise`` runs on (a) with the other size classes as its candidate
tests, and on (b) with its default candidates (0.75 and 1.25 times the size, an ellipsoid, a
faster platen where the DEM stays quasi-static), and the benchmark prints, for each parameter a
study does not pin, what the advisor says (a sensitivity near 0, or a ridge, or the test that
would pin it), and for (b) the count of each verdict.

Per-run cost of the built-in engine (``--engine builtin``): the EDEM-equivalent granule of the
profiles with the platen at 0.1 m/s (``loading.platen_speed``; twice the default, still within
the quasi-static limit of docs/engine.md: 1.7 % / 0.9 % change when halved, and the advisor's
0.1 m/s limit), default spheres (r = 0.25 mm; 140 / 282 / 489 spheres at 3.2 / 3.98 / 4.75 mm,
about 0.3 / 0.8 / 1.7 CPU s a run) and the study's ensemble of ``--packings`` packings.

The analytic engine's diameter only scales its responses (Y1 ~ d, Y2 ~ d^2), so a second size
class there tells nothing about the bond parameters that the first does not: on it the benchmark
checks the machinery, not identifiability gains.

Usage::

    python benchmarks/bench_identifiability.py [--engine analytic|builtin] [--cases 8] [--seed 0]
        [--repeats 20] [--sizes 3.2,3.98,4.75] [--holdout 2] [--packings 3] [--features a,b]
        [--max-runs 40] [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_calibration import with_settings  # noqa: E402

from bondcal.core.errors import BondcalError, InputFileError  # noqa: E402
from bondcal.core.features import curve_features  # noqa: E402
from bondcal.engines import get_engine  # noqa: E402
from bondcal.experiment import compute_targets, read_curves  # noqa: E402
from bondcal.experiment.synthetic import SyntheticCurve, write_bluehill2  # noqa: E402
from bondcal.inference.loggp import Box  # noqa: E402
from bondcal.study.template import EDEM_MODEL, FAST_MAX_RUNS, PAPER_FACTORS, render  # noqa: E402

#: Curve features compared on the held-out class (core/features.py).
HELD_OUT_FEATURES = ("crushing_displacement_m", "crushing_load_N", "secant_stiffness_50_N_per_m",
                     "work_to_crushing_J")
#: The built-in engine's platen speed here (m/s): the quasi-static limit of docs/engine.md.
PLATEN_SPEED_M_PER_S = 0.1
#: Tester record: travel between samples (m), approach before contact (m), platen speed (m/s).
STEP_M, APPROACH_M, TESTER_SPEED_M_PER_S = 1e-6, 30e-6, 5e-5
GOAL_HELD_OUT = 0.05
#: The detector's contact threshold on an unscaled force (N); times ``granule.force_scale`` it is the
#: one the built-in engine applies to its scaled forces, so the curves are read with that (1.05 N).
CONTACT_N = 0.05
#: Travel the truth and held-out runs record past the crushing point (m): the engine's default 50 um
#: can end a record just as its force falls below 70 % of the peak, too close for a tester's detector.
RECORD_AFTER_CRUSH_M = 0.1e-3
STUDIES = ("two-point", "series")
#: Draws per case before it is skipped (a truth must crush in every class on every packing).
MAX_DRAWS = 5


def class_name(d_m: float) -> str:
    """Folder and series name of a size class: ``d3p98mm`` for 3.98 mm."""
    return "d" + f"{d_m * 1e3:g}".replace(".", "p") + "mm"


def base_model(engine: str, packings: int) -> dict:
    """The model of every class but its diameter: the profiles' EDEM granule at the fast platen
    (built-in engine), nothing (analytic: it honours only the diameter)."""
    if engine == "analytic":
        return {}
    return {**EDEM_MODEL, "packing.ensemble": packings, "loading.platen_speed": PLATEN_SPEED_M_PER_S}


def draw_truth(seed: int, case: int, attempt: int = 0) -> dict:
    """True parameters, log-uniform in the paper's box, from ``default_rng([seed, case])`` (a
    redraw after a truth that does not crush: ``default_rng([seed, case, 1000 + attempt])``)."""
    box = Box(PAPER_FACTORS)
    rng = np.random.default_rng([seed, case] + ([1000 + attempt] if attempt else []))
    return box.points(box.decode(rng.random((1, box.d))))[0]


def class_curves(a, case: int, engine, model: dict, sizes: list) -> tuple[dict, dict, int]:
    """(truth, {class: runs}, attempt): the first draw of the case whose runs crush in every class
    on every packing, at most :data:`MAX_DRAWS` draws; ``runs`` is None when none does."""
    for attempt in range(MAX_DRAWS):
        truth = draw_truth(a.seed, case, attempt)
        runs = {}
        for name, d in sizes:
            runs[name] = engine_curves(engine, {**model, "granule.diameter": d}, truth, a.packings)
            if not all(r.ok for r in runs[name]):
                bad = next(r for r in runs[name] if not r.ok)
                print(f"case {case}: draw {attempt} does not crush in {name} ({bad.status}: {bad.message}); "
                      "drawn again", flush=True)
                break
        else:
            return truth, runs, attempt
    return truth, None, attempt


def engine_curves(engine, model: dict, point: dict, packings: int) -> list:
    """The engine's :class:`RunResult` at ``point`` on each packing (seeds 1..P; one for analytic)."""
    if "packing.ensemble" not in model:
        return engine.evaluate(model, [point])
    one = {**model, "packing.ensemble": 1, "loading.stop_travel_after_crush": RECORD_AFTER_CRUSH_M}
    return [engine.evaluate({**one, "packing.seed": s}, [point])[0] for s in range(1, packings + 1)]


def tester_record(rng: np.random.Generator, travel_m, force_N, *, scatter: float, noise_N: float) -> SyntheticCurve:
    """One tester curve from an engine curve (module docstring): log-normal scale of travel and
    force (relative s.d. ``scatter``), 1 um samples after 30 um of approach, load-cell noise (N)."""
    u = np.asarray(travel_m, float) * math.exp(scatter * rng.standard_normal())
    f = np.asarray(force_N, float) * math.exp(scatter * rng.standard_normal())
    x = np.arange(-APPROACH_M, u[-1], STEP_M)
    force = np.interp(x, u, f, left=0.0) + noise_N * rng.standard_normal(x.size)
    travel = x + APPROACH_M
    return SyntheticCurve(travel / TESTER_SPEED_M_PER_S, travel, force, 0, int(np.argmax(force)))


def make_class(folder: Path, runs: list, repeats: int, rng, scatter: float, noise_N: float) -> None:
    """``repeats`` Bluehill CSV files in ``folder``, repeat r dressed from run r mod len(runs)."""
    folder.mkdir(parents=True, exist_ok=True)
    for r in range(repeats):
        run = runs[r % len(runs)]
        c = tester_record(rng, run.travel_m, run.force_top_N, scatter=scatter, noise_N=noise_N)
        write_bluehill2(folder / f"s{r + 1:02d}.csv", c, specimen=str(r + 1))


def contact_threshold_N(model: dict) -> float:
    """The contact threshold (N) the curves are read with: :data:`CONTACT_N` x the force scale."""
    return CONTACT_N * float(model.get("granule.force_scale", 1.0))


def measured_features(folder: Path, contact_N: float) -> dict:
    """Mean of every held-out feature over the repeats in ``folder`` (contact threshold ``contact_N``, N)."""
    t = compute_targets(read_curves(sorted(folder.glob("*.csv"))), features=True, contact_threshold_N=contact_N)
    return {k: float(t.per_curve[k].mean()) for k in HELD_OUT_FEATURES}


def packing_features(runs: list, contact_N: float) -> list[dict] | None:
    """The curve features of each run (one per packing); None when a run is not ok or has no
    crushing point for the detector (contact threshold ``contact_N``, N)."""
    if not all(r.ok for r in runs):
        return None
    try:
        return [curve_features(r.travel_m, r.force_top_N, contact_threshold_N=contact_N) for r in runs]
    except InputFileError:
        return None


def simulated_features(runs: list, contact_N: float) -> dict | None:
    """Mean of every held-out feature over the runs' curves (:func:`packing_features`), or None."""
    each = packing_features(runs, contact_N)
    if each is None:
        return None
    return {k: float(np.mean([e[k] for e in each])) for k in HELD_OUT_FEATURES}


def study_text(engine: str, model: dict, classes: list[tuple[str, float]], *, seed: int, max_runs: int,
               features: list[str], advise: list[tuple[str, float]]) -> str:
    """The study.toml: the fast profile with the benchmark's engine and model, curves of one class
    (as [target] curves) or of several ([[target.series]], each with its diameter)."""
    text = render("fast").replace('name = "builtin"', f'name = "{engine}"')
    lines = [ln for ln in text.split("\n") if not any(ln.startswith(f'"{k}" =') for k in EDEM_MODEL)]
    at = lines.index("[model]") + 1
    one = {"granule.diameter": classes[0][1]} if len(classes) == 1 else {}
    lines[at:at] = [f"{json.dumps(k)} = {json.dumps(v)}" for k, v in {**model, **one}.items()]
    text = with_settings("\n".join(lines), [f"study.seed={seed}", f"sequential.max_runs={max_runs}",
                                             f"target.contact_threshold_N={contact_threshold_N(model)!r}"])
    if len(classes) == 1:
        text = text.replace('curves = ["tests/Specimen_RawData_*.csv"]', f'curves = ["{classes[0][0]}/*.csv"]')
    else:
        text = text.replace('curves = ["tests/Specimen_RawData_*.csv"]\n', "")
        if features:
            # one weight per feature (eq. 7), equal, as the profile's two
            text = with_settings(text, [f"target.features={json.dumps(features)}",
                                        f"inverse.weights={json.dumps([1.0] * len(features))}"])
        text += "".join(f'\n[[target.series]]\nname = "{n}"\ncurves = ["{n}/*.csv"]\n[target.series.model]\n'
                        f'"granule.diameter" = {d!r}\n' for n, d in classes)
    text += "".join(f'\n[[advise.candidate]]\nname = "{n}"\nmodel = {{ "granule.diameter" = {d!r} }}\n'
                    for n, d in advise)
    return text


def run_study(folder: Path, text: str, curves: Path, classes: list[str], advise: bool) -> dict:
    """Write and run one study through the uncertainty stage (and ``bondcal advise``); its figures."""
    import pandas as pd

    from bondcal.study import Study
    from bondcal.study.advise import run_advice
    from bondcal.study.store import Store

    folder.mkdir(parents=True, exist_ok=True)
    for c in classes:
        shutil.copytree(curves / c, folder / c, dirs_exist_ok=True)
    cfg = folder / "study.toml"
    cfg.write_text(text, encoding="utf-8")
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        Study.from_toml(cfg).run(until="uncertainty")
    wall = time.perf_counter() - t0
    with Store.open(folder, readonly=True) as store:
        runs = len(store.all_runs())
    out = {"wall_s": wall, "runs": runs, "best": json.loads((folder / "stages/sequential/best.json").read_text()),
           "intervals": pd.read_csv(folder / "stages/uncertainty/intervals.csv").set_index("factor")}
    if advise:
        t0 = time.perf_counter()
        out["advice"] = run_advice(Study.from_toml(cfg))
        out["advise_s"] = time.perf_counter() - t0
    return out


def score(res: dict, truth: dict, held: dict | None, measured: dict) -> dict:
    """Pinned count, widths, coverage per factor and the held-out errors of one study."""
    iv = res["intervals"]
    rows = {k: {"truth": truth[k], "median": float(iv.loc[k, "median"]), "ci95": [float(iv.loc[k, "ci95_low"]),
                float(iv.loc[k, "ci95_high"])], "width_fraction": float(iv.loc[k, "width_fraction"]),
                "status": str(iv.loc[k, "status"])} for k in PAPER_FACTORS}
    for r in rows.values():
        r["covered"] = bool(r["ci95"][0] <= r["truth"] <= r["ci95"][1])
    err = None if held is None else {k: abs(held[k] - measured[k]) / abs(measured[k]) for k in HELD_OUT_FEATURES}
    return {"factors": rows, "pinned": sum(r["status"] == "pinned down" for r in rows.values()),
            "covered": sum(r["covered"] for r in rows.values()), "held_out_rel_error": err,
            "runs": res["runs"], "wall_s": res["wall_s"], "calibrated_error": res["best"].get("rel_error_weighted")}


def advisor_lines(doc: dict) -> list[str]:
    """Per factor the advisor does not find pinned: what it says."""
    out = []
    for r in doc["factors"]:
        if r["status"] == "pinned down":
            continue
        why = r["reason"] or (f"{r['best']} would take it to {r['width_after']:.2f} of the box "
                              f"({'pinned' if r['pinned_after'] else 'not pinned'})")
        out.append(f"{r['label']} ({r['width_fraction']:.2f}, sensitivity {r['sensitivity']:.2g}): {why}")
    return out


def advisor_verdicts(doc: dict) -> dict[str, str]:
    """Per factor the advisor does not find pinned, its verdict in one word: ``ridge`` (no
    candidate crosses the posterior's ridge), ``insensitive`` (no candidate moves it), ``pinned``
    (the best candidate would pin it) or ``narrowed`` (it would shrink it, not pin it)."""
    out = {}
    for r in doc["factors"]:
        if r["status"] == "pinned down":
            continue
        reason = r["reason"] or ""
        out[r["factor"]] = ("ridge" if "ridge" in reason else "insensitive" if reason
                            else "pinned" if r["pinned_after"] else "narrowed")
    return out


def run_case(a, case: int, out: Path, engine) -> dict:
    """One case: the truth, its curves per class, studies (a) and (b), the held-out check."""
    sizes = [(class_name(d), d) for d in a.sizes_m]
    held_name, held_d = sizes[a.holdout]
    fit = [s for i, s in enumerate(sizes) if i != a.holdout]
    mid = fit[len(fit) // 2]  # the two-point study's class: the middle fitted one
    model = base_model(a.engine, a.packings)
    curves = out / f"case{case:02d}" / "curves"
    t0 = time.perf_counter()
    truth, runs, attempt = class_curves(a, case, engine, model, sizes)
    if runs is None:
        return {"case": case, "truth": truth, "skipped": f"no crushing in {MAX_DRAWS} draws"}
    for i, (name, _) in enumerate(sizes):
        make_class(curves / name, runs[name], a.repeats, np.random.default_rng([a.seed, case, i]), a.scatter, a.noise_N)
    truth_s = time.perf_counter() - t0
    measured = measured_features(curves / held_name, contact_threshold_N(model))
    doc = {"case": case, "draw": attempt, "truth": truth, "truth_runs_s": truth_s, "held_out_class": held_name, "measured": measured}
    # (a)'s advisor: the other size classes; (b)'s: bondcal advise's defaults (0.75x and 1.25x the size,
    # an ellipsoid, a faster platen where quasi-static): does any compression test pin what (b) leaves?
    plans = {"two-point": ([mid], [s for s in sizes if s != mid], [], True),
             "series": (fit, [], a.features, not a.no_series_advice)}
    for label, (classes, advise, features, advised) in plans.items():
        text = study_text(a.engine, model, classes, seed=2021 + case, max_runs=a.max_runs, features=features,
                          advise=advise)
        res = run_study(out / f"case{case:02d}" / label, text, curves, [n for n, _ in classes], advised)
        params = {k: res["best"]["parameters"][k] for k in PAPER_FACTORS}
        held = simulated_features(engine_curves(engine, {**model, "granule.diameter": held_d}, params, a.packings),
                                  contact_threshold_N(model))
        doc[label] = score(res, truth, held, measured)
        if "advice" in res:
            doc[label] |= {"advice": advisor_lines(res["advice"]), "verdicts": advisor_verdicts(res["advice"]),
                           "advise_s": res["advise_s"]}
    return doc


def print_case(doc: dict) -> None:
    if "skipped" in doc:
        print(f"case {doc['case']}: skipped, {doc['skipped']}", flush=True)
        return
    print(f"case {doc['case']}: truth " + ", ".join(f"{v:.4g}" for v in doc["truth"].values())
          + f" (held-out class {doc['held_out_class']})")
    for label in STUDIES:
        s = doc[label]
        err = s["held_out_rel_error"]
        held = "not ok" if err is None else ", ".join(f"{100 * v:.1f}" for v in err.values()) + " %"
        print(f"  {label:9s} pinned {s['pinned']}/5, widths "
              + " ".join(f"{r['width_fraction']:.2f}" for r in s["factors"].values())
              + f", covered {s['covered']}/5, held-out errors {held}, {s['runs']} runs, {s['wall_s']:.0f} s")
    for label in STUDIES:
        for line in doc[label].get("advice", []):
            print(f"    advise ({label}): {line}")
    sys.stdout.flush()


def summary(docs: list[dict]) -> dict:
    """Means over the cases of each study's pinned count, coverage, held-out errors, runs and time."""
    done = [d for d in docs if "skipped" not in d]
    out = {"cases": len(done), "skipped": len(docs) - len(done)}
    for label in STUDIES:
        ss = [d[label] for d in done]
        errs = [max(s["held_out_rel_error"].values()) for s in ss if s["held_out_rel_error"]]
        out[label] = {"mean_pinned": float(np.mean([s["pinned"] for s in ss])) if ss else math.nan,
                      "coverage": sum(s["covered"] for s in ss) / max(5 * len(ss), 1),
                      "held_out_within_5pct": sum(e <= GOAL_HELD_OUT for e in errs),
                      "median_held_out_max_error": float(np.median(errs)) if errs else math.nan,
                      "runs": sum(s["runs"] for s in ss), "wall_s": sum(s["wall_s"] for s in ss)}
    out["mean_gain"] = out["series"]["mean_pinned"] - out["two-point"]["mean_pinned"]
    verdicts = [v for d in done for v in d["series"].get("verdicts", {}).values()]
    out["series_unpinned_verdicts"] = {k: verdicts.count(k) for k in ("ridge", "insensitive", "pinned", "narrowed")}
    return out


def print_summary(s: dict) -> None:
    print(f"\n{s['cases']} cases ({s['skipped']} skipped)")
    print("| study | mean pinned of 5 | coverage (goal >= 85 %) | held-out within 5 % (every feature) "
          "| median worst held-out error | DEM runs | wall s |")
    print("|---|---|---|---|---|---|---|")
    for label in STUDIES:
        r = s[label]
        print(f"| {label} | {r['mean_pinned']:.2f} | {100 * r['coverage']:.0f} % | {r['held_out_within_5pct']}/{s['cases']} "
              f"| {100 * r['median_held_out_max_error']:.1f} % | {r['runs']} | {r['wall_s']:.0f} |")
    print(f"gain: {s['mean_gain']:+.2f} parameters pinned on average (goal >= +2)")
    v = s.get("series_unpinned_verdicts") or {}
    if sum(v.values()):
        print(f"series study, the {sum(v.values())} (case, factor) pairs it leaves unpinned, by the advisor's "
              f"candidates (other sizes, an ellipsoid, a faster platen): {v['ridge']} on a ridge no candidate "
              f"crosses, {v['insensitive']} moved by no candidate, {v['pinned']} pinned by one, "
              f"{v['narrowed']} narrowed but not pinned")


def write_csv(path: Path, docs: list[dict]) -> None:
    """One row per (case, study, factor): truth, median, 95 % interval, width, status, covered."""
    import csv

    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "study", "factor", "truth", "median", "ci95_low", "ci95_high", "width_fraction",
                    "status", "covered", "runs", "wall_s"])
        for d in docs:
            for label in STUDIES if "skipped" not in d else ():
                s = d[label]
                for k, r in s["factors"].items():
                    w.writerow([d["case"], label, k, r["truth"], r["median"], *r["ci95"], r["width_fraction"],
                                r["status"], r["covered"], s["runs"], f"{s['wall_s']:.1f}"])


def parse(argv) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--engine", choices=("analytic", "builtin"), default="analytic")
    ap.add_argument("--cases", type=int, default=None, help="cases (default 8; --quick 1)")
    ap.add_argument("--first-case", type=int, default=0, help="index of the first case (to split a run over processes)")
    ap.add_argument("--seed", type=int, default=0, help="truth of case c: default_rng([seed, c])")
    ap.add_argument("--repeats", type=int, default=None, help="curves per size class (default 20; --quick 5)")
    ap.add_argument("--sizes", default="3.2,3.98,4.75", help="three or more granule diameters (mm); the series "
                    "study fits all but --holdout")
    ap.add_argument("--holdout", type=int, default=2, help="index in --sizes of the held-out class (default the last)")
    ap.add_argument("--packings", type=int, default=None, help="built-in engine: packings per class and point "
                    "(default 3; --quick 1)")
    ap.add_argument("--scatter", type=float, default=0.05, help="relative s.d. of each curve's travel and force scale")
    ap.add_argument("--noise-N", type=float, default=0.01, help="load-cell noise s.d. (N)")
    ap.add_argument("--features", default="", help="comma-separated [target] features of the series study")
    ap.add_argument("--max-runs", type=int, default=None, help=f"runs per study (default {FAST_MAX_RUNS}; --quick 16)")
    ap.add_argument("--quick", action="store_true", help="a smoke run: 1 case, 5 repeats, 1 packing, 16 runs")
    ap.add_argument("--out", default=None, help="keep every study folder, results.json and results.csv here")
    ap.add_argument("--no-series-advice", action="store_true", help="skip bondcal advise on the series study")
    a = ap.parse_args(argv)
    a.cases = a.cases or (1 if a.quick else 8)
    a.repeats = a.repeats or (5 if a.quick else 20)
    a.packings = a.packings or (1 if a.quick else 3)
    a.max_runs = a.max_runs or (16 if a.quick else FAST_MAX_RUNS)
    a.features = [f.strip() for f in a.features.split(",") if f.strip()]
    try:
        a.sizes_m = [float(v) * 1e-3 for v in a.sizes.split(",")]
    except ValueError:
        ap.error(f"--sizes: diameters in mm separated by commas, got {a.sizes!r}")
    if len(a.sizes_m) < 3 or not all(v > 0 for v in a.sizes_m) or not 0 <= a.holdout < len(a.sizes_m):
        ap.error(f"--sizes needs three or more positive diameters (mm) and --holdout an index among them; got "
                 f"{a.sizes!r}, {a.holdout}")
    return a


def main(argv=None) -> int:
    a = parse(argv)
    engine = get_engine(a.engine)
    tmp = None if a.out else tempfile.TemporaryDirectory(prefix="bench-ident-")
    out = Path(a.out or tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    print(f"engine {a.engine}; {a.cases} cases (seed {a.seed}), sizes {a.sizes} mm, {a.repeats} repeats, "
          f"{a.packings if a.engine == 'builtin' else 1} packing(s), at most {a.max_runs} runs per study; "
          f"folders in {out}", flush=True)
    if a.engine == "analytic":
        print("note: the analytic engine's diameter only scales its responses, so extra size classes cannot "
              "pin more parameters on it (a check of the machinery)", flush=True)
    docs, t0 = [], time.perf_counter()
    try:
        for case in range(a.first_case, a.first_case + a.cases):
            docs.append(run_case(a, case, out, engine))
            print_case(docs[-1])
    except BondcalError as exc:  # a study refused (e.g. --features before [target] features exists)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    s = summary(docs) | {"total_wall_s": time.perf_counter() - t0}
    print_summary(s)
    print(f"total wall {s['total_wall_s']:.0f} s (truth curves, both studies, the advisor and the held-out runs)")
    (out / "results.json").write_text(json.dumps({"settings": {k: v for k, v in vars(a).items()}, "summary": s,
                                                  "cases": docs}, indent=1, default=str))
    write_csv(out / "results.csv", docs)
    if tmp:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
