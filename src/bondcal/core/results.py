"""What one simulation of one design point gives back, the same for every engine.

:class:`RunResult` is produced by the engines (:mod:`bondcal.engines`) and by the built-in DEM
test driver (:mod:`bondcal.dem.compression`), stored by the study store and read by the report,
so it lives here, below all of them. :func:`point_hash` is the stable key of a design point.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

RUN_STATUSES = ("ok", "no-crush", "unstable", "failed")

#: Columns of a curve file (``bondcal simulate --curve``): travel from first contact (m) and the
#: compressive force on the top and the bottom platen (N); ``bondcal target`` reads it back.
CURVE_COLUMNS = ("travel_m", "force_top_N", "force_bottom_N")

#: Largest crushing load accepted from outside (a measured target, an imported result), N: 1e7 N
#: (a thousand tonnes) is far above any granule; a larger value is a unit or a typing error.
MAX_CRUSHING_LOAD_N = 1e7


def granule_height(model: dict[str, Any]) -> float:
    """Height of the granule along the loading axis (m): its diameter, or ``axis_z`` of an ellipsoid
    (the default of a key ``model`` lacks)."""
    from .parameters import PARAMETERS

    key = "granule.axis_z" if model.get("granule.shape") == "ellipsoid" else "granule.diameter"
    return float(model.get(key, PARAMETERS[key].default))


#: Largest granule bondcal models, m (the packing refuses larger ones).
MAX_GRANULE_M = 1.0


def implausible_crushing(displacement_m: float, load_N: float, model: dict[str, Any] | None = None) -> str | None:
    """Why a crushing point from outside bondcal cannot be a granule's, or None when it can.

    The displacement must be finite, positive and below the granule's height (``model``'s; a
    platen cannot travel further than the granule is tall: 0.4 m on a 4 mm granule is a file in
    mm read as metres), or below :data:`MAX_GRANULE_M` without a model; the load finite, positive
    and at most :data:`MAX_CRUSHING_LOAD_N`.
    """
    if model is None:
        h, key = MAX_GRANULE_M, "the largest granule bondcal models"
    else:
        h = granule_height(model)
        key = "granule.axis_z" if model.get("granule.shape") == "ellipsoid" else "granule.diameter"
    if not (np.isfinite(displacement_m) and 0 < displacement_m < h):
        return (f"crushing displacement {displacement_m:.4g} m is not within (0, {h:.4g}) m, the granule's height "
                f"({key}); is its unit right?")
    if not (np.isfinite(load_N) and 0 < load_N <= MAX_CRUSHING_LOAD_N):
        return (f"crushing load {load_N:.4g} N is not within (0, {MAX_CRUSHING_LOAD_N:.0e}] N, the range of a "
                f"granule's; is its unit right?")
    return None


def point_hash(point: dict[str, Any]) -> str:
    """Stable hash of a design point (keys sorted, floats in repr, 16 hex chars)."""
    canon = json.dumps({k: (float(v) if isinstance(v, (int, float, np.number)) and not isinstance(v, bool) else v)
                        for k, v in sorted(point.items())}, sort_keys=True)
    return hashlib.sha256(canon.encode()).hexdigest()[:16]


@dataclass
class RunResult:
    """What one simulation of one design point gives back.

    Attributes
    ----------
    point : dict
        The factor values of the point (SI).
    status : {"ok", "no-crush", "unstable", "failed"}
    message : str
        Human-readable reason for any status other than ``ok`` ("" otherwise).
    crushing_displacement_m : float
        Platen travel from first contact to the crushing point (m); NaN unless ``ok``.
    crushing_load_N : float
        Top platen force at the crushing point (N); NaN unless ``ok``.
    travel_m : ndarray, shape (n,)
        Recorded platen travel from first contact (m).
    force_top_N, force_bottom_N : ndarray, shape (n,)
        Recorded compressive force on the top and bottom platen (N).
    diagnostics : dict
        JSON-serialisable: ``dt_s``, ``steps``, ``simulated_time_s``, ``n_particles``,
        ``n_bonds_formed``, ``n_bonds_broken``, ``kinetic_to_work_ratio``,
        ``force_mismatch`` (|top - bottom| / top at crushing), ``wall_s``, ``engine``,
        ``engine_version``, ``packing_hash`` and anything engine-specific.
    member_curves : list of (ndarray, ndarray)
        With a packing ensemble: each packing's recorded travel (m) and top-platen force (N), in
        packing order (the store writes them as ``member_travel_m_<k>``, ``member_force_top_N_<k>``).
    """

    point: dict[str, Any]
    status: str
    message: str = ""
    crushing_displacement_m: float = float("nan")
    crushing_load_N: float = float("nan")
    travel_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force_top_N: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force_bottom_N: np.ndarray = field(default_factory=lambda: np.zeros(0))
    diagnostics: dict[str, Any] = field(default_factory=dict)
    member_curves: list = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        if self.status not in RUN_STATUSES:
            raise ValueError(f"status must be one of {RUN_STATUSES}, got {self.status!r}")

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def point_hash(self) -> str:
        return point_hash(self.point)

    def responses(self) -> dict[str, float]:
        """``{"crushing_displacement_m": ..., "crushing_load_N": ...}``."""
        return {
            "crushing_displacement_m": float(self.crushing_displacement_m),
            "crushing_load_N": float(self.crushing_load_N),
        }

    def to_dict(self, curves: bool = True) -> dict[str, Any]:
        """JSON-serialisable form (curves as lists when ``curves``)."""
        d = asdict(self)
        for k in ("travel_m", "force_top_N", "force_bottom_N"):
            d[k] = np.asarray(getattr(self, k)).tolist() if curves else None
        d["member_curves"] = [[np.asarray(a).tolist() for a in m] for m in self.member_curves] if curves else []
        return d

    def curve_csv(self) -> str:
        """The recorded curve as CSV text: the header :data:`CURVE_COLUMNS` (SI), then one row
        per sample, each number written so that it reads back to the same float."""
        cols = [np.asarray(getattr(self, k), dtype=float) for k in CURVE_COLUMNS]
        rows = (",".join(repr(float(v)) for v in row) for row in zip(*cols))
        return ",".join(CURVE_COLUMNS) + "\n" + "".join(r + "\n" for r in rows)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RunResult":
        d = dict(d)
        for k in ("travel_m", "force_top_N", "force_bottom_N"):
            d[k] = np.asarray(d.get(k) or [], dtype=float)
        d["member_curves"] = [tuple(np.asarray(a, dtype=float) for a in m) for m in d.get("member_curves") or []]
        return cls(**d)

