"""The test-design advisor on a finished study: candidate tests, their runs through the store, the advice files.

``bondcal advise DIR`` (docs/calibration.md, "Test-design advisor"). It needs the study's posterior
(``stages/uncertainty/posterior.json``, either ``[calibration] method``). Each candidate test is the
study's model with overrides (``[[advise.candidate]]``, else :func:`default_candidates`) checked by
:meth:`~bondcal.study.config.StudyConfig.with_model`. Its runs, the posterior median and one
forward step per factor (:func:`bondcal.inference.advisor.step_points`), are planned in the
study's store under the label ``advise@<name>`` and simulated by :class:`~bondcal.study.campaign.Campaigns`
on the candidate's config: they are stored, resumable and never simulated twice. The math is
:func:`bondcal.inference.advisor.advise`.

Files: ``DIR/advice/advice.json`` (:meth:`~bondcal.inference.advisor.Advice.to_dict` plus the
candidates' models and run ids, the settings and ``posterior_digest``, the hash of the
``posterior.json`` it was computed from, so a later posterior marks it stale) and
``DIR/advice/advice.csv`` (one row per factor). No stage reads them; the report tables them.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..atomic import atomic_write_text
from ..columns import RESPONSE_NAMES
from ..core.errors import BondcalError, ConfigError, InputFileError, shell_word

if TYPE_CHECKING:
    from ..inference.posterior import PosteriorResult
    from .config import StudyConfig
    from .runner import Study

ADVICE_DIR = "advice"
#: Platen speed up to which the built-in DEM stays quasi-static (docs/engine.md, "Loading speed"):
#: a faster default candidate would measure inertia, not the bonds, and is dropped.
QUASI_STATIC_SPEED_M_PER_S = 0.1
#: The default candidates' factors: a smaller and a larger sieve class, the flattened shape, a faster platen.
SIZE_FACTORS = {"smaller": 0.75, "larger": 1.25}
FLAT_AXIS = 0.7
SPEED_FACTOR = 10.0
#: The default candidate that repeats the study's test (with test series: ``repeat-<series>``).
REPEAT = "repeat"


@dataclass(frozen=True)
class Candidate:
    """A candidate test series: ``name``, its model ``overrides`` (SI), a one-line ``description``
    and the study's ``config`` with that model."""

    name: str
    overrides: dict
    description: str
    config: "StudyConfig"


def _describe(overrides: dict) -> str:
    from ..inference.text import factor_unit, format_value

    if not overrides:
        return "the study's test again (another series of granules)"
    return ", ".join(f"{k} = {format_value(v, factor_unit(k, None), 4)}" if isinstance(v, float) else f"{k} = {v}"
                     for k, v in overrides.items())


def _default_overrides(model: dict) -> list[tuple[str, dict]]:
    """(name, overrides) of the default candidates, from the study's model."""
    out: list[tuple[str, dict]] = [(REPEAT, {})]
    axes = ("granule.axis_x", "granule.axis_y", "granule.axis_z")
    ellipsoid = model["granule.shape"] == "ellipsoid"
    for name, f in SIZE_FACTORS.items():
        out.append((name, {a: f * float(model[a]) for a in axes} if ellipsoid
                    else {"granule.diameter": f * float(model["granule.diameter"])}))
    if ellipsoid:
        d = math.prod(float(model[a]) for a in axes) ** (1 / 3)
        out.append(("sphere", {"granule.shape": "sphere", "granule.diameter": d}))
    else:
        d = float(model["granule.diameter"])
        out.append(("ellipsoid", {"granule.shape": "ellipsoid", "granule.axis_x": d, "granule.axis_y": d,
                                  "granule.axis_z": FLAT_AXIS * d}))
    out.append(("faster", {"loading.platen_speed": SPEED_FACTOR * float(model["loading.platen_speed"])}))
    return out


def _volume_diameter(model: dict) -> float:
    """The diameter of the sphere of the granule's volume (m)."""
    if model["granule.shape"] == "ellipsoid":
        return math.prod(float(model[a]) for a in ("granule.axis_x", "granule.axis_y", "granule.axis_z")) ** (1 / 3)
    return float(model["granule.diameter"])


