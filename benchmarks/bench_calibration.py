"""Side-by-side calibration benchmark (issue 13, item 4): DEM runs to a verified eq. 7 error.

Targets are made by the engine itself at true parameters drawn (seeded, log-uniform) inside the
paper's Table 2 box. So every target is reachable, and the truth is known for the coverage part.
For each method and target the benchmark counts the runs up to the first run whose simulated
eq. 7 error (weights 0.5/0.5) is below 1 % and below 0.5 %. A "verified" error is that of a real
engine run, never a surrogate's prediction. It also gives each method's wall time.

Methods (all get the same box, log-scaled where the method allows):

* ``sequential``: :class:`bondcal.inference.sequential.SequentialPlanner` (LHS of 10, then GP + EI), batch 1.
* ``quick``, ``paper``, ``fast``: a whole study of that profile (``bondcal init --profile P``),
  with the target values in place of the curves and the benchmark's engine and model. It runs
  through verification (``fast``: through the sequential stage), no report, in a temporary study
  folder. Its runs are counted in the order the store recorded them, and the study's own
  calibrated set (``best.json``: a verified candidate or its best stored run) gives ``calibrated``:
  the eq. 7 error the user is handed. ``runs`` is every run the study stored.
* ``grainlearning``: GrainLearning 2.0.x ``BayesianCalibration`` (iterative Bayesian filter) with
  its documented defaults (``ess_target`` 0.3, one Gaussian-mixture component, Halton start), 15
  samples per iteration (3 x the parameters), the engine as the callback, the GMM seeded. The
  displacement is passed in mm (the paper's unit): in m, scipy finds GrainLearning's 2 x 2
  covariance (1e-7 m^2 against 25 N^2) singular. Its covariance scales with the observations
  squared, so the unit does not change its likelihood otherwise.
* ``tpe`` / ``gp``: optuna's ``TPESampler`` / ``GPSampler`` (defaults, seeded; GPSampler needs
  torch), on the eq. 7 error with log-scaled parameters. A failed run scores 1.0.
* ``lhs``: a random Latin hypercube of ``--max-runs`` points, in order.

Each method stops at 0.5 % or after ``--max-runs`` runs (the paper workflow is what it is). Runs
are cached by point within the process: a point one method has simulated is not simulated again
for another. A cached run's original simulation time is added to the wall time of the method that
reuses it, so each wall time is what the method would cost alone.

``--faces N`` adds N targets made at points near the box's faces (each factor, in turn, within 3 %
of its range from a bound, the others drawn) and its two corners of least and most load (every
factor at its low, every factor at its high).

``--coverage N`` (default 10 on the analytic engine, 0 with ``--quick``) runs the posterior
check. Each of N engine-made targets gets a measured spread: 20 synthetic repeats with 5 % / 8 %
relative s.d. about the engine's responses at the truth. Sequential calibration runs on the
repeats' mean (tolerance 1 %, 25 runs), :func:`bondcal.inference.posterior.posterior` on its runs, and the
benchmark counts the (target, parameter) pairs whose 95 % interval holds the true value.

Usage::

    python benchmarks/bench_calibration.py [--engine analytic|builtin] [--targets N] [--faces N]
        [--max-runs N] [--quick] [--methods sequential,quick,paper,fast,...] [--coverage N] [--seed S]
        [--json OUT]

``grainlearning`` (which pins numpy < 2 in its metadata but runs on numpy 2) installs with
``pip install --no-deps grainlearning==2.0.5``; optuna and torch with ``pip install -e .[bench]``.
A method whose package is missing is reported as skipped.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from bondcal.engines import get_engine  # noqa: E402
from bondcal.inference.loggp import Box, lhs  # noqa: E402
from bondcal.inference.sequential import SequentialPlanner, run_sequential  # noqa: E402
from bondcal.study.template import PAPER_FACTORS as BOX  # noqa: E402  (the paper's Table 2 box, SI)

RESP = ["crushing_displacement_m", "crushing_load_N"]
W = np.array([0.5, 0.5])
SCALE = (1e3, 1.0)  # GrainLearning's units: mm, N
METHODS = ("sequential", "quick", "paper", "fast", "grainlearning", "tpe", "gp", "lhs")
#: Methods that are whole studies of a `bondcal init` profile.
PROFILE_METHODS = ("quick", "paper", "fast")


class Enough(Exception):
    """Raised inside a peer's loop once a run is below the finest threshold."""


