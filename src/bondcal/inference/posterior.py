"""Uncertainty of the calibrated parameters: a posterior over the factors from the surrogate.

Model. The GP of :class:`bondcal.inference.loggp.LogResponseGP` is fitted to every ``ok`` run. It predicts,
at factors theta, a normal distribution of ln Y_i with mean mu_i(theta) and variance
s2_GP,i(theta); the nugget is included, so the variance is that of one new run. The likelihood of
the measured target T_i is normal in ln T_i::

    ln T_i ~ N(mu_i(theta),  (SE_i / T_i)^2  +  (s_pack,i / Y_i)^2 / N  +  s2_GP,i(theta))

* ``SE_i = sd_i / sqrt(n_i)`` is the **standard error of the mean** of the n repeats, by default.
  The calibrated parameters are those whose model reproduces the *mean* crushing point, as the
  paper calibrates to the mean of its 20 repeats. The uncertainty about that mean is its standard
  error. The repeats' s.d. measures how much one granule differs from another, which one
  parameter set cannot represent. ``spread="sd"`` uses the s.d. instead, for a "which parameters
  could a single granule have" reading; its intervals are wider by sqrt(n).
* ``s_pack,i`` is the relative s.d. of a response over packings (a packing ensemble), and N is the
  packings each run averaged. One packing (N = 1) with a measured spread adds the whole packing
  scatter: the model at theta is then known only to within it. Without a measured spread the
  term is 0, and the packing scatter stays a hidden offset.
* ``s2_GP`` is the surrogate's own predictive variance. Far from the runs it is large, so the
  posterior there is wide rather than falsely precise.

The prior is uniform on the factor box in coded units. These are geometric for positive factors
(:class:`bondcal.inference.loggp.Box`), that is log-uniform. Sampling uses emcee's affine-invariant
ensemble, vectorised and seeded (the same inputs and seed give the same samples). The walkers
start from the most likely points of a Sobol set over the box.

Outputs (:class:`PosteriorResult`, JSON-ready): per factor the median and the central 95 %
interval; the correlation matrix (coded units); identifiability. A factor whose interval covers
at most half of the box (coded, so on a log scale for positive factors) is "pinned down", as
issue 20 states identifiability; one covering >= 75 % (a uniform marginal covers 95 %) is "not
identified"; between, "weakly constrained". A posterior eigen-direction whose s.d. is >= 50 % of the prior's (1/sqrt(12) coded) is an
unidentified direction. Each factor also gets one sentence (:mod:`bondcal.inference.text`), and
there is a corner plot (:func:`bondcal.inference.plots.corner_plot`).
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from bondcal.core.errors import ConfigError, check_number
from bondcal.inference.loggp import Box, LogResponseGP, ok_mask, response_matrix
from bondcal.inference.text import (
    direction_label,
    factor_label,
    factor_sentence,
    factor_unit,
    format_value,
    partner_clause,
    posterior_text,
)

#: Interval width (fraction of the coded box) from which a factor is "not identified".
UNIDENTIFIED_WIDTH = 0.75
#: ... and up to which (inclusive) it is "pinned down" (between: "weakly constrained").
PINNED_WIDTH = 0.50
#: |correlation| (coded) from which two factors are said to trade off.
PARTNER_CORRELATION = 0.7
#: Posterior s.d. of an eigen-direction, as a fraction of the prior's, from which it is unidentified.
UNIDENTIFIED_DIRECTION = 0.5
_PRIOR_SD = 1.0 / math.sqrt(12.0)

SPREADS = ("sem", "sd")


@dataclass(frozen=True)
class TargetSpread:
    """A measured target: mean, sample s.d. and number of repeats (SI).

    ``sd`` NaN or 0 with ``n`` 1 means "no spread known" (a very small floor is used).
    """

    value: float
    sd: float = 0.0
    n: int = 1

    @classmethod
    def from_targets(cls, result) -> dict[str, "TargetSpread"]:
        """From a :class:`bondcal.experiment.targets.TargetResult`: displacement and load."""
        sd_d = result.std_displacement_m if math.isfinite(result.std_displacement_m) else 0.0
        sd_f = result.std_load_N if math.isfinite(result.std_load_N) else 0.0
        return {"crushing_displacement_m": cls(float(result.displacement_m), float(sd_d), int(result.n)),
                "crushing_load_N": cls(float(result.load_N), float(sd_f), int(result.n))}


def _spreads(targets: Mapping) -> dict[str, TargetSpread]:
    out = {}
    for k, v in targets.items():
        if isinstance(v, TargetSpread):
            t = v
        elif isinstance(v, Mapping):
            t = TargetSpread(float(v["value"]), float(v.get("sd", 0.0) or 0.0), int(v.get("n", 1)))
        else:
            t = TargetSpread(float(v))
        check_number(t.value, f"target {k}", "the posterior", lo=0)
        if not (t.sd >= 0 or math.isnan(t.sd)):
            raise ConfigError(f"The s.d. of target {k} must be >= 0. Got {t.sd!r}.")
        check_number(t.n, f"repeats of target {k}", "the posterior", lo=1, lo_closed=True, integer=True)
        out[k] = t
    if not out:
        raise ConfigError("The posterior needs at least one target.")
    return out


def packing_rel_sd_from(mean, sd, names) -> dict[str, float]:
    """Median over runs of the relative packing s.d. (``sd / mean``) of each response: the
    ``packing_rel_sd`` of :func:`posterior`, from :func:`bondcal.inference.sequential.ensemble_mean`."""
    mean = np.atleast_2d(np.asarray(mean, float))
    sd = np.atleast_2d(np.asarray(sd, float))
    with np.errstate(all="ignore"):
        rel = np.where(mean > 0, sd / mean, np.nan)
    out = {}
    for j, k in enumerate(names):
        col = rel[:, j][np.isfinite(rel[:, j])]
        out[k] = float(np.median(col)) if col.size else 0.0
    return out


@dataclass
class PosteriorResult:
    """Posterior of the factors (see the module docstring). Everything is JSON-ready via
    :meth:`to_dict`; :meth:`from_dict` reads it back."""

    factors: list
    box: dict
    median: dict
    ci95: dict
    width_fraction: dict
    status: dict
    correlation: list
    directions: list
    sentences: dict
    targets: dict
    settings: dict
    diagnostics: dict
    samples_coded: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))

    @property
    def unidentified(self) -> list[str]:
        """Factors whose interval covers most of the box."""
        return [k for k in self.factors if self.status[k] == "not identified"]

    def samples(self) -> np.ndarray:
        """Posterior samples in natural units (m, d)."""
        return Box.from_dict(self.box).decode(self.samples_coded)

    def to_text(self) -> str:
        """One line per factor (the sentences), then the unidentified directions (``summary()``
        of a stage outcome is a dict; text is ``to_text`` throughout)."""
        return posterior_text(self.factors, self.sentences, self.directions)

    def to_dict(self, max_samples: int = 2000) -> dict:
        S = self.samples_coded
        if len(S) > max_samples:
            S = S[np.linspace(0, len(S) - 1, max_samples).round().astype(int)]
        return {"format": "bondcal-posterior", "version": 1, "factors": self.factors, "box": self.box,
                "median": self.median, "ci95": {k: list(v) for k, v in self.ci95.items()},
                "width_fraction": self.width_fraction, "status": self.status, "correlation": self.correlation,
                "directions": self.directions, "sentences": self.sentences, "targets": self.targets,
                "settings": self.settings, "diagnostics": self.diagnostics,
                "samples_coded": np.round(S, 6).tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "PosteriorResult":
        if d.get("format") != "bondcal-posterior" or d.get("version") != 1:
            raise ConfigError("Not a bondcal posterior (format 'bondcal-posterior', version 1).")
        kw = {k: d[k] for k in ("factors", "box", "median", "width_fraction", "status", "correlation",
                                "directions", "sentences", "targets", "settings", "diagnostics")}
        return cls(ci95={k: tuple(v) for k, v in d["ci95"].items()},
                   samples_coded=np.asarray(d.get("samples_coded") or np.zeros((0, len(d["factors"]))), float), **kw)


def posterior(space, X, Y, targets: Mapping, *, status=None, packing_rel_sd: Mapping[str, float] | None = None,
              n_packings: int = 1, spread: str = "sem", log_var=None, symbols: Mapping[str, str] | None = None,
              units: Mapping[str, str] | None = None, walkers: int | None = None, steps: int = 1500,
              burn: int = 500, thin: int = 5, seed: int = 0, gp: LogResponseGP | None = None) -> PosteriorResult:
    """Sample the posterior of the factors given the runs and the measured targets.

    Parameters
    ----------
    space : dict or Box
        Factor key -> (lo, hi), SI: the prior's box.
    X, Y, status :
        The runs: factors ((n, d) array or point dicts), responses ((n, k) array or dicts/None),
        statuses (optional; only ``ok`` runs are used).
    targets : dict
        Response -> :class:`TargetSpread`, a dict ``{"value", "sd", "n"}`` or a plain value.
    packing_rel_sd : dict, optional
        Response -> relative s.d. of one packing's response (ensemble spread / mean).
    n_packings : int
        Packings each run averages (the ensemble size).
    spread : {"sem", "sd"}
        Use the standard error of the mean (default) or the repeats' s.d.
    log_var : (n, k) array, optional
        Known variance of each run's ln Y (for the GP fit; see :mod:`bondcal.inference.sequential`).
    symbols, units : dict, optional
        Factor -> short label (default X1.. for the paper's keys, else the key) and unit (default
        from :mod:`bondcal.core.parameters`), for the sentences.
    walkers, steps, burn, thin : int
        emcee's ensemble (default max(32, 4 d) walkers), its length, burn-in and thinning.
    seed : int
    gp : LogResponseGP, optional
        A GP already fitted to these runs in this box's coding (else fitted here).

    Returns
    -------
    PosteriorResult
    """
    import emcee

    owner = "the posterior"
    box = space if isinstance(space, Box) else Box(space)
    tg = _spreads(targets)
    names = list(tg)
    if spread not in SPREADS:
        raise ConfigError(f"spread must be one of {', '.join(SPREADS)}. Got {spread!r}.")
    n_packings = check_number(n_packings, "n_packings", owner, lo=1, lo_closed=True, integer=True)
    steps = check_number(steps, "steps", owner, lo=10, lo_closed=True, integer=True)
    burn = check_number(burn, "burn", owner, lo=0, lo_closed=True, integer=True)
    thin = check_number(thin, "thin", owner, lo=1, lo_closed=True, integer=True)
    if burn >= steps:
        raise ConfigError(f"burn = {burn} must be smaller than steps = {steps} in {owner}.")
    Xm = box.matrix(X)
    Ym = response_matrix(Y, names, len(Xm))
    ok = ok_mask(Ym, status)
    if ok.sum() < 3:
        raise ConfigError(f"The posterior needs at least 3 ok runs; got {int(ok.sum())}.")
    U = box.encode(Xm[ok])
    d = box.d
    lv = None if log_var is None else np.atleast_2d(np.asarray(log_var, float))[ok]

    t_val = np.array([tg[k].value for k in names])
    rel = []
    for k in names:
        t = tg[k]
        s = t.sd if math.isfinite(t.sd) else 0.0
        s = s / math.sqrt(t.n) if spread == "sem" else s
        rel.append(s / t.value)
    obs_var = np.maximum(np.array(rel) ** 2, 1e-10)
    pack = np.array([float((packing_rel_sd or {}).get(k, 0.0) or 0.0) for k in names])
    obs_var = obs_var + pack ** 2 / n_packings
    lnT = np.log(t_val)

    with threadpool_limits(limits=1, user_api="blas"):
        if gp is None:
            gp = LogResponseGP(seed=seed).fit(U, Ym[ok], log_var=lv)

        def log_prob(P):
            P = np.atleast_2d(P)
            out = np.full(len(P), -np.inf)
            inside = np.all((P >= 0.0) & (P <= 1.0), axis=1)
            if inside.any():
                mu, var = gp.predict(P[inside])
                v = var + obs_var
                out[inside] = -0.5 * np.sum((lnT - mu) ** 2 / v + np.log(v), axis=1)
            return out

        from scipy.stats import qmc

        nw = max(32, 4 * d) if walkers is None else check_number(walkers, "walkers", owner, lo=2 * d, lo_closed=True, integer=True)
        rng = np.random.default_rng([seed, 11])
        C = qmc.Sobol(d=d, scramble=True, seed=rng).random_base2(12)
        lp = log_prob(C)
        start = C[np.argsort(-lp, kind="stable")[:nw]]
        sampler = emcee.EnsembleSampler(nw, d, log_prob, vectorize=True)
        sampler.random_state = np.random.RandomState(seed).get_state()
        sampler.run_mcmc(start, steps, progress=False)
        chain = sampler.get_chain(discard=burn, thin=thin, flat=True)
        acc = float(np.mean(sampler.acceptance_fraction))
        logging.disable(logging.WARNING)  # emcee logs a warning for chains shorter than 50 tau
        try:
            with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
                # a walker stuck at one point has a zero variance: emcee divides by it (NaN tau,
                # taken care of by nanmax below) with a RuntimeWarning on every sequential study
                warnings.simplefilter("ignore", RuntimeWarning)
                tau_max = float(np.nanmax(sampler.get_autocorr_time(discard=burn, quiet=True)))
        except Exception:  # noqa: BLE001 - emcee raises for chains too short to estimate
            tau_max = float("nan")
        finally:
            logging.disable(logging.NOTSET)
        nug = gp.nugget_()

    return summarise(box, chain, names=names, targets=tg, symbols=symbols, units=units, settings={
        "spread": spread, "n_packings": n_packings, "packing_rel_sd": {k: float(p) for k, p in zip(names, pack)},
        "walkers": nw, "steps": steps, "burn": burn, "thin": thin, "seed": seed,
        "likelihood": "normal in ln T; variance = target spread^2 + packing spread^2 / N + GP predictive variance"},
        diagnostics={"acceptance_fraction": acc, "autocorr_time_max": tau_max, "n_samples": int(len(chain)),
                     "n_runs": int(ok.sum()), "obs_rel_sd": {k: float(math.sqrt(v)) for k, v in zip(names, obs_var)},
                     "gp_nugget_rel_sd": {k: float(math.sqrt(max(v, 0))) for k, v in zip(names, nug)},
                     "gp": gp.describe()})


def identifiability(width: float) -> str:
    """Status of a factor whose 95 % interval is ``width`` of the coded box: "pinned down" (<=
    :data:`PINNED_WIDTH`), "not identified" (>= :data:`UNIDENTIFIED_WIDTH`) or "weakly constrained"."""
    if width <= PINNED_WIDTH:
        return "pinned down"
    return "not identified" if width >= UNIDENTIFIED_WIDTH else "weakly constrained"


def summarise(box: Box, chain: np.ndarray, *, names=(), targets=None, symbols=None, units=None,
              settings=None, diagnostics=None) -> PosteriorResult:
    """Intervals, correlation, identifiability and sentences from coded samples (m, d)."""
    keys = box.keys
    d = box.d
    q = np.quantile(chain, [0.025, 0.5, 0.975], axis=0)
    nat = box.decode(q)
    width = q[2] - q[0]
    cov = np.cov(chain.T).reshape(d, d)
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    corr = cov / np.outer(sd, sd)
    evals, evecs = np.linalg.eigh(cov)
    labels = {k: factor_label(k, symbols) for k in keys}
    status, sentences, median, ci, wf = {}, {}, {}, {}, {}
    for j, k in enumerate(keys):
        w = float(width[j])
        st = identifiability(w)
        status[k] = st
        median[k] = float(nat[1, j])
        ci[k] = (float(nat[0, j]), float(nat[2, j]))
        wf[k] = w
        u = factor_unit(k, units)
        lo_s, hi_s = format_value(nat[0, j], u, 4), format_value(nat[2, j], u, 4)
        name = labels[k] if labels[k] == k else f"{labels[k]} ({k})"
        partner = ""
        others = [(abs(corr[j, i]), i) for i in range(d) if i != j]
        if others:
            c, i = max(others)
            if c >= PARTNER_CORRELATION:
                partner = partner_clause(labels[keys[i]], corr[j, i])
        sentences[k] = factor_sentence(name, st, lo_s, hi_s, w, partner)
    directions = []
    for i in range(d - 1, -1, -1):
        v = evecs[:, i]
        v = v * (1 if v[np.argmax(np.abs(v))] > 0 else -1)
        ratio = float(math.sqrt(max(evals[i], 0.0)) / _PRIOR_SD)
        big = [(abs(c), j, c) for j, c in enumerate(v) if abs(c) >= 0.3]
        big.sort(reverse=True)
        label = direction_label(big, [labels[k] for k in keys])
        directions.append({"vector": [float(c) for c in v], "sd_ratio": ratio, "label": label,
                           "unidentified": ratio >= UNIDENTIFIED_DIRECTION})
    tdict = {k: {"value": t.value, "sd": t.sd, "n": t.n} for k, t in (targets or {}).items()}
    return PosteriorResult(factors=list(keys), box=box.to_dict(), median=median, ci95=ci, width_fraction=wf,
                           status=status, correlation=corr.tolist(), directions=directions, sentences=sentences,
                           targets=tdict, settings=dict(settings or {}), diagnostics=dict(diagnostics or {}),
                           samples_coded=np.asarray(chain, float))


def from_training_runs(model, targets: Mapping[str, float], *, target_sd: Mapping[str, float] | None = None,
                       repeats: int = 1, bounds: Mapping[str, tuple[float, float]] | None = None,
                       seed: int = 0) -> PosteriorResult:
    """The posterior of a trained surrogate's factors, from the runs it was trained on.

    What ``bondcal invert --intervals`` prints. Every bondcal surrogate keeps its training runs
    (``X_train_``, ``Y_train_``, ``factor_names_``, ``response_names_``); the posterior fits its
    own GP of ln Y to them (:func:`posterior`), whatever the surrogate's kind.

    Parameters
    ----------
    model : fitted bondcal surrogate
    targets : dict
        Response -> measured value (SI); every response of the model that is given.
    target_sd : dict, optional
        Response -> s.d. of the measured value over its repeats (SI). Default: 1 % of the value
        (the default ``[calibration] tolerance``: the intervals are then where the runs say the
        model meets the target within about 1 %).
    repeats : int
        Repeats behind each target (the standard error of the mean is ``sd / sqrt(repeats)``).
    bounds : dict, optional
        Factor -> (lo, hi) SI of the prior; default the training range of each factor.
    seed : int
    """
    names = list(getattr(model, "factor_names_", []) or [])
    resp = list(getattr(model, "response_names_", []) or [])
    X = np.asarray(getattr(model, "X_train_", np.zeros((0, 0))), float)
    Y = np.asarray(getattr(model, "Y_train_", np.zeros((0, 0))), float)
    if not names or X.shape[0] < 3 or X.shape[1] != len(names):
        raise ConfigError("The surrogate holds no training runs to form a posterior from (at least 3 are needed).")
    unknown = [k for k in targets if k not in resp]
    if unknown:
        raise ConfigError(f"Target {unknown[0]!r} is not a response of the surrogate ({', '.join(resp)}).")
    for k in (bounds or {}):
        if k not in names:
            raise ConfigError(f"Bounds for {k!r}, which is not a factor of the surrogate ({', '.join(names)}).")
    box = {k: tuple((bounds or {}).get(k, (float(X[:, j].min()), float(X[:, j].max())))) for j, k in enumerate(names)}
    cols = [resp.index(k) for k in targets]
    sd = dict(target_sd or {})
    spreads = {k: TargetSpread(float(v), float(sd.get(k, 0.01 * abs(float(v)))), int(repeats)) for k, v in targets.items()}
    return posterior(box, X, Y[:, cols], spreads, seed=seed)