def _series_overrides(config: "StudyConfig") -> list[tuple[str, dict, str]]:
    """(name, overrides, description) of the default candidates of a study with test series.

    The tests the study has are its series, not ``[model]``'s granule (which none of them may
    have measured): each series again (``repeat-<series>``), a granule 0.75 times the smallest
    series' and 1.25 times the largest's (the next sieve classes out), and the other shape and
    the faster platen of the first series. Each overrides over that series' own model table.
    """
    out = [(f"{REPEAT}-{s.name}", dict(s.model_table), f"the series '{s.name}' again (another series of granules)")
           for s in config.series]
    first = config.series[0]
    by_size = sorted(config.series, key=lambda s: _volume_diameter(s.config.model))
    base = {"smaller": by_size[0], "larger": by_size[-1]}  # the other tests: of the first series
    for name, _ in _default_overrides(first.config.model)[1:]:
        s = base.get(name, first)
        own = dict(_default_overrides(s.config.model))[name]
        out.append((name, {**s.model_table, **own}, f"{_describe(own)} (the series '{s.name}' otherwise)"))
    return out


def repeated_test(cfg: "StudyConfig", config: "StudyConfig") -> str | None:
    """What test of the study a candidate's config ``cfg`` repeats: ``"the series 'NAME'"`` when
    its model is that series', ``"the study's test"`` when it is the study's own (no series);
    None for a new test."""
    for s in config.series:
        if cfg.model == s.config.model:
            return f"the series '{s.name}'"
    return "the study's test" if not config.series and cfg.model == config.model else None


def candidates(config: "StudyConfig") -> tuple[list[Candidate], list[dict]]:
    """The candidate tests: ``[[advise.candidate]]`` when given, else :func:`default_candidates`.

    Returns
    -------
    (candidates, dropped)
        ``dropped``: the default candidates left out, ``{"name", "why"}`` each (a key the engine
        does not honour, a platen too fast to stay quasi-static).
    """
    given = (config.advise or {}).get("candidates")
    if not given:
        return default_candidates(config)
    out = []
    for c in given:
        cfg = config.with_model(c["model"], f"{config.path} [[advise.candidate]] {c['name']!r} model")
        same = repeated_test(cfg, config)
        note = f" (the same test as {same}: a repeat, no new test)" if same else ""
        out.append(Candidate(c["name"], dict(c["model"]), _describe(c["model"]) + note, cfg))
    return out, []


def default_candidates(config: "StudyConfig") -> tuple[list[Candidate], list[dict]]:
    """The study's test again, granules 0.75 and 1.25 times the size, the other shape (an
    ellipsoid of axes 1 : 1 : 0.7 of the diameter, flat along the loading axis, or the sphere of
    an ellipsoid's volume) and a platen 10 times as fast; those the engine refuses, or too fast
    to stay quasi-static (:data:`QUASI_STATIC_SPEED_M_PER_S`), dropped with why. With test
    series the tests are the series' (:func:`_series_overrides`), not ``[model]``'s granule."""
    from ..engines import engine_class
    from ..engines.base import refused_keys
    from .series import check_budget

    out, dropped = [], []
    cls = engine_class(config.engine_name)
    tests = (_series_overrides(config) if config.series
             else [(name, over, _describe(over)) for name, over in _default_overrides(config.model)])
    for name, over, description in tests:
        refused = refused_keys(cls, {**config.model, **over}, config.factors)
        if refused:
            dropped.append({"name": name, "why": f"the '{config.engine_name}' engine does not honour "
                            f"{', '.join(refused)}"})
            continue
        speed = over.get("loading.platen_speed")
        if speed is not None and speed > QUASI_STATIC_SPEED_M_PER_S:
            dropped.append({"name": name, "why": f"loading.platen_speed = {speed:.3g} m/s is above the "
                            f"{QUASI_STATIC_SPEED_M_PER_S:g} m/s up to which the DEM stays quasi-static "
                            f"(docs/engine.md): it would measure inertia, not the bonds"})
            continue
        try:
            cfg = config.with_model(over, f"the default candidate {name!r}")
            if cfg.engine_name == "builtin":
                check_budget(cfg, f"the default candidate {name!r}")
        except ConfigError as exc:
            dropped.append({"name": name, "why": str(exc)})
            continue
        out.append(Candidate(name, over, description, cfg))
    return out, dropped


