"""Stage ``targets``: the crushing targets, given as values or found on tester curves (paper Fig. 3).

Reads ``[target]`` and the tester files (by content: rewriting the same files changes nothing).
Writes ``targets.json`` (the targets, their spread and the detector's result), ``per_curve.csv``
(the crushing point of each curve) and ``curves.npz`` (the curves as read, so that the report
draws them without reading the tester files again).

With test series (``[[target.series]]``, :mod:`bondcal.study.series`) each series' curves go
through the same reader and detector: ``targets.json`` holds the combined targets
(``<series>:<response>``, source ``"series"``) and each series' document under ``series``,
``per_curve.csv`` gets a first column ``series``, and each series' curves are in
``curves@<series>.npz``.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ...columns import RESPONSE_NAMES
from ..stage import Stage

if TYPE_CHECKING:
    import pandas as pd

    from ...experiment import Curve, TargetResult
    from ..config import StudyConfig
    from ..files import StageFolder
    from ..stage import StageContext

CURVES = "curves.npz"


@dataclass
class TargetsOutcome:
    """The targets of a study.

    Attributes
    ----------
    values : dict
        Response -> target (SI).
    source : {"values", "curves"}
    std, ci95 : dict or None
        Response -> sample standard deviation, and -> [low, high] of the 95 % CI of the mean
        (curves only). With ``[target] features`` beyond the crushing point every feature has
        its mean in ``values`` and its s.d. and CI here too.
    sem, n : dict or None
        Feature -> standard error of the mean and -> curves that define it; only with
        ``[target] features`` beyond the crushing point (else None: ``targets.json`` as before).
    n_curves : int
    files : list of str
        The tester files, relative to the study folder where they are inside it.
    detail : TargetResult or None
        The detector's result over the curves (:class:`bondcal.experiment.TargetResult`).
    curves : list of Curve or None
        The curves as read (name, source, displacement, force; SI).
    """

    values: dict[str, float]
    source: str
    std: dict | None = None
    ci95: dict | None = None
    n_curves: int = 0
    files: list[str] | None = None
    detail: "TargetResult | None" = None
    curves: "list[Curve] | None" = None
    series: "dict[str, TargetsOutcome] | None" = None
    sem: dict | None = None
    n: dict | None = None

    @property
    def per_curve(self) -> "pd.DataFrame | None":
        """Each curve's crushing point (with test series: all of them, a first column ``series``)."""
        if self.series:
            import pandas as pd

            parts = [t.per_curve.assign(series=n) for n, t in self.series.items() if t.per_curve is not None]
            if not parts:
                return None
            out = pd.concat(parts, ignore_index=True)
            return out[["series", *[c for c in out.columns if c != "series"]]]
        return None if self.detail is None else self.detail.per_curve

    def summary(self) -> dict[str, Any]:
        return {"source": self.source}

    def document(self) -> dict[str, Any]:
        """``targets.json`` (docs/layout.md)."""
        doc: dict[str, Any] = {**self.values, "source": self.source, "std": self.std, "ci95": self.ci95,
                               "n_curves": self.n_curves}
        if self.source == "curves":
            doc |= {"files": list(self.files or []), "detail": self.detail.to_dict() if self.detail else None}
        if self.series:
            doc |= {"files": list(self.files or []), "series": {n: t.document() for n, t in self.series.items()}}
        if self.sem is not None:
            doc |= {"sem": self.sem, "n": self.n}
        return doc

    def save(self, folder: "StageFolder") -> None:
        per = self.per_curve
        if per is None:
            folder.remove("per_curve.csv")
        else:
            folder.write_csv("per_curve.csv", per)
        if self.curves:
            folder.write_npz(CURVES, **_curve_arrays(self.curves))
        else:
            folder.remove(CURVES)
        for name, t in (self.series or {}).items():
            folder.write_npz(series_curves(name), **_curve_arrays(t.curves))
        folder.write_json("targets.json", self.document())

    @classmethod
    def load(cls, folder: "StageFolder") -> "TargetsOutcome | None":
        doc = folder.json("targets.json", required=False)
        if doc is None:
            return None
        if doc.get("source") == "series":
            return cls._load_series(folder, doc)
        return cls._from_document(folder, doc, CURVES)

    @classmethod
    def _load_series(cls, folder: "StageFolder", doc: dict) -> "TargetsOutcome | None":
        """The combined targets and each series' (``targets.json`` with ``series``)."""
        parts = doc.get("series")
        if not isinstance(parts, dict) or not parts:
            folder.corrupt("targets.json", "has source 'series' but no series")
            return None
        series = {}
        for name, sub in parts.items():
            t = cls._from_document(folder, sub, series_curves(name)) if isinstance(sub, dict) else None
            if t is None:
                folder.corrupt("targets.json", f"lacks the targets of series {name!r}")
                return None
            series[name] = t
        out = combine(series)
        out.files = doc.get("files")
        return out

    @classmethod
    def _from_document(cls, folder: "StageFolder", doc: dict, curves_file: str) -> "TargetsOutcome | None":
        """One set of targets from its document (``targets.json``, or one series' part of it)."""
        from ...core.features import FEATURE_NAMES

        try:
            values = {r: float(doc[r]) for r in RESPONSE_NAMES}
            values |= {f: float(doc[f]) for f in FEATURE_NAMES if f not in values and f in doc}
        except (KeyError, TypeError, ValueError):
            folder.corrupt("targets.json", f"lacks the target values ({', '.join(RESPONSE_NAMES)})")
            return None
        detail = None
        if isinstance(doc.get("detail"), dict):
            from ...experiment import TargetResult

            detail = TargetResult.from_dict(doc["detail"])
        curves = None
        if doc.get("source") == "curves":
            arrays = folder.npz(curves_file, required=False)
            curves = _curves(arrays) if arrays is not None else None
            if arrays is None and not folder.exists(curves_file):
                folder.note(curves_file, "old", "the measured curves, not stored by the older bondcal that ran this "
                            "study; `bondcal run` stores them (simulating nothing again)")
        return cls(values, str(doc.get("source", "values")), doc.get("std"), doc.get("ci95"),
                   int(doc.get("n_curves") or 0), doc.get("files"), detail, curves, sem=doc.get("sem"),
                   n=doc.get("n") if isinstance(doc.get("n"), dict) else None)


