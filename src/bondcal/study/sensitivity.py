"""The sensitivity table of a study folder: its stored runs' curve features against its box.

Reads the store read-only (:meth:`bondcal.study.store.Store.open`), computes each ``ok`` run's
features from its stored curve with the detector settings the engine used (the built-in engine's
contact threshold is 0.05 N times ``granule.force_scale``), and hands them with the run's factor
values and the config's ``[factors]`` box to :func:`bondcal.inference.sensitivity.sensitivity_table`.
A run of a test series' stage label (``sequential@<series>``, asked for by ``stages``) is read with
that series' model (its detector settings).
With ``packing.ensemble > 1`` a run's features are the mean over its packings, each from its own
curve, as the built-in engine stored them (:func:`bondcal.study.run_features.features_of`: what
the calibration fits); a run stored without them (an older bondcal), or a ``post_peak_window_m``
other than the default, reads the stored curve, the first packing's, whose crushing point is that
packing's, not the stored mean (``mismatched`` counts such runs).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..columns import RESPONSE_NAMES
from ..core.errors import ConfigError, InputFileError
from ..core.features import FEATURE_NAMES, POST_PEAK_WINDOW_M, curve_features
from ..inference.sensitivity import SensitivityTable, sensitivity_table
from .run_features import detector, features_of
from .store import STATES


@dataclass
class StudySensitivity:
    """Result of :func:`study_sensitivity`.

    Attributes
    ----------
    table : SensitivityTable
    runs : int
        Runs whose features entered the table.
    skipped : dict
        Why other runs were left out -> how many (not ``ok``, no stored curve, no crushing point
        on the stored curve).
    mismatched : int
        Runs whose curve's crushing point differs by more than 1e-9 (relative) from the stored
        responses (ensemble means, or an engine that reports its own).
    labels : dict
        Factor key -> short label (``X1 Sn``) for the printed table.
    """

    table: SensitivityTable
    runs: int
    skipped: dict[str, int] = field(default_factory=dict)
    mismatched: int = 0
    labels: dict[str, str] = field(default_factory=dict)


#: Why a run whose curve file is gone or damaged is left out.
CURVE_UNREADABLE = "curve file missing or unreadable in curves/"
#: Why the ``ok`` runs beyond ``max_runs`` are left out (their curves are not read).
SAMPLED = "not read: beyond the first {n} by run key (--max-runs {n})"
#: Why the runs of a test series or a ``bondcal advise`` candidate on another granule are left out
#: of the table of every stored run: their features are another granule's (``--stage LABEL`` reads them).
OTHER_MODEL = "another model's: a test series' or an advise candidate's runs; --stage LABEL reads them"
#: Stored states whose run has no features to give: counted from the status, the curve not read.
NOT_OK = tuple(s for s in STATES if s != "ok")


def study_sensitivity(study_dir: str | Path, *, stages: list[str] | None = None, alpha: float = 0.05,
                      post_peak_window_m: float = POST_PEAK_WINDOW_M,
                      max_runs: int | None = None) -> StudySensitivity:
    """The feature x factor sensitivity table of a study's stored runs.

    Parameters
    ----------
    study_dir : path
        The study folder (``study.toml`` and ``store.sqlite``); only read.
    stages : list of str, optional
        Only the runs these stages planned (default: every stored run).
    alpha : float
        Significance level of the table's tests.
    post_peak_window_m : float
        Travel window of the ``post_peak_drop`` feature (m).
    max_runs : int, optional
        At most this many runs enter the table: with more ``ok`` runs, the first ones by run key
        (a hash of the point: a spread sample of the design, the same for the same store) that
        give features; the others' curves are not read (:data:`SAMPLED` in ``skipped``). Default:
        every run.

    Raises
    ------
    ConfigError
        A bad config, an unknown stage, or too few usable runs.
    StoreError
        A missing or unreadable store.
    """
    from ..core.parameters import PARAMETERS
    from .config import load
    from .series import split_label
    from .store import Store

    cfg = load(Path(study_dir) / "study.toml")
    with Store.open(study_dir, readonly=True) as store:
        keys, other_model = _run_keys(store, stages, study_dir, cfg)
        skipped = _not_ok(keys)  # from their status alone: a failed run's curve is not read
        if other_model:
            skipped[OTHER_MODEL] = other_model
        labels = [s for s in store.stages() if split_label(s)[1] is not None]  # stage@series, advise@NAME
        todo = [k for k, (_, status) in keys.items() if status not in NOT_OK]
        if max_runs is not None and len(todo) > max_runs:
            todo = sorted(todo)
        points, feats, mismatched, lost, read = _features(store, cfg, keys, todo, skipped, post_peak_window_m,
                                                          max_runs)
    if lost:  # named, so that a damaged file is found (the first of them)
        skipped[f"{CURVE_UNREADABLE}, first {lost[0]}.npz"] = len(lost)
    if read < len(todo):
        skipped[SAMPLED.format(n=max_runs)] = len(todo) - read
    if not len(feats):
        hint = f" Their labels: {', '.join(labels)}." if other_model and labels else ""
        raise ConfigError(f"{study_dir}: no stored run with a curve to take features from "
                          f"({', '.join(f'{v} {k}' for k, v in skipped.items()) or 'no runs'}).{hint}")
    table = sensitivity_table(points, feats, cfg.factors, alpha=alpha)
    labels = {k: PARAMETERS[k].label if k in PARAMETERS else k for k in cfg.factors}
    return StudySensitivity(table, len(feats), skipped, mismatched, labels)


def _not_ok(keys: dict[str, tuple[str | None, str]]) -> dict[str, int]:
    """Why -> how many, of the runs left out by their stored status (not finished, or not ``ok``)."""
    out: dict[str, int] = {}
    for _, status in keys.values():
        if status in NOT_OK:
            why = "not finished" if status in ("pending", "running") else "not ok"
            out[why] = out.get(why, 0) + 1
    return out


def _features(store, cfg, keys: dict[str, tuple[str | None, str]], todo: list[str], skipped: dict[str, int],
              post_peak_window_m: float, max_runs: int | None):
    """Read the runs ``todo`` in order, until ``max_runs`` of them gave features: (factor points,
    features, runs whose crushing point is not the stored one, runs whose curve file is lost, runs
    read). ``skipped`` gets the runs left out for their curve."""
    from .series import config_of_label

    # each number in a column of its own as it is read (a dict per run for 100,000 runs, between the
    # curves read and freed: 1.8 kB resident a run), the features' columns those of the first run's
    points, feats, mismatched, lost, read = {k: array("d") for k in cfg.factors}, {}, 0, [], 0
    used = 0
    for key in todo:
        if max_runs is not None and used >= max_runs:
            break
        read += 1
        label = keys[key][0]
        r, unreadable = store.read_result(key)  # the row once, whatever its curve file
        if unreadable is not None and r.ok:  # its NPZ deleted or damaged (curves/ removed): the others count
            lost.append(key)
            continue
        why = None if r is None or r.ok else "not ok"
        if r is None or why:
            skipped[why or "not finished"] = skipped.get(why or "not finished", 0) + 1
            continue
        if r.travel_m.size == 0:
            skipped["no stored curve"] = skipped.get("no stored curve", 0) + 1
            continue
        model = {**(cfg.model if label is None else config_of_label(cfg, label).model), **r.point}
        settings = detector(cfg.engine_name, cfg.engine_options, model)
        try:
            if _has_ensemble_features(r) and post_peak_window_m == POST_PEAK_WINDOW_M:
                ft = features_of(r, FEATURE_NAMES, settings, key)  # the packings' mean
            else:
                ft = curve_features(r.travel_m, r.force_top_N, source=f"run {key}",
                                    post_peak_window_m=post_peak_window_m, **settings)
        except InputFileError:
            skipped["no crushing point on the stored curve"] = skipped.get(
                "no crushing point on the stored curve", 0) + 1
            continue
        if not (math.isclose(ft["crushing_load_N"], r.crushing_load_N, rel_tol=1e-9)
                and math.isclose(ft["crushing_displacement_m"], r.crushing_displacement_m, rel_tol=1e-9)):
            mismatched += 1
        for k, col in points.items():
            col.append(float(model[k]))
        for n in feats or ft:
            feats.setdefault(n, array("d")).append(float(ft.get(n, math.nan)))
        used += 1
    return _frame(points), _frame(feats), mismatched, lost, read


def _frame(columns: dict[str, array]) -> pd.DataFrame:
    """The columns of numbers read (:func:`_features`) as a table, one row per run."""
    return pd.DataFrame({k: np.frombuffer(col, dtype=float) if len(col) else np.zeros(0) for k, col in columns.items()})


def _has_ensemble_features(result) -> bool:
    """Whether a stored run is a packing ensemble with each feature's mean over its packings."""
    diag = result.diagnostics or {}
    stored = diag.get("features")
    return int(diag.get("ensemble_size") or 1) > 1 and isinstance(stored, dict) and all(
        n in stored for n in FEATURE_NAMES if n not in RESPONSE_NAMES)


