"""Posterior of the factors (bondcal.inference.posterior) on the closed-form analytic engine."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest

from bondcal.core.errors import ConfigError
from bondcal.engines.analytic import AnalyticEngine
from bondcal.experiment.targets import TargetResult
from bondcal.inference.loggp import Box, LogResponseGP, lhs
from bondcal.inference.plots import corner_plot
from bondcal.inference.posterior import (
    PINNED_WIDTH,
    UNIDENTIFIED_WIDTH,
    PosteriorResult,
    TargetSpread,
    packing_rel_sd_from,
    posterior,
)
from bondcal.inference.sequential import ensemble_mean
from bondcal.study.template import PAPER_FACTORS as BOX  # the paper's Table 2 box, SI

RESP = ["crushing_displacement_m", "crushing_load_N"]
REPEAT_SD = (0.05, 0.08)  # relative s.d. of the synthetic repeats (displacement, load)


@pytest.fixture(scope="module")
def runs():
    """30 space-filling analytic runs over the box and the GP fitted to them."""
    box = Box(BOX)
    X = box.decode(lhs(5, 30, 0))
    eng = AnalyticEngine()
    Y = np.array([[r.responses()[k] for k in RESP] for r in eng.evaluate({}, box.points(X))])
    return box, X, Y, LogResponseGP(seed=0).fit(box.encode(X), Y)


def synthetic_target(box, rng, n=20):
    """True parameters drawn in the box and 20 repeats about the engine's responses there."""
    truth = box.decode(rng.random((1, 5)))[0]
    y = AnalyticEngine().responses(dict(zip(box.keys, truth)))
    tg = {}
    for k, v, s in zip(RESP, y, REPEAT_SD):
        reps = v * (1.0 + s * rng.standard_normal(n))
        tg[k] = TargetSpread(float(reps.mean()), float(reps.std(ddof=1)), n)
    return truth, tg


def test_coverage_of_the_95_intervals(runs):
    box, X, Y, gp = runs
    rng = np.random.default_rng(3)
    hits = []
    for t in range(10):
        truth, tg = synthetic_target(box, rng)
        p = posterior(box, X, Y, tg, steps=400, burn=150, seed=t, gp=gp)
        for k, v in zip(box.keys, truth):
            lo, hi = p.ci95[k]
            hits.append(lo <= v <= hi)
            # a factor flagged unidentifiable has an interval spanning most of the box
            if p.status[k] == "not identified":
                assert p.width_fraction[k] >= UNIDENTIFIED_WIDTH
            if p.status[k] == "pinned down":
                assert p.width_fraction[k] <= PINNED_WIDTH
    assert np.mean(hits) >= 0.85
    # the analytic engine's load and displacement are dominated by the bond radius (X5): pinned;
    # the critical normal stress (X3) barely matters: not identified
    assert p.status["bond.radius"] == "pinned down"
    assert p.status["bond.critical_normal_stress"] == "not identified"
    assert any(d["unidentified"] for d in p.directions)
    assert "pinned down" in p.sentences["bond.radius"] and "X5" in p.sentences["bond.radius"]


def test_deterministic_and_json_round_trip(runs, tmp_path):
    box, X, Y, gp = runs
    _, tg = synthetic_target(box, np.random.default_rng(8))
    a = posterior(box, X, Y, tg, steps=200, burn=50, seed=4, gp=gp)
    b = posterior(box, X, Y, tg, steps=200, burn=50, seed=4, gp=gp)
    assert a.median == b.median and a.ci95 == b.ci95
    text = json.dumps(a.to_dict())
    c = PosteriorResult.from_dict(json.loads(text))
    assert c.ci95 == a.ci95 and c.status == a.status and c.sentences == a.sentences
    assert c.samples_coded.shape[1] == 5
    assert corner_plot(c, tmp_path / "corner.png", truths=dict(zip(box.keys, X[0]))).stat().st_size > 5000
    # svg_too: both files from one drawing, each the file a call of its own writes (the report's pair)
    import matplotlib

    with matplotlib.rc_context({"svg.hashsalt": "bondcal"}):  # reproducible SVG ids, as the report draws it
        corner_plot(c, tmp_path / "both.png", truths=dict(zip(box.keys, X[0])), svg_too=True)
        corner_plot(c, tmp_path / "corner.svg", truths=dict(zip(box.keys, X[0])))
    undated = [re.sub(rb"<dc:date>[^<]*</dc:date>", b"", (tmp_path / f"{n}.svg").read_bytes()) for n in ("both", "corner")]
    assert (tmp_path / "both.png").read_bytes() == (tmp_path / "corner.png").read_bytes() and undated[0] == undated[1]
    assert len(a.to_text().splitlines()) >= 5


def test_sd_gives_wider_intervals_than_the_standard_error(runs):
    box, X, Y, gp = runs
    _, tg = synthetic_target(box, np.random.default_rng(9))
    sem = posterior(box, X, Y, tg, steps=300, burn=100, seed=0, gp=gp)
    sd = posterior(box, X, Y, tg, steps=300, burn=100, seed=0, gp=gp, spread="sd")
    assert sd.width_fraction["bond.radius"] > 1.5 * sem.width_fraction["bond.radius"]
    # the packing spread (10 % on three packings, from an ensemble) widens it too
    rng = np.random.default_rng(2)
    mean, sd, n = ensemble_mean(Y[None, :, :] * (1.0 + 0.1 * rng.standard_normal((3, *Y.shape))))
    rel = packing_rel_sd_from(mean, sd, RESP)
    assert 0.03 < rel["crushing_load_N"] < 0.2
    pk = posterior(box, X, Y, tg, steps=300, burn=100, seed=0, gp=gp, packing_rel_sd=rel, n_packings=1)
    assert pk.width_fraction["bond.radius"] > 1.5 * sem.width_fraction["bond.radius"]


def test_gp_predictions_match_scikit_learn(runs):
    box, X, Y, gp = runs
    P = np.random.default_rng(1).random((20, 5))
    mu, var = gp.predict(P)
    for j, m in enumerate(gp.models_):
        mean, sd = m.predict(2 * P - 1, return_std=True)
        np.testing.assert_allclose(mu[:, j], mean, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(var[:, j], sd ** 2, rtol=1e-6, atol=1e-14)


def test_target_spread_from_a_target_result():
    tr = TargetResult(per_curve=pd.DataFrame(), displacement_m=4.5e-4, load_N=58.668, std_displacement_m=2e-5,
                      std_load_N=3.0, ci95_displacement_m=(4.4e-4, 4.6e-4), ci95_load_N=(57.0, 60.0), n=20)
    t = TargetSpread.from_targets(tr)
    assert t["crushing_load_N"] == TargetSpread(58.668, 3.0, 20)
    assert t["crushing_displacement_m"].n == 20


def test_bad_input(runs):
    box, X, Y, gp = runs
    tg = {"crushing_displacement_m": 4.5e-4, "crushing_load_N": 60.0}
    with pytest.raises(ConfigError, match="spread"):
        posterior(box, X, Y, tg, spread="ci")
    with pytest.raises(ConfigError, match="at least 3 ok runs"):
        posterior(box, X[:2], Y[:2], tg)
    with pytest.raises(ConfigError, match="burn"):
        posterior(box, X, Y, tg, steps=100, burn=100)
    with pytest.raises(ConfigError, match="target crushing_load_N"):
        posterior(box, X, Y, {"crushing_load_N": -1.0})