class Engine:
    """The engine behind a point cache: ``evaluate(points) -> responses dicts or None``."""

    def __init__(self, name: str, model: dict | None = None):
        self.name = name
        self.model = dict(model or {})
        self.engine = get_engine(name)
        self.cache: dict[tuple, tuple[dict | None, float]] = {}
        self.simulated = 0

    @staticmethod
    def key(p: dict) -> tuple:
        return tuple(float(p[k]) for k in BOX)

    def evaluate(self, points: list[dict]) -> list[tuple[dict | None, float]]:
        todo = [p for p in points if self.key(p) not in self.cache]
        uniq = list({self.key(p): p for p in todo}.values())
        if uniq:
            t0 = time.perf_counter()
            res = self.engine.evaluate(self.model, uniq)
            each = (time.perf_counter() - t0) / len(uniq)
            self.simulated += len(uniq)
            for p, r in zip(uniq, res):
                self.cache[self.key(p)] = (r.responses() if r.ok else None, each)
        return [self.cache[self.key(p)] for p in points]


class Tracker:
    """Counts one method's runs on one target, in order, and the seconds its cached runs cost."""

    def __init__(self, engine: Engine, target: dict, finest: float):
        self.engine = engine
        self.t = np.array([target[k] for k in RESP])
        self.finest = finest
        self.errors: list[float] = []
        self.reused_s = 0.0
        self.t0 = time.perf_counter()
        self.stop_at: int | None = None

    def __call__(self, points: list[dict]) -> list[dict | None]:
        before = set(self.engine.cache)
        out = self.engine.evaluate(points)
        for p, (y, s) in zip(points, out):
            if Engine.key(p) in before:
                self.reused_s += s
            e = math.inf if y is None else float(np.abs(np.array([y[k] for k in RESP]) - self.t) / self.t @ W)
            self.errors.append(e)
        return [y for y, _ in out]

    def runs_to(self, tol: float) -> int | None:
        for i, e in enumerate(self.errors):
            if e < tol:
                return i + 1
        return None

    def done(self) -> bool:
        return any(e < self.finest for e in self.errors)

    def wall(self) -> float:
        return time.perf_counter() - self.t0 + self.reused_s


def draw_targets(engine: Engine, n: int, seed: int) -> list[tuple[dict, dict]]:
    """(truth, responses) pairs at log-uniform points of the box; failed draws are replaced."""
    box = Box(BOX)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        truth = box.points(box.decode(rng.random((1, box.d))))[0]
        y, _ = engine.evaluate([truth])[0]
        if y is not None:
            out.append((truth, y))
    return out


def face_targets(engine: Engine, n: int, seed: int) -> list[tuple[dict, dict]]:
    """(truth, responses) at the box's two corners of least and most load (every factor at its low,
    at its high) and at ``n - 2`` points near its faces: factor ``i % d`` within 3 % of its range
    from its low (even i) or high (odd i) bound, the others drawn (coded uniformly)."""
    box = Box(BOX)
    rng = np.random.default_rng([seed, 11])
    U = [np.zeros(box.d), np.ones(box.d)][: max(n, 0)]
    for i in range(max(n - 2, 0)):
        u = rng.random(box.d)
        u[i % box.d] = 0.03 * rng.random() if i % 2 == 0 else 1.0 - 0.03 * rng.random()
        U.append(u)
    out = []
    for u in U:
        truth = box.points(box.decode(np.asarray(u)[None, :]))[0]
        y, _ = engine.evaluate([truth])[0]
        if y is not None:
            out.append((truth, y))
    return out


# -- methods ---------------------------------------------------------------------------------
def m_sequential(tr: Tracker, target: dict, max_runs: int, seed: int, batch: int = 1) -> dict:
    planner = SequentialPlanner(BOX, target, tolerance=tr.finest * 0.999, max_runs=max_runs, seed=seed,
                                batch_size=batch, stall_runs=0)
    run_sequential(tr, planner)
    return {}


def m_lhs(tr: Tracker, target: dict, max_runs: int, seed: int) -> dict:
    box = Box(BOX)
    pts = box.points(box.decode(lhs(box.d, max_runs, [seed, 99])))
    for p in pts:
        tr([p])
        if tr.done():
            break
    return {}