def posterior_digest(study_dir: Path) -> str | None:
    """Hash (16 hex) of the study's ``posterior.json``, None when there is none."""
    p = Path(study_dir) / "stages" / "uncertainty" / "posterior.json"
    try:
        return hashlib.sha256(p.read_bytes()).hexdigest()[:16]
    except OSError:
        return None


def load_posterior(study: "Study") -> tuple["PosteriorResult", dict]:
    """The study's posterior and ``uncertainty.json``; one line when there is none."""
    from .files import StageFolder
    from .stages.uncertainty import UncertaintyOutcome

    s = study.status()["stages"].get("uncertainty", {})
    if not s.get("done"):
        why = "is out of date (its inputs changed)" if s.get("stale") else "has not run"
        raise ConfigError(f"{study.dir}: no posterior to advise from: the uncertainty stage {why}; run "
                          f"`bondcal run {shell_word(study.config.path)}` first.")
    study.check_store_kept(None)  # its runs are still in the store (before Store.open creates one)
    out = UncertaintyOutcome.load(StageFolder(study.dir, "uncertainty"))
    if out.posterior is None:
        note = ((out.info or {}).get("posterior") or {}).get("note", "")
        raise ConfigError(f"{study.dir}: no posterior to advise from: the uncertainty stage formed none ({note}).")
    return out.posterior, dict(out.info or {})


def run_advice(study: "Study", *, executor: str | None = None, workers: int | None = None,
               retry_failed: bool = False, progress: bool = False) -> dict[str, Any]:
    """Simulate what the candidates need, compute the advice and write ``DIR/advice/``.

    Parameters
    ----------
    study : Study
        A study whose uncertainty stage is done with a posterior.
    executor, workers, retry_failed, progress :
        As for :meth:`Study.run`.

    Returns
    -------
    dict
        The ``advice.json`` document.

    Raises
    ------
    ConfigError
        No posterior, a bad ``[advise]`` table, or no candidate left to simulate.
    PendingRuns
        The engine does not simulate (external).
    """
    from ..inference.advisor import DEFAULT_STEP, advise, jacobian, step_points
    from ..inference.loggp import Box
    from . import campaign
    from .run_features import with_features
    from .store import Store

    features = list(study.config.features)  # what the posterior fitted of each test (the crushing point at least)

    post, info = load_posterior(study)
    cands, dropped = candidates(study.config)
    step = (study.config.advise or {}).get("step") or DEFAULT_STEP
    box = Box.from_dict(post.box)
    coded, steps = step_points(box.encode(np.array([[post.median[k] for k in post.factors]]))[0], step)
    held = {k: float(v) for k, v in (info.get("held") or {}).items()}
    points = [{**dict(zip(post.factors, map(float, row))), **held} for row in box.decode(coded)]
    ex = executor or study.config["executor"]["name"]
    store = Store.open(study.dir)
    jac, runs = {}, {}
    try:
        study.check_store_kept(store)
        # the candidates' runs share the study's engine: its work_root line once, not once a candidate
        campaign.warn_old_work_root(study.config, store.first_folder, study.events)
        for c in cands:
            # another test than the target's: its loads are not the target's (no unit-slip check)
            camp = campaign.Campaigns(c.config, store, study.events, executor=ex,
                                      workers=workers or c.config["executor"]["workers"],
                                      retry_failed=retry_failed, progress=progress, magnitude_check=False,
                                      study_warnings=False)  # bondcal run said the granule's
            try:  # the study's features too (the secant stiffness a new series would also measure)
                df = with_features(camp(f"advise@{c.name}", points), camp.stored, features, c.config)
            finally:
                camp.close()
            runs[c.name] = df["run_id"].tolist()
            bad = df[df["status"] != "ok"]
            if len(bad):
                r = bad.iloc[0]
                dropped.append({"name": c.name, "why": f"run {r['run_id']} is {r['status']} ({r['message'] or 'no message'})"})
                continue
            undefined = [(rid, f) for f in features for rid, v in zip(df["run_id"], df[f]) if not float(v) > 0]
            if undefined:
                rid, f = undefined[0]
                dropped.append({"name": c.name, "why": f"run {rid} has no positive {f} (its curve does not define it)"})
                continue
            jac[c.name] = jacobian(df[features].to_numpy(float), steps)
    finally:
        store.close()
    if not jac:
        why = "; ".join(f"{d['name']}: {d['why']}" for d in dropped) or "none given"
        raise ConfigError(f"{study.config.path}: no candidate test left to advise on ({why}).")
    noise = candidate_noise((post.diagnostics or {}).get("obs_rel_sd") or {}, study.dir, features)
    repeats = [c.name for c in cands if c.name == REPEAT or repeated_test(c.config, study.config)]
    adv = advise(post, jac, noise, responses=features, step=step, dropped=dropped,
                 descriptions={c.name: c.description for c in cands}, baselines=repeats)
    doc = adv.to_dict() | {"posterior_digest": posterior_digest(study.dir), "method": info.get("method"),
                           "models": {c.name: c.overrides for c in cands}, "runs": runs,
                           "median": {k: float(post.median[k]) for k in post.factors}, "held": held}
    write_advice(study.dir, doc)
    study.log("advice", candidates=list(jac), dropped=[d["name"] for d in dropped])
    return doc


