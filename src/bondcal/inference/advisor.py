"""Test-design advisor: the expected reduction of each factor's 95 % interval by one extra test series.

Method (docs/calibration.md, "Test-design advisor"): a linear-Gaussian update of the posterior.

* ``S`` is the covariance of the posterior samples in coded units (``u`` in [0, 1] per factor,
  geometric for positive factors: a log scale).
* A candidate test ``c`` (the study's model with overrides: another size, shape, speed) is
  linearised at the posterior median: ``J_c[i, j] = d ln Y_i / d u_j``, from engine runs under
  the candidate's model (:func:`step_points`, :func:`jacobian`: one run at the median and one
  forward step per factor).
* Its noise covariance ``R_c`` is diagonal: the relative s.d. of each measured response that the
  posterior used (the targets' SEM or s.d., plus the packing spread), on the assumption that the
  new series is measured with the same relative spread as the study's own.
* The updated covariance is ``S' = (S^-1 + J_c^T R_c^-1 J_c)^-1``, computed in the Woodbury form
  ``S - S J^T (J S J^T + R)^-1 J S`` (no inverse of a nearly singular S). The expected 95 %
  width after the series is the width now times ``sqrt(S'_jj / S_jj)``, its reduction
  ``1 - sqrt(S'_jj / S_jj)``. This treats the posterior as Gaussian and the responses as linear
  over it; a factor that is not identified has a nearly uniform marginal cut by the box, so its
  expected width is a rough guide, not a promise.

Per factor the advisor also gives its largest sensitivity over the candidates,
``max_c max_i |J_c[i, j]| / sigma_i``: the change of ln Y across the factor's whole box, in noise
s.d. Below :data:`NOISE_SENSITIVITY` no compression test in the list moves it. A factor that
moves the responses yet gains less than :data:`MIN_REDUCTION` from every candidate lies on a
ridge: the posterior's widest eigen-direction through it is one along which no candidate's
responses change (:func:`advise`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from bondcal.inference.posterior import PARTNER_CORRELATION, PINNED_WIDTH, PosteriorResult
from bondcal.inference.text import direction_label, factor_label

#: Coded step (fraction of the box) of the forward differences: large enough that a DEM run's
#: packing scatter does not swamp the change, small enough for the power laws to stay near linear.
DEFAULT_STEP = 0.2
#: Least sensitivity (change of ln Y across the whole box, in noise s.d.) that moves a factor.
NOISE_SENSITIVITY = 1.0
#: Least expected reduction of a width (fraction) that counts as help.
MIN_REDUCTION = 0.10
#: Reductions within this of the best are ties, won by the first candidate in the list.
TIE = 0.005
#: Posterior s.d. of an eigen-direction (fraction of the prior's) from which it is a ridge.
RIDGE_SD_RATIO = 0.25
_PRIOR_SD = 1.0 / math.sqrt(12.0)


def step_points(median_coded: Sequence[float], step: float = DEFAULT_STEP) -> tuple[np.ndarray, np.ndarray]:
    """The coded points of a forward-difference Jacobian: the median, then one step per factor.

    Parameters
    ----------
    median_coded : (d,) array
        The posterior median, coded (0..1).
    step : float
        Coded step (0 < step <= 0.5); a factor within ``step`` of the box's top steps down instead.

    Returns
    -------
    points : (d + 1, d) array
        Row 0 the median, row j + 1 the median with factor j stepped.
    steps : (d,) array
        The signed coded step of each factor.
    """
    u = np.clip(np.asarray(median_coded, float), 0.0, 1.0)
    if not 0 < step <= 0.5:
        raise ValueError(f"step must be in (0, 0.5], got {step!r}")
    steps = np.where(u + step <= 1.0, step, -step)
    pts = np.repeat(u[None, :], len(u) + 1, axis=0)
    pts[1:] += np.diag(steps)
    return pts, steps


def jacobian(responses: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """``J[i, j] = d ln Y_i / d u_j`` from the responses (SI, > 0) at :func:`step_points`.

    Parameters
    ----------
    responses : (d + 1, k) array
        Row 0 at the median, row j + 1 with factor j stepped.
    steps : (d,) array
        The signed coded steps.
    """
    ln = np.log(np.asarray(responses, float))
    return ((ln[1:] - ln[0]) / np.asarray(steps, float)[:, None]).T


def updated_covariance(S: np.ndarray, J: np.ndarray, noise_sd: np.ndarray) -> np.ndarray:
    """``(S^-1 + J^T R^-1 J)^-1`` with ``R = diag(noise_sd^2)``, in the Woodbury form.

    Parameters
    ----------
    S : (d, d) array
        Covariance of the factors now (coded).
    J : (k, d) array
        Sensitivities of ln Y to the coded factors.
    noise_sd : (k,) array
        Relative s.d. of each response (the s.d. of its ln).
    """
    S = np.asarray(S, float)
    J = np.atleast_2d(np.asarray(J, float))
    R = np.diag(np.asarray(noise_sd, float) ** 2)
    SJt = S @ J.T
    out = S - SJt @ np.linalg.solve(J @ SJt + R, SJt.T)
    return 0.5 * (out + out.T)


def width_ratio(S: np.ndarray, S_new: np.ndarray) -> np.ndarray:
    """``sqrt(S'_jj / S_jj)``: the expected 95 % width after the series over the width now."""
    d0, d1 = np.diag(S), np.diag(S_new)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(np.clip(d1, 0.0, None) / d0)
    return np.where(d0 > 0, np.minimum(r, 1.0), 1.0)


@dataclass
class Advice:
    """What the advisor says (see the module docstring); JSON-ready via :meth:`to_dict`.

    ``factors``: one dict per factor (``factor``, ``label``, ``width_fraction``, ``status``,
    ``best``, ``width_after``, ``reduction``, ``pinned_after``, ``sensitivity``, ``reason``);
    ``candidates``: per candidate its name, description, Jacobian, sensitivities, width ratios;
    ``correlations``: the pairs with |r| >= :data:`~bondcal.inference.posterior.PARTNER_CORRELATION`;
    ``dropped``: candidates left out, with why.
    """

    factors: list
    candidates: list
    correlations: list
    noise_rel_sd: dict
    step: float
    dropped: list = field(default_factory=list)
    lines: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"format": "bondcal-advice", "version": 1, "factors": self.factors, "candidates": self.candidates,
                "correlations": self.correlations, "noise_rel_sd": self.noise_rel_sd, "step": self.step,
                "dropped": self.dropped, "lines": self.lines}

    def to_text(self) -> str:
        """The table a user reads (``bondcal advise``): one row per factor, then the reasons, the
        correlations and the dropped candidates."""
        return advice_text(self.to_dict())