def m_optuna(tr: Tracker, target: dict, max_runs: int, seed: int, kind: str) -> dict:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed) if kind == "tpe" else optuna.samplers.GPSampler(seed=seed)
    study = optuna.create_study(direction="minimize", sampler=sampler)

    def objective(trial):
        p = {k: trial.suggest_float(k, lo, hi, log=True) for k, (lo, hi) in BOX.items()}
        tr([p])
        e = tr.errors[-1]
        return 1.0 if not math.isfinite(e) else e

    def stop(study, trial):
        if tr.done():
            study.stop()

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        study.optimize(objective, n_trials=max_runs, callbacks=[stop])
    return {}


def m_grainlearning(tr: Tracker, target: dict, max_runs: int, seed: int, num_samples: int = 15) -> dict:
    from grainlearning import BayesianCalibration
    from grainlearning.dynamic_systems import DynamicSystem

    keys = list(BOX)

    def callback(calib):
        P = calib.system.param_data
        pts = [{k: float(v) for k, v in zip(keys, row)} for row in P]
        pts = pts[: max(0, max_runs - len(tr.errors))]
        ys = tr(pts)
        # displacement in mm, load in N (the paper's units): in m, scipy finds GrainLearning's
        # covariance (1e-7 m^2 against 25 N^2) singular. A failed run is given 10 x the target.
        sim = np.array([[[y[k] * s] for k, s in zip(RESP, SCALE)] if y is not None
                        else [[10.0 * target[k] * s] for k, s in zip(RESP, SCALE)] for y in ys])
        if tr.done() or len(tr.errors) >= max_runs:
            raise Enough
        calib.system.set_sim_data(sim)

    calib = BayesianCalibration.from_dict({
        "num_iter": math.ceil(max_runs / num_samples),
        "callback": callback,
        "system": {"system_type": DynamicSystem, "param_names": keys,
                   "param_min": [lo for lo, _ in BOX.values()], "param_max": [hi for _, hi in BOX.values()],
                   "num_samples": num_samples, "obs_names": RESP, "obs_data": [[target[k] * s] for k, s in zip(RESP, SCALE)],
                   "ctrl_data": [1.0], "sim_name": "bondcal"},
        "inference": {"Bayes_filter": {"ess_target": 0.3}, "sampling": {"max_num_components": 1, "random_state": seed}},
        "save_fig": -1,
    })
    devnull = open(os.devnull, "w")
    old = sys.stdout
    sys.stdout = devnull  # GrainLearning prints every iteration
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            calib.run()
    except Enough:
        pass
    finally:
        sys.stdout = old
        devnull.close()
    return {}


def with_settings(text: str, settings: list[str]) -> str:
    """A study.toml with ``SECTION.KEY=VALUE`` settings (TOML values) in place of the profile's."""
    lines = text.split("\n")
    for item in settings:
        name, value = item.split("=", 1)
        section, key = name.split(".", 1)
        at = lines.index(f"[{section}]") + 1
        end = next((i for i in range(at, len(lines)) if lines[i].startswith("[")), len(lines))
        lines = lines[:at] + [ln for ln in lines[at:end] if not ln.startswith(f"{key} =")] + lines[end:]
        lines.insert(at, f"{key} = {value}")
    return "\n".join(lines)