def candidate_noise(obs_rel_sd: dict[str, float], study_dir: Path,
                    features: tuple[str, ...] | list[str] = RESPONSE_NAMES) -> dict[str, float]:
    """Relative s.d. of each feature a candidate test measures (the crushing point, and the
    study's other ``[target] features``): the study's own (the posterior's ``obs_rel_sd``), or
    with test series the median over its series' columns (``<series>:<feature>``): a new series
    is expected to scatter as the measured ones.

    Raises
    ------
    InputFileError
        The posterior has no spread of a feature (written by an older bondcal).
    """
    from ..columns import split_series_column

    out = {}
    for r in features:
        values = [float(v) for k, v in obs_rel_sd.items() if split_series_column(k)[1] == r]
        if not values:
            raise InputFileError(f"{Path(study_dir) / 'stages/uncertainty/posterior.json'}: no 'obs_rel_sd' of {r} in "
                                 f"its diagnostics; run `bondcal run --from uncertainty` on the study.")
        out[r] = float(np.median(values))
    return out


def advice_table(doc: dict):
    """``advice.csv``: one row per factor, with each candidate's expected width."""
    import pandas as pd

    cols = ["factor", "label", "width_fraction", "status", "best", "width_after", "reduction", "pinned_after",
            "sensitivity", "reason"]
    t = pd.DataFrame([{k: r[k] for k in cols} for r in doc["factors"]], columns=cols)
    for c in doc["candidates"]:
        t[f"width_after_{c['name']}"] = [r["width_fraction"] * w for r, w in zip(doc["factors"], c["width_ratio"])]
    return t


def write_advice(study_dir: Path, doc: dict) -> list[Path]:
    """Write ``advice.json`` and ``advice.csv`` (atomically) into ``DIR/advice/``."""
    from ..core.io import jsonable
    from .store import refuse_links_under

    d = Path(study_dir) / ADVICE_DIR
    refuse_links_under(study_dir, ADVICE_DIR)  # never written through a link
    try:
        paths = [atomic_write_text(d / "advice.json", json.dumps(jsonable(doc), indent=1, allow_nan=False) + "\n"),
                 atomic_write_text(d / "advice.csv", advice_table(doc).to_csv(index=False))]
    except OSError as exc:
        raise InputFileError(f"{exc.filename or d}: cannot write the advice ({exc.strerror or exc}).") from None
    return paths


def read_advice(study_dir: Path) -> tuple[dict | None, str]:
    """``(advice.json, state)``: state "" (none), "ok", "stale" (another posterior since) or the
    reason it cannot be read (the document is then None)."""
    from ..limits import read_input_text

    p = Path(study_dir) / ADVICE_DIR / "advice.json"
    if not p.exists():
        return None, ""
    try:
        doc = json.loads(read_input_text(p, "advice"))
        if not (isinstance(doc, dict) and doc.get("format") == "bondcal-advice" and doc.get("version") == 1):
            raise ValueError("not a bondcal advice (format 'bondcal-advice', version 1)")
        doc["factors"], doc["candidates"]  # noqa: B018 - the keys the report reads
    except (OSError, ValueError, KeyError, RecursionError, BondcalError) as exc:
        return None, str(exc)
    return doc, "ok" if doc.get("posterior_digest") == posterior_digest(study_dir) else "stale"