def advise(post: PosteriorResult, jacobians: Mapping[str, np.ndarray], noise_rel_sd: Mapping[str, float], *,
           responses: Sequence[str], descriptions: Mapping[str, str] | None = None, step: float = DEFAULT_STEP,
           dropped: Sequence[dict] = (), baselines: Sequence[str] = ("repeat",)) -> Advice:
    """The expected interval reduction of each candidate test, and what it leaves.

    Parameters
    ----------
    post : PosteriorResult
        The study's posterior (its coded samples give ``S``).
    jacobians : dict
        Candidate name -> (k, d) ``d ln Y / d u`` (:func:`jacobian`), rows in ``responses`` order,
        columns in ``post.factors`` order.
    noise_rel_sd : dict
        Response -> relative s.d. of a measured series (dimensionless).
    responses : sequence of str
        The responses of the Jacobians' rows.
    descriptions : dict, optional
        Candidate name -> one line on what it changes.
    step : float
        The coded step the Jacobians were taken with (recorded).
    dropped : sequence of dict
        Candidates left out (``name``, ``why``), recorded.
    baselines : sequence of str
        The candidates that repeat a test the study has (``repeat``; with test series one per
        series): the line "no candidate beats the study's test repeated" compares with the best of them.
    """
    keys = list(post.factors)
    U = np.asarray(post.samples_coded, float)
    if U.ndim != 2 or U.shape[1] != len(keys) or len(U) < len(keys) + 2:
        raise ValueError(f"the posterior holds {len(U)} samples of {len(keys)} factors; too few for a covariance")
    S = np.cov(U.T).reshape(len(keys), len(keys))
    sigma = np.array([max(float(noise_rel_sd[r]), 1e-6) for r in responses])
    labels = [factor_label(k, None) for k in keys]
    cands = []
    for name, J in jacobians.items():
        J = np.atleast_2d(np.asarray(J, float))
        ratio = width_ratio(S, updated_covariance(S, J, sigma))
        sens = np.max(np.abs(J) / sigma[:, None], axis=0)
        cands.append({"name": name, "description": (descriptions or {}).get(name, ""),
                      "jacobian": J.tolist(), "sensitivity": sens.tolist(), "width_ratio": ratio.tolist(),
                      "directions": _direction_gain(S, J, sigma)})
    rows = [_factor_row(post, j, k, labels, cands, S) for j, k in enumerate(keys)]
    corr = np.asarray(post.correlation, float)
    pairs = [{"a": keys[a], "b": keys[b], "r": float(corr[a, b])}
             for a in range(len(keys)) for b in range(a + 1, len(keys)) if abs(corr[a, b]) >= PARTNER_CORRELATION]
    lines = [f"{r['label']}: {r['reason']}" for r in rows if r["reason"]]
    lines += _baseline_line(cands, rows, baselines)
    return Advice(rows, cands, pairs, {r: float(s) for r, s in zip(responses, sigma)}, float(step),
                  list(dropped), lines)