def m_profile(tr: Tracker, target: dict, profile: str, engine_name: str, model: dict,
              settings: list[str] | None = None, keep: Path | None = None) -> dict:
    """A whole study of ``profile`` (with ``settings``) through its calibration; runs in store order.
    ``keep``: the study folder to use and leave behind (default: a temporary one)."""
    from bondcal.study import Study
    from bondcal.study.store import Store
    from bondcal.study.template import EDEM_MODEL, render

    text = render(profile)
    text = text.replace('curves = ["tests/Specimen_RawData_*.csv"]', "# curves: replaced by the values")
    text = text.replace("# crushing_displacement_m = 0.00045", f"crushing_displacement_m = {target[RESP[0]]!r}")
    text = text.replace("# crushing_load_N = 58.668", f"crushing_load_N = {target[RESP[1]]!r}")
    text = text.replace('name = "builtin"', f'name = "{engine_name}"')
    # the study's [model] is the benchmark's model (the profile's EDEM-equivalent granule by default)
    lines = [ln for ln in text.split("\n") if not any(ln.startswith(f'"{k}" =') for k in EDEM_MODEL)]
    at = lines.index("[model]") + 1
    lines[at:at] = [f"{json.dumps(k)} = {json.dumps(v)}" for k, v in model.items()]
    text = with_settings("\n".join(lines), settings or [])
    until = "sequential" if profile == "fast" else "verification"
    with (tempfile.TemporaryDirectory(prefix=f"bench-{profile}-") if keep is None else _kept(keep)) as d:
        cfg = Path(d) / "study.toml"
        cfg.write_text(text, encoding="utf-8")
        t0 = time.perf_counter()
        Study.from_toml(cfg).run(until=until)
        wall = time.perf_counter() - t0
        best = json.loads((Path(d) / "stages" / until / "best.json").read_text())
        net = Path(d) / "stages" / "surrogate" / "model.json"
        surrogate = None
        if net.is_file():  # the PSO-BP network's R per split (pooled, and per response), the chosen kind
            metrics = json.loads(net.read_text())["metrics"]
            chosen = json.loads((Path(d) / "stages" / "surrogate" / "decision.json").read_text())
            surrogate = {"R": metrics["R"], "R_by_output": metrics["R_by_output"],
                         "chosen": chosen.get("value") if isinstance(chosen, dict) else None}
        with Store.open(d, readonly=True) as store:
            runs = store.all_runs()
    for _, r in runs.iterrows():
        y = np.array([r[k] for k in RESP], float)
        tr.errors.append(float(np.abs(y - tr.t) / tr.t @ W) if r["status"] == "ok" else math.inf)
    return {"wall": wall, "calibrated_pct": 100 * float(best["rel_error_weighted"]),
            "source": best.get("source", "sequential" if profile == "fast" else "candidate"), "surrogate": surrogate}


@contextlib.contextmanager
def _kept(folder: Path):
    """A study folder that stays (``--keep``); made when missing."""
    folder.mkdir(parents=True, exist_ok=True)
    yield str(folder)


def available(method: str) -> str | None:
    """None when the method can run, else why not."""
    try:
        if method == "grainlearning":
            import grainlearning  # noqa: F401
        if method in ("tpe", "gp"):
            import optuna  # noqa: F401
        if method == "gp":
            import torch  # noqa: F401
    except ImportError as exc:
        return f"not installed ({exc.name})"
    return None


def run_method(method: str, engine: Engine, target: dict, max_runs: int, seed: int, finest: float,
               settings: list[str] | None = None, keep: Path | None = None) -> dict:
    tr = Tracker(engine, target, finest)
    extra = {}
    if method == "sequential":
        extra = m_sequential(tr, target, max_runs, seed)
    elif method == "lhs":
        extra = m_lhs(tr, target, max_runs, seed)
    elif method in ("tpe", "gp"):
        extra = m_optuna(tr, target, max_runs, seed, method)
    elif method == "grainlearning":
        extra = m_grainlearning(tr, target, max_runs, seed)
    elif method in PROFILE_METHODS:
        extra = m_profile(tr, target, method, engine.name, engine.model, settings, keep)
    wall = extra.get("wall", tr.wall())
    finite = [e for e in tr.errors if math.isfinite(e)]
    return {"runs": len(tr.errors), "to_1pct": tr.runs_to(0.01), "to_0.5pct": tr.runs_to(0.005),
            "best_pct": 100 * min(finite) if finite else None, "wall_s": wall,
            "calibrated_pct": extra.get("calibrated_pct"), "source": extra.get("source"),
            "surrogate": extra.get("surrogate")}