def series_curves(name: str) -> str:
    """The file of a test series' curves: ``curves@<series>.npz``."""
    return f"curves@{name}.npz"


def combine(series: "dict[str, TargetsOutcome]") -> TargetsOutcome:
    """The targets of every test series as one set: values, s.d. and CI by ``<series>:<response>``."""
    from ...columns import series_column

    def merged(attr):
        out = {}
        for name, t in series.items():
            part = getattr(t, attr) or {}
            out |= {series_column(name, r): part.get(r) for r in t.values}
        return out

    files = [f for t in series.values() for f in (t.files or [])]
    extra = any(t.sem is not None for t in series.values())
    return TargetsOutcome(merged("values"), "series", std=merged("std"), ci95=merged("ci95"),
                          n_curves=sum(t.n_curves for t in series.values()), files=files, series=dict(series),
                          sem=merged("sem") if extra else None, n=merged("n") if extra else None)


def _curve_arrays(curves: "list[Curve]") -> dict[str, np.ndarray]:
    lengths = [len(c.displacement_m) for c in curves]
    return {"name": np.array([c.name for c in curves], dtype=str),
            "source": np.array([str(c.source) for c in curves], dtype=str),
            "offsets": np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
            "displacement_m": np.concatenate([np.asarray(c.displacement_m, float) for c in curves]),
            "force_N": np.concatenate([np.asarray(c.force_N, float) for c in curves])}


def _curves(arrays: dict[str, np.ndarray]) -> "list[Curve]":
    from ...experiment import Curve

    o = arrays["offsets"]
    return [Curve(str(n), str(s), arrays["displacement_m"][o[i]:o[i + 1]], arrays["force_N"][o[i]:o[i + 1]])
            for i, (n, s) in enumerate(zip(arrays["name"], arrays["source"]))]


def run(ctx: "StageContext") -> TargetsOutcome:
    c = ctx.config
    if c.series:
        result = combine({s.name: measure(s.config, f"[target.series] {s.name} curves", ctx.tell)
                          for s in c.series})
    else:
        values = c.target_values()
        if values is not None:
            result = TargetsOutcome(dict(zip(RESPONSE_NAMES, values)), "values")
        else:
            result = measure(c, "[target] curves", ctx.tell)
    result.save(ctx.folder)
    return result


#: ``bondcal target``'s flags, as a study's keys say them.
_STUDY_KEYS = {f"--{k.replace('_', '-')}": f"[target.reader] {k}"
               for k in ("layout", "displacement_column", "force_column", "displacement_unit", "force_unit",
                         "specimen_column", "delimiter", "encoding", "time_unit", "decimal", "time_column")}