def _run_keys(store, stages: list[str] | None, study_dir, cfg) -> tuple[dict[str, tuple[str | None, str]], int]:
    """Run key -> (the stage label that planned it first (its model: a test series' for
    ``<stage>@<series>``), its stored status), of the chosen stages in plan order, and 0; without
    stages every stored run of the study's model (label None), and how many were left out because
    only labels of another model planned them (a test series', an advise candidate's: a granule of
    another size read as the study's made the table a mixture of sizes)."""
    if not stages:
        other = _other_model_runs(store, cfg)
        keys = {k: (None, st) for k, st in store.statuses().items() if k not in other}
        return keys, len(other)
    known = store.stages()
    keys: dict[str, tuple[str | None, str]] = {}
    for s in stages:
        if s not in known:
            raise ConfigError(f"{study_dir}: --stage {s!r} planned no runs; the stages with runs are "
                              f"{', '.join(known) or 'none'}.")
        runs = store.runs(s)
        for k, st in zip(runs["run_key"], runs["status"]):
            keys.setdefault(k, (s, st))
    return keys, 0


def _other_model_runs(store, cfg) -> set[str]:
    """Run keys that only stage labels of a model other than the study's planned (a label whose
    series or advise candidate the study no longer has counts as another model)."""
    from ..core.errors import BondcalError
    from .series import config_of_label, split_label

    def same_model(label: str) -> bool:
        if split_label(label)[1] is None:
            return True
        try:
            return config_of_label(cfg, label).model == cfg.model
        except BondcalError:
            return False

    labels = store.stages()
    own = [lb for lb in labels if same_model(lb)]
    if len(own) == len(labels):  # no series, no advise candidate: nothing to read
        return set()
    other = set().union(*(store.planned_keys(lb) for lb in labels if lb not in own))
    return other - set().union(*(store.planned_keys(lb) for lb in own))