def coverage(engine: Engine, n: int, seed: int, max_runs: int = 25) -> dict:
    """Posterior 95 % intervals against the truth on n engine-made targets with measured spread."""
    from bondcal.inference.posterior import TargetSpread, posterior

    box = Box(BOX)
    rng = np.random.default_rng([seed, 7])
    hits, widths, rows = [], [], []
    for i, (truth, y) in enumerate(draw_targets(engine, n, seed + 1000)):
        tg = {}
        for k, s in zip(RESP, (0.05, 0.08)):
            reps = y[k] * (1.0 + s * rng.standard_normal(20))
            tg[k] = TargetSpread(float(reps.mean()), float(reps.std(ddof=1)), 20)
        tr = Tracker(engine, {k: t.value for k, t in tg.items()}, 0.01)
        planner = SequentialPlanner(BOX, {k: t.value for k, t in tg.items()}, tolerance=0.01, max_runs=max_runs, seed=i)
        res = run_sequential(tr, planner)
        t0 = time.perf_counter()
        post = posterior(box, res.points, res.responses, tg, status=res.status, seed=i)
        cov = {k: bool(post.ci95[k][0] <= truth[k] <= post.ci95[k][1]) for k in BOX}
        hits += list(cov.values())
        widths.append(post.width_fraction)
        rows.append({"target": i + 1, "runs": len(res.points), "covered": cov, "status": post.status,
                     "width_fraction": post.width_fraction, "posterior_s": time.perf_counter() - t0})
    return {"fraction": float(np.mean(hits)), "pairs": len(hits), "rows": rows}


def fmt_runs(v, cap) -> str:
    return f"{v}" if v is not None else f">{cap}"