_STUDY_KEYS.update({"--crosshead-speed": "[target.reader] crosshead_speed_m_per_s (m/s)",
                    "--specimen-height": "[target.reader] specimen_height_m (m)",
                    "--drop-fraction": "[target] drop_fraction", "--contact-threshold": "[target] contact_threshold_N",
                    "--noise-floor": "[target] noise_floor_N", "--noise-factor": "[target] noise_factor",
                    "--sustain-samples": "[target] sustain_samples", "--tare": "[target] tare = true",
                    "--toe-compensation": "[target] toe_compensation = true"})


def study_words(message: str, series: str | None = None) -> str:
    """A reader's or detector's error in a study's words: each ``bondcal target`` flag as the
    study key that sets it (a message that already names the study key is left as it is). For a
    test ``series`` a reader key is its own table's, ``[target.series] NAME reader`` (``[target.reader]``
    is every series')."""
    import re

    if "in a study" in message:
        return message
    out = re.sub(r"--[a-z][a-z-]*[a-z]", lambda m: _STUDY_KEYS.get(m.group(0), m.group(0)), message)
    return out if series is None else out.replace("[target.reader] ", f"[target.series] {series} reader ")


def measure(c, what: str, tell=None) -> TargetsOutcome:
    """The targets found on the tester curves of ``c`` (a config or config view with
    ``[target]``); ``what`` names the curves in messages (``"[target] curves"``); ``tell(line)``
    gets each of the detector's warnings (an offset before contact, an implausible point)."""
    from ...core.errors import BondcalError, InputFileError
    from ...core.results import implausible_crushing
    from ...experiment import compute_targets
    from ...experiment.readers import read_curve_groups
    from ...experiment.targets import tared_curves

    tc = c["target"]
    groups = c.curve_groups()  # each [target] curves entry with its reader options
    paths = [p for files, _ in groups for p in files]
    more = [f for f in c.features if f not in RESPONSE_NAMES]
    try:
        curves = _labelled(read_curve_groups(groups), c.dir)
        res = compute_targets(curves, drop_fraction=tc["drop_fraction"], contact_threshold_N=tc["contact_threshold_N"],
                              noise_floor_N=tc["noise_floor_N"], noise_factor=tc["noise_factor"],
                              sustain_samples=tc["sustain_samples"], toe_compensation=tc["toe_compensation"],
                              features=bool(more), tare=tc["tare"])
    except BondcalError as exc:  # the readers speak `bondcal target`'s flags; a study has keys
        raise type(exc)(study_words(str(exc), getattr(c, "series_name", None))) from None
    from ...experiment.targets import warning_lines
    from ..template import mixed_examples

    if tell is not None:  # the example curves mixed in first: they make every other number wrong
        mixed = mixed_examples(paths, lambda p: curve_label(p, c.dir))
        for line in ([mixed] if mixed else []) + list(warning_lines(res.warnings, "targets.json lists them all")):
            tell(f"{what}: {line}")
    curves = tared_curves(curves, res)  # stored as measured: the report draws the points on them
    result = TargetsOutcome(
        {"crushing_displacement_m": res.displacement_m, "crushing_load_N": res.load_N}, "curves",
        std={"crushing_displacement_m": res.std_displacement_m, "crushing_load_N": res.std_load_N},
        ci95={"crushing_displacement_m": list(res.ci95_displacement_m), "crushing_load_N": list(res.ci95_load_N)},
        n_curves=res.n, files=[curve_label(p, c.dir) for p in paths],
        detail=res, curves=curves)
    why = implausible_crushing(res.displacement_m, res.load_N)  # the stage does not read [model]: 1 m bound
    if why:  # a tester file in mm read as m: refused before anything is simulated
        raise InputFileError(f"{c.path} {what}: the mean {why}")
    if more:
        _add_features(result, c.features, f"{c.path} {what}")
    return result


def curve_label(path, folder) -> str:
    """A tester file as ``targets.json`` and ``per_curve.csv`` name it: relative to the study
    ``folder`` when it is inside it, else absolute. It was the path as read (absolute, or relative
    to the folder bondcal was started in): after a move, or on a colleague's copy, the labels named
    files that were not there."""
    from ..files import rel

    return rel(os.path.abspath(path), os.path.abspath(folder))


