"""Stage ``targets``: the crushing targets, given as values or found on tester curves (paper Fig. 3).

Reads ``[target]`` and the tester files (by content: rewriting the same files changes nothing).
Writes ``targets.json`` (the targets, their spread and the detector's result), ``per_curve.csv``
(the crushing point of each curve) and ``curves.npz`` (the curves as read, so that the report
draws them without reading the tester files again).
"""

from __future__ import annotations

import hashlib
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
        (curves only).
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

    @property
    def per_curve(self) -> "pd.DataFrame | None":
        return None if self.detail is None else self.detail.per_curve

    def summary(self) -> dict[str, Any]:
        return {"source": self.source}

    def document(self) -> dict[str, Any]:
        """``targets.json`` (docs/layout.md)."""
        doc: dict[str, Any] = {**self.values, "source": self.source, "std": self.std, "ci95": self.ci95,
                               "n_curves": self.n_curves}
        if self.source == "curves":
            doc |= {"files": list(self.files or []), "detail": self.detail.to_dict() if self.detail else None}
        return doc

    def save(self, folder: "StageFolder") -> None:
        if self.detail is None:
            folder.remove("per_curve.csv")
        else:
            folder.write_csv("per_curve.csv", self.detail.per_curve)
        if self.curves:
            folder.write_npz(CURVES, **_curve_arrays(self.curves))
        else:
            folder.remove(CURVES)
        folder.write_json("targets.json", self.document())

    @classmethod
    def load(cls, folder: "StageFolder") -> "TargetsOutcome | None":
        doc = folder.json("targets.json", required=False)
        if doc is None:
            return None
        try:
            values = {r: float(doc[r]) for r in RESPONSE_NAMES}
        except (KeyError, TypeError, ValueError):
            folder.corrupt("targets.json", f"lacks the target values ({', '.join(RESPONSE_NAMES)})")
            return None
        detail = None
        if isinstance(doc.get("detail"), dict):
            from ...experiment import TargetResult

            detail = TargetResult.from_dict(doc["detail"])
        curves = None
        if doc.get("source") == "curves":
            arrays = folder.npz(CURVES, required=False)
            curves = _curves(arrays) if arrays is not None else None
            if arrays is None and not folder.exists(CURVES):
                folder.note(CURVES, "old", "the measured curves, not stored by the older bondcal that ran this "
                            "study; `bondcal run` stores them (simulating nothing again)")
        return cls(values, str(doc.get("source", "values")), doc.get("std"), doc.get("ci95"),
                   int(doc.get("n_curves") or 0), doc.get("files"), detail, curves)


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
    values = c.target_values()
    if values is not None:
        result = TargetsOutcome(dict(zip(RESPONSE_NAMES, values)), "values")
    else:
        from ...experiment import compute_targets, read_curves

        tc = c["target"]
        paths = c.curve_paths()
        curves = read_curves(paths, **tc["reader"])
        res = compute_targets(curves, drop_fraction=tc["drop_fraction"], contact_threshold_N=tc["contact_threshold_N"],
                              noise_floor_N=tc["noise_floor_N"], noise_factor=tc["noise_factor"],
                              sustain_samples=tc["sustain_samples"], toe_compensation=tc["toe_compensation"])
        result = TargetsOutcome(
            {"crushing_displacement_m": res.displacement_m, "crushing_load_N": res.load_N}, "curves",
            std={"crushing_displacement_m": res.std_displacement_m, "crushing_load_N": res.std_load_N},
            ci95={"crushing_displacement_m": list(res.ci95_displacement_m), "crushing_load_N": list(res.ci95_load_N)},
            n_curves=res.n, files=[str(p.relative_to(c.dir)) if p.is_relative_to(c.dir) else str(p) for p in paths],
            detail=res, curves=curves)
        from ...core.errors import InputFileError
        from ...core.results import implausible_crushing

        why = implausible_crushing(res.displacement_m, res.load_N)  # the stage does not read [model]: 1 m bound
        if why:  # a tester file in mm read as m: refused before anything is simulated
            raise InputFileError(f"{c.path} [target] curves: the mean {why}")
    result.save(ctx.folder)
    return result


def fingerprint(config: "StudyConfig") -> dict[str, Any]:
    """The tester files by content: rewriting the same files (``bondcal init --force``) changes nothing."""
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


STAGE = Stage("targets", run=run, load=TargetsOutcome.load, config=("target",), fingerprint=fingerprint, table=table,
              doc="the crushing targets, from values or tester curves")