def _baseline_line(cands: list[dict], rows: list[dict], baselines: Sequence[str] = ("repeat",)) -> list[str]:
    """The line saying that no candidate beats the study's test(s) repeated (``baselines``: the
    best of them on each factor), when so."""
    base = [c for c in cands if c["name"] in baselines]
    others = [c for c in cands if c["name"] not in baselines]
    if not base or not others:
        return []
    best = np.min([c["width_ratio"] for c in base], axis=0)
    better = [r["label"] for j, r in enumerate(rows)
              if any(best[j] - c["width_ratio"][j] >= MIN_REDUCTION / 2 for c in others)]
    if better:
        return []
    names = ", ".join(f"'{c['name']}'" for c in base)
    what = "test repeated" if len(base) == 1 else "tests repeated"
    does = "does" if len(base) == 1 else "do"
    return [f"No candidate shrinks an interval by {100 * MIN_REDUCTION / 2:.0f} points more than the study's {what} "
            f"({names}) {does}: with this engine the other tests change the responses' level, not their "
            f"sensitivities to the factors."]


def _direction_gain(S: np.ndarray, J: np.ndarray, sigma: np.ndarray) -> list[dict]:
    """Per eigen-direction of S: its s.d. (fraction of the prior's) and the expected ratio of its
    s.d. after the candidate (``sqrt(v' S' v / v' S v)``)."""
    evals, evecs = np.linalg.eigh(S)
    S_new = updated_covariance(S, J, sigma)
    out = []
    for i in range(len(evals) - 1, -1, -1):
        v = evecs[:, i]
        now = float(v @ S @ v)
        after = float(v @ S_new @ v)
        out.append({"vector": v.tolist(), "sd_ratio": math.sqrt(max(evals[i], 0.0)) / _PRIOR_SD,
                    "ratio_after": math.sqrt(max(after, 0.0) / now) if now > 0 else 1.0})
    return out