def _only(ap: argparse.ArgumentParser, text: str | None, n: int) -> set[int]:
    """The 1-based target numbers of ``--only`` (all ``n`` when not given)."""
    if text is None:
        return set(range(1, n + 1))
    try:
        chosen = {int(v) for v in text.split(",") if v.strip()}
    except ValueError:
        ap.error(f"--only: give 1-based target numbers separated by commas (e.g. 4,7,9,10). Got {text!r}.")
    bad = sorted(v for v in chosen if not 1 <= v <= n)
    if bad or not chosen:
        ap.error(f"--only: target numbers must be 1..{n}. Got {text!r}.")
    return chosen


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--engine", choices=("analytic", "builtin"), default="analytic")
    ap.add_argument("--targets", type=int, default=None, help="engine-made targets (default 10; --quick 3)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="profile methods: a study.toml setting (TOML value) in place of the profile's, e.g. "
                         "sequential.n_init=6; repeatable")
    ap.add_argument("--faces", type=int, default=0, help="more targets: the box's 2 load corners and N - 2 near its faces")
    ap.add_argument("--max-runs", type=int, default=None, help="runs per method and target (default 100; --quick 40)")
    ap.add_argument("--quick", action="store_true", help="3 targets, 40 runs per method, no coverage part")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--coverage", type=int, default=None, help="targets of the posterior coverage check")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", choices=("edem", "own"), default="edem",
                    help="builtin engine: the profiles' EDEM-equivalent granule (default) or bondcal's own")
    ap.add_argument("--json", default=None, help="write every figure to this JSON file")
    ap.add_argument("--only", default=None, metavar="I,J,...",
                    help="run only these targets (1-based numbers of the drawn ones, e.g. 4,7,9,10); the others "
                         "are drawn all the same, so target i is the same target with or without --only")
    ap.add_argument("--keep", default=None, metavar="DIR",
                    help="profile methods: leave each study folder in DIR/<method>-<target> (default: temporary)")
    a = ap.parse_args(argv)
    n_targets = a.targets if a.targets is not None else (3 if a.quick else 10)
    max_runs = a.max_runs or (40 if a.quick else 100)
    n_cov = a.coverage if a.coverage is not None else (0 if a.quick or a.engine != "analytic" else 10)
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    for m in methods:
        if m not in METHODS:
            ap.error(f"unknown method {m!r}; choose from {', '.join(METHODS)}")
    from bondcal.study.template import EDEM_MODEL

    engine = Engine(a.engine, EDEM_MODEL if a.engine == "builtin" and a.model == "edem" else {})
    print(f"engine {a.engine} (version {engine.engine.version}, model {a.model if a.engine == 'builtin' else '-'}); {n_targets} targets drawn in the paper's box (seed {a.seed}); "
          f"at most {max_runs} runs per method and target", flush=True)
    targets = draw_targets(engine, n_targets, a.seed) + face_targets(engine, a.faces, a.seed)
    only = _only(ap, a.only, len(targets))
    results: dict[str, list] = {}
    for m in methods:
        why = available(m)
        if why:
            print(f"{m}: skipped, {why}", flush=True)
            continue
        results[m] = []
        for i, (_, y) in enumerate(targets):
            if i + 1 not in only:
                continue
            keep = Path(a.keep) / f"{m}-{i + 1}" if a.keep and m in PROFILE_METHODS else None
            r = run_method(m, engine, y, max_runs, a.seed + i, 0.005, a.set, keep)
            r["target"] = i + 1
            results[m].append(r)
            cal = (f", calibrated {r['calibrated_pct']:.3g} % ({r['source']}) of {r['runs']} runs"
                   if r.get("calibrated_pct") is not None else "")
            print(f"  {m:14s} target {i + 1}{' (face)' if i >= n_targets else ''}: <1 % after "
                  f"{fmt_runs(r['to_1pct'], r['runs'])} runs, <0.5 % after {fmt_runs(r['to_0.5pct'], r['runs'])}, "
                  f"best {r['best_pct']:.3g} %{cal}, {r['wall_s']:.1f} s", flush=True)
    print()
    print("| method | reached < 1 % | calibrated < 1 % | runs to < 1 % (median, max) | runs to < 0.5 % (median) "
          "| per target (< 1 %) | wall s (median) |")
    print("|---|---|---|---|---|---|---|")
    summary = {}
    for m, rs in results.items():
        def med(key, rs=rs):
            v = [r[key] if r[key] is not None else math.inf for r in rs]
            x = float(np.median(v))
            return "> budget" if math.isinf(x) else f"{x:g}"
        hit = sum(r["to_1pct"] is not None for r in rs)
        per = ", ".join(fmt_runs(r["to_1pct"], r["runs"]) for r in rs)
        wall = float(np.median([r["wall_s"] for r in rs]))
        cal = [r["calibrated_pct"] for r in rs if r.get("calibrated_pct") is not None]
        cal_hit = f"{sum(c < 1.0 for c in cal)}/{len(rs)}" if cal else "-"
        worst = max((r["to_1pct"] if r["to_1pct"] is not None else math.inf) for r in rs)
        mx = "> budget" if math.isinf(worst) else f"{worst:g}"
        summary[m] = {"reached_1pct": hit, "calibrated_1pct": cal_hit, "median_to_1pct": med("to_1pct"),
                      "max_to_1pct": mx, "median_to_0.5pct": med("to_0.5pct"), "median_wall_s": wall}
        print(f"| {m} | {hit}/{len(rs)} | {cal_hit} | {med('to_1pct')}, {mx} | {med('to_0.5pct')} | {per} | {wall:.1f} |")
    for m, rs in results.items():
        nets = [r["surrogate"] for r in rs if r.get("surrogate")]
        if nets:
            print(f"\n{m}: PSO-BP network's R per split, median over {len(nets)} studies "
                  "(pooled as the paper prints it | displacement | load); chosen surrogates: "
                  + ", ".join(sorted({str(n['chosen']) for n in nets})))
            for part in ("train", "validation", "test", "all"):
                cols = [[n["R"].get(part) for n in nets]] + [[n["R_by_output"].get(part, {}).get(r) for n in nets]
                                                            for r in RESP]
                print(f"  {part:10s} " + " | ".join(
                    f"{np.median([v for v in c if v is not None]):.3f}" if any(v is not None for v in c) else "-"
                    for c in cols))
    print(f"\nsimulated {engine.simulated} distinct runs in all (a point is simulated once per process)")
    cov = None
    if n_cov:
        cov = coverage(engine, n_cov, a.seed)
        flags = sum(1 for r in cov["rows"] for s in r["status"].values() if s == "not identified")
        print(f"coverage: {100 * cov['fraction']:.0f} % of {cov['pairs']} (target, parameter) 95 % intervals hold "
              f"the truth (goal >= 85 %); {flags} flagged not identified")
        for r in cov["rows"]:
            miss = [k for k, c in r["covered"].items() if not c]
            print(f"  target {r['target']}: {r['runs']} runs, widths "
                  + ", ".join(f"{v:.2f}" for v in r["width_fraction"].values())
                  + (f"; missed {', '.join(miss)}" if miss else ""))
    if a.json:
        Path(a.json).write_text(json.dumps({"engine": a.engine, "engine_version": engine.engine.version, "targets": [t for t, _ in targets], "max_runs": max_runs,
                                            "results": results, "summary": summary, "coverage": cov}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
