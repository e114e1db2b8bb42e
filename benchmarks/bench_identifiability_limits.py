"""What limits identifiability: the packing spread, the surrogate's variance, or the data?

Reads the study folders that ``benchmarks/bench_identifiability.py --out DIR`` kept and samples each
study's posterior again from its stored runs (nothing is simulated), with the likelihood changed
one term at a time (docs/calibration.md, "Uncertainty of the calibrated parameters": the variance
of ln T is the targets' spread^2 + packing spread^2 / N + the GP's predictive variance):

* ``stored``: as the study's uncertainty stage computes it;
* ``N x F``: the packing spread of an ensemble ``F`` times larger (the per-packing spread kept);
* ``exact GP``: the GP's predictive variance set to 0 (an exact surrogate of the same runs);
* ``N x F, exact GP``: both;
* ``data only``: no packing spread and an exact GP: what the repeats' standard error alone allows.

The variants other than ``stored`` are bounds, not calibrations: an exact GP is an idealisation,
and a larger ensemble would also move the runs' means. Per variant it prints the parameters
pinned (95 % interval <= 0.5 of the box) per case and on average, and the coverage (the true
value inside the 95 % interval) over the (case, parameter) pairs.

Usage::

    python benchmarks/bench_identifiability_limits.py DIR [DIR ...] [--study series|two-point] [--factor 4]
        [--json OUT]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import bondcal.inference.posterior as P  # noqa: E402
from bondcal.cli import main as cli  # noqa: E402
from bondcal.inference.loggp import Box, LogResponseGP, ok_mask, response_matrix  # noqa: E402
from bondcal.inference.posterior import PINNED_WIDTH  # noqa: E402


class ExactGP:
    """A fitted :class:`LogResponseGP` whose predictive variance is 0 (the same means)."""

    def __init__(self, gp: LogResponseGP):
        self.gp = gp

    def predict(self, U):
        mu, var = self.gp.predict(U)
        return mu, np.zeros_like(var)

    def nugget_(self):
        return self.gp.nugget_()

    def describe(self):
        return self.gp.describe()


def variants(factor: int):
    """Variant name -> (ensemble factor, exact GP, packing spread kept)."""
    return {"stored": (1, False, True), f"N x {factor}": (factor, False, True), "exact GP": (1, True, True),
            f"N x {factor}, exact GP": (factor, True, True), "data only": (1, True, False)}


def resample(study: Path, factor: int) -> dict:
    """The posterior of every variant of one stored study (``{variant: PosteriorResult}``)."""
    real = P.posterior
    got: dict = {}

    def wrapped(space, X, Y, targets, **kw):
        box = space if isinstance(space, Box) else Box(space)
        names = list(P._spreads(targets))
        Xm = box.matrix(X)
        Ym = response_matrix(Y, names, len(Xm))
        ok = ok_mask(Ym, kw.get("status"))
        lv = kw.get("log_var")
        lv = None if lv is None else np.atleast_2d(np.asarray(lv, float))[ok]
        # the GP the stage's posterior fits for itself (same runs, seed, log_var): fitted once, shared
        gp = LogResponseGP(seed=kw.get("seed", 0)).fit(box.encode(Xm[ok]), Ym[ok], log_var=lv)
        out = got["stored"] = real(space, X, Y, targets, **kw, gp=gp)
        for name, (f, exact, pack) in variants(factor).items():
            if name == "stored":
                continue
            args = {**kw, "n_packings": f * kw.get("n_packings", 1)}
            if not pack:
                args["packing_rel_sd"] = None
            got[name] = real(space, X, Y, targets, **args, gp=ExactGP(gp) if exact else gp)
        return out

    tmp = Path(tempfile.mkdtemp(prefix="bondcal-limits-"))
    try:
        shutil.copytree(study, tmp / "s", ignore=shutil.ignore_patterns("store.lock"))
        P.posterior = wrapped
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            try:
                cli(["run", str(tmp / "s" / "study.toml"), "--from", "uncertainty", "--until", "uncertainty",
                     "--no-progress"])
            except SystemExit:
                pass  # exit 4 (a study that did not reach the tolerance) still has its posterior
    finally:
        P.posterior = real
        shutil.rmtree(tmp, ignore_errors=True)
    if not got:
        raise SystemExit(f"{study}: the uncertainty stage computed no posterior (see its stages/uncertainty)")
    return got


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+", help="--out folders of bench_identifiability.py (each with results.json)")
    ap.add_argument("--study", default="series", choices=("series", "two-point"))
    ap.add_argument("--factor", type=int, default=4, help="ensemble factor of the 'N x F' variants (default 4)")
    ap.add_argument("--json", default=None, metavar="OUT")
    a = ap.parse_args(argv)
    names = list(variants(a.factor))
    per: dict[str, list] = {n: [] for n in names}
    out = []
    for d in map(Path, a.dirs):
        doc = json.loads((d / "results.json").read_text())
        for case in doc["cases"]:
            folder = d / f"case{case['case']:02d}" / a.study
            truth = case["truth"]
            posts = resample(folder, a.factor)
            row = {"case": case["case"], "study": str(folder)}
            print(f"case {case['case']} ({folder})")
            for n in names:
                p = posts[n]
                keys = list(p.factors)
                w = np.array([p.width_fraction[k] for k in keys])
                cov = [bool(p.ci95[k][0] <= truth[k] <= p.ci95[k][1]) for k in keys]
                pinned = int((w <= PINNED_WIDTH).sum())
                per[n].append((pinned, cov))
                row[n] = {"width": w.tolist(), "pinned": pinned, "covered": cov}
                print(f"  {n:<18} widths {' '.join(f'{v:.2f}' for v in w)}  pinned {pinned}  covered {sum(cov)}/{len(cov)}",
                      flush=True)
            out.append(row)
    print("\n| likelihood | mean pinned of 5 | coverage | per case pinned |\n|---|---|---|---|")
    for n in names:
        pins = [p for p, _ in per[n]]
        cov = [c for _, cs in per[n] for c in cs]
        print(f"| {n} | {np.mean(pins):.3g} | {100 * np.mean(cov):.1f} % | {', '.join(map(str, pins))} |")
    if a.json:
        Path(a.json).write_text(json.dumps({"factor": a.factor, "study": a.study, "cases": out}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