def _factor_row(post: PosteriorResult, j: int, key: str, labels: list[str], cands: list[dict], S: np.ndarray) -> dict:
    """The advice on factor ``j``: the best candidate, its expected width, and why none helps."""
    w = float(post.width_fraction[key])
    row = {"factor": key, "label": labels[j], "width_fraction": w, "status": post.status[key], "best": None,
           "width_after": w, "reduction": 0.0, "pinned_after": w <= PINNED_WIDTH, "sensitivity": 0.0, "reason": ""}
    if not cands:
        return row
    red = [1.0 - c["width_ratio"][j] for c in cands]
    b = next(i for i, r in enumerate(red) if r >= max(red) - TIE)  # ties: the first in the list
    sens = max(c["sensitivity"][j] for c in cands)
    after = w * cands[b]["width_ratio"][j]
    row |= {"best": cands[b]["name"], "width_after": after, "reduction": red[b],
            "pinned_after": after <= PINNED_WIDTH, "sensitivity": sens}
    if w <= PINNED_WIDTH or red[b] >= MIN_REDUCTION:
        return row
    if sens < NOISE_SENSITIVITY:
        row["reason"] = (f"no compression test in the list moves it: across its whole box it changes ln of a response "
                         f"by at most {sens:.2g} noise s.d. (sensitivity near 0)")
        return row
    row["reason"] = _ridge_reason(j, labels, cands, S, red[b])
    return row


def _ridge_reason(j: int, labels: list[str], cands: list[dict], S: np.ndarray, best: float) -> str:
    """The reason line of a factor that moves the responses yet shrinks by less than MIN_REDUCTION."""
    evals, evecs = np.linalg.eigh(S)
    i = int(np.argmax(evals * evecs[j] ** 2))  # the direction carrying most of its variance
    v = evecs[:, i] * (1 if evecs[np.argmax(np.abs(evecs[:, i])), i] > 0 else -1)
    big = sorted([(abs(c), m, c) for m, c in enumerate(v) if abs(c) >= 0.1], reverse=True)  # the small parts make the ridge
    sd = math.sqrt(max(evals[i], 0.0)) / _PRIOR_SD
    k = len(evals) - 1 - i  # index in the candidates' direction lists (widest first)
    gain = max(1.0 - c["directions"][k]["ratio_after"] for c in cands)
    ridge = "a ridge" if sd >= RIDGE_SD_RATIO else "a narrow ridge"
    return (f"it moves the responses, but the posterior is {ridge} along {direction_label(big, labels)} (s.d. "
            f"{100 * sd:.0f} % of the prior's), which no test in the list shrinks by more than {100 * gain:.0f} %: "
            f"every one sees these factors in the combination the study's test fixes already (best "
            f"{100 * best:.0f} % on {labels[j]})")


def advice_text(doc: Mapping) -> str:
    """The advice (an :meth:`Advice.to_dict` document) as the lines ``bondcal advise`` prints."""
    rows = doc["factors"]
    head = f"{'factor':<44}{'width':>7}  {'status':<20}{'best test':<14}{'width after':>12}{'reduction':>11}{'sens.':>8}"
    box = "the factorial's range (paper method)" if doc.get("method") == "paper" else "the screening box"
    out = [f"identifiability (95 % interval as a fraction of {box}, log scale) and the best extra series:", head]
    for r in rows:
        name = r["label"] if r["label"] == r["factor"] else f"{r['label']} ({r['factor']})"
        after = f"{r['width_after']:.2f}" + (" pinned" if r["pinned_after"] and r["status"] != "pinned down" else "")
        out.append(f"{name:<44}{r['width_fraction']:>7.2f}  {r['status']:<20}{r['best'] or '-':<14}{after:>12}"
                   f"{100 * r['reduction']:>10.0f}%{r['sensitivity']:>8.2g}")
    out += list(doc.get("lines") or [])
    for p in doc.get("correlations") or []:
        out.append(f"correlation {factor_label(p['a'], None)} - {factor_label(p['b'], None)}: {p['r']:+.2f}")
    noise = ", ".join(f"{k} {100 * v:.2g} %" for k, v in (doc.get("noise_rel_sd") or {}).items())
    out.append(f"noise of a series (relative s.d., as the posterior used): {noise}")
    for c in doc["candidates"]:
        out.append(f"candidate {c['name']}: {c['description']}")
    for dr in doc.get("dropped") or []:
        out.append(f"dropped {dr['name']}: {dr['why']}")
    out.append("width after: the expected 95 % width after the best series (linear-Gaussian update); sens.: the "
               "largest change of ln Y across the factor's box over the candidates, in noise s.d.")
    return "\n".join(out)