def _labelled(curves: "list[Curve]", folder) -> "list[Curve]":
    """``curves`` with each source as :func:`curve_label` names it (the detector's table, its
    warnings and the stored curves all take it from there)."""
    from dataclasses import replace

    return [replace(c, source=curve_label(c.source, folder)) for c in curves]


def _add_features(result: TargetsOutcome, features, where: str) -> None:
    """Every feature of ``features`` as a target: mean, s.d., CI, SEM and n over the used curves
    (:func:`bondcal.experiment.targets.feature_statistics`, as ``bondcal target --features``)."""
    import math

    from ...core.errors import InputFileError

    stats = result.detail.features.set_index("feature")
    result.sem, result.n = {}, {}
    for f in features:
        row = stats.loc[f]
        n = int(row["n"])
        if n == 0 or not (math.isfinite(row["mean"]) and row["mean"] > 0):
            raise InputFileError(f"{where}: [target] features asks for {f}, which no curve defines as a positive "
                                 f"number (mean {row['mean']!r} over {n} curves); delete it from [target] features.")
        result.values[f] = float(row["mean"])
        result.std[f] = float(row["sd"])
        result.ci95[f] = [float(row["ci95_low"]), float(row["ci95_high"])]
        result.sem[f] = float(row["sd"]) / math.sqrt(n) if n > 1 else math.nan
        result.n[f] = n


def fingerprint(config: "StudyConfig") -> dict[str, Any]:
    """The tester files by content: rewriting the same files (``bondcal init --force``) changes nothing."""
    if config.series:
        return {"series": {s.name: _files(s.config)["curves"] for s in config.series}}
    return _files(config)


def _files(config: "StudyConfig") -> dict[str, Any]:
    from ...core.errors import ConfigError
    from ...limits import read_input

    if not config["target"]["curves"]:
        return {"curves": []}
    out = []
    for p in config.curve_paths():
        try:  # a regular file of at most max_data_bytes (a folder or a pipe the glob matched is one line)
            raw = read_input(p, f"[target] curves file of {config.path}", error=ConfigError)
        except FileNotFoundError:
            raise ConfigError(f"{config.path}: [target] curves file {p} does not exist.") from None
        out.append((p.name, hashlib.sha256(raw).hexdigest()))
    return {"curves": out}


def table(folder: "StageFolder") -> "pd.DataFrame":
    """Each curve's crushing point (``per_curve.csv``), or the given target values."""
    import pandas as pd

    if folder.exists("per_curve.csv"):
        return folder.csv("per_curve.csv")
    return pd.DataFrame([TargetsOutcome.load(folder).values])


def check_granule(config: "StudyConfig", outcome: TargetsOutcome | None) -> None:
    """Refuse a crushing displacement measured on the curves that is not smaller than the granule's
    height (``granule.diameter``, or ``axis_z`` of an ellipsoid, of the study's or the series'
    model), naming the file and curve; run after the stage is done or skipped (the targets do not
    depend on the model, so a model changed later is checked against the stored targets too).
    Targets given as values are checked when the config is loaded."""
    from ...core.errors import ConfigError
    from ...core.results import granule_height

    if outcome is None:
        return
    parts = ([(s.config, outcome.series.get(s.name), f"[target.series] {s.name} curves") for s in config.series]
             if outcome.series else [(config, outcome, "[target] curves")])
    for cfg, t, what in parts:
        if t is None or t.source != "curves":
            continue
        key = "granule.axis_z" if cfg.model.get("granule.shape") == "ellipsoid" else "granule.diameter"
        h, series = granule_height(cfg.model), getattr(cfg, "series_name", None)
        per = t.per_curve
        rows = [] if per is None else [(f"{r.source}: curve '{r.name}'", float(r.crushing_displacement_m))
                                       for r in per.itertuples(index=False)]
        for where, d in [*rows, ("the mean", float(t.values["crushing_displacement_m"]))]:
            if not d < h:
                raise ConfigError(f"{cfg.path} {what}: {where}: the crushing displacement {d * 1e3:.4g} mm is not "
                                  f"smaller than the granule's height, {key} = {h * 1e3:.4g} mm (a platen cannot "
                                  f"travel further than the granule is tall); a file in mm read as m? give "
                                  + study_words(f"[target.reader] displacement_unit, or the granule's size in "
                                                f"{'[target.series.model]' if series else '[model]'}.", series))


STAGE = Stage("targets", run=run, load=TargetsOutcome.load, config=("target", "series"), fingerprint=fingerprint,
              table=table, check=check_granule,
              doc="the crushing targets, from values or tester curves")
