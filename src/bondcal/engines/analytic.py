"""A closed-form test and teaching engine: no DEM, answers in microseconds.

**Not a physical model.** It exists so that the study pipeline, its resumability and its
reliability tests run in seconds in CI, and so that a person can try the whole workflow before
paying for DEM runs. Real calibrations use the built-in engine (``engine = "builtin"``).

Responses are power laws of the five bond parameters about the paper's Plackett-Burman centre,
with exponents fitted (log-linear least squares) to the paper's Table 2, so the trends the paper
reports hold: the bonded disk radius dominates both responses, the normal stiffness raises both,
the tangential stiffness lowers the displacement and raises the load, the critical normal stress
barely matters::

    Y = Y_c * prod_i (X_i / X_ic) ** b_i

with a weak smooth interaction term so that a full factorial has something to learn besides a
plane in log space. The particle stiffness and the granule diameter scale the result mildly
(Hertz-like), so ``[model]`` overrides change the numbers.

The force-travel curve is synthesised: a Hertz-like rise ``F = Y2 (x / Y1) ** 1.5`` up to the
crushing point (sampled exactly, first sample at 0.1 N so that first contact is travel 0), then a fall to 35 % of the peak, so the shared crushing-point
detector finds the same point for any ``drop_fraction`` below 0.65.

A point whose crushing displacement exceeds ``loading.max_travel`` is returned as ``no-crush``;
``failure_rate`` (0 by default) marks a deterministic, hash-chosen fraction of points as
``failed``, to exercise ``--retry-failed``. ``delay_s`` sleeps per point, to make interruption
tests hit the middle of a campaign.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from typing import Any

import numpy as np

from ..core.errors import ConfigError, check_number
from ..core.parameters import PARAMETERS
from ..core.results import MAX_CRUSHING_LOAD_N, RunResult, point_hash

#: Centre of the paper's Plackett-Burman ranges (SI), the reference of the power laws.
CENTRE = {
    "bond.normal_stiffness_per_area": 8.0e9,
    "bond.shear_stiffness_per_area": 1.6e10,
    "bond.critical_normal_stress": 5.0e5,
    "bond.critical_shear_stress": 1.0e6,
    "bond.radius": 0.2e-3,
}

#: Exponents fitted to Table 2 (order of CENTRE) and the responses at the centre (SI).
_EXPONENTS = {
    "crushing_displacement_m": (0.145, -0.176, 0.012, 0.120, 0.738),
    "crushing_load_N": (0.306, 0.219, 0.076, 0.185, 2.146),
}
_AT_CENTRE = {"crushing_displacement_m": 0.426e-3, "crushing_load_N": 59.71}

_CONTACT_N = 0.1
#: Largest |ln y| of a response: e^690 ~ 1e300, well inside a float64 both ways.
_LOG_RANGE = 690.0
_DEFAULT_DIAMETER_M = 3.98e-3
_DEFAULT_SHEAR_MODULUS_PA = 1.528e8


#: Largest ``n_samples`` (samples of one curve) and ``delay_s`` (s per point) accepted.
MAX_SAMPLES = 100_000
MAX_DELAY_S = 3600.0

class AnalyticEngine:
    """Closed-form stand-in for a DEM engine (see the module docstring).

    Parameters
    ----------
    n_samples : int
        Samples of the synthesised force-travel curve.
    failure_rate : float
        Fraction of points, chosen by their hash, returned as ``failed`` (0 to 1).
    delay_s : float
        Seconds slept per point (to emulate a slow engine in tests).
    """

    name = "analytic"
    version = "1"
    OPTIONS = ("n_samples", "failure_rate", "delay_s")
    simulates = True
    #: What :meth:`responses` and :meth:`evaluate` read; any other key given is refused.
    MODEL_KEYS = frozenset({*CENTRE, "granule.diameter", "particle.shear_modulus", "loading.max_travel"})

    def __init__(self, *, n_samples: int = 120, failure_rate: float = 0.0, delay_s: float = 0.0,
                 workers: int | None = None, progress: bool = False):
        # bounded: the curve is allocated per point (n_samples = 1e11 was a 559 GiB MemoryError traceback)
        self.n_samples = int(check_number(n_samples, "n_samples", "the analytic engine", lo=10,
                                          hi=MAX_SAMPLES, lo_closed=True, hi_closed=True, integer=True))
        self.failure_rate = float(check_number(failure_rate, "failure_rate", "the analytic engine",
                                               lo=0, hi=1, lo_closed=True, hi_closed=True))
        self.delay_s = float(check_number(delay_s, "delay_s", "the analytic engine", lo=0, hi=MAX_DELAY_S,
                                          lo_closed=True, hi_closed=True, unit="s"))

    def settings_key(self, model: dict[str, Any]) -> dict[str, Any]:
        """Engine name, version and the options that change the numbers."""
        return {"engine": self.name, "version": self.version, "n_samples": self.n_samples,
                "failure_rate": self.failure_rate}

    def responses(self, params: dict[str, Any]) -> tuple[float, float]:
        """Crushing displacement (m) and load (N) of a complete parameter dict.

        Computed in log space, so that no power overflows on the way.

        Raises
        ------
        ConfigError
            For a parameter that is not > 0, and for a point whose load exceeds
            :data:`bondcal.core.results.MAX_CRUSHING_LOAD_N` (1e7 N) or whose response is out of
            floating-point range (``granule.diameter = 1e200`` m overflowed): the message names
            the parameter farthest from its reference, which made the number absurd.
        """
        logs, safe_logs = [], []  # ln(v / ref) as always; ln v - ln ref, which cannot overflow
        for key, ref in CENTRE.items():
            v = float(params.get(key, ref))
            if not v > 0:
                raise ConfigError(f"The '{key}' parameter of the analytic engine must be > 0. Got {v!r} instead.")
            safe_logs.append(math.log(v) - math.log(ref))
            logs.append(math.log(v / ref) if math.isfinite(v / ref) and v / ref > 0 else safe_logs[-1])
        log_size = math.log(float(params.get("granule.diameter", _DEFAULT_DIAMETER_M))) - math.log(_DEFAULT_DIAMETER_M)
        log_stiff = (math.log(float(params.get("particle.shear_modulus", _DEFAULT_SHEAR_MODULUS_PA)))
                     - math.log(_DEFAULT_SHEAR_MODULUS_PA))
        size = float(params.get("granule.diameter", _DEFAULT_DIAMETER_M)) / _DEFAULT_DIAMETER_M
        stiff = float(params.get("particle.shear_modulus", _DEFAULT_SHEAR_MODULUS_PA)) / _DEFAULT_SHEAR_MODULUS_PA
        # weak interaction of the radius with both stiffnesses (smooth, keeps Table 2 trends)
        inter = 0.15 * logs[4] * (logs[0] - logs[1])
        safe_inter = 0.15 * safe_logs[4] * (safe_logs[0] - safe_logs[1])
        out = []
        for name, b in _EXPONENTS.items():
            size_b, stiff_b = (1.0, -0.1) if name == "crushing_displacement_m" else (2.0, 0.05)
            terms = {**{k: bi * li for k, bi, li in zip(CENTRE, b, safe_logs)},
                     "granule.diameter": size_b * log_size, "particle.shear_modulus": stiff_b * log_stiff}
            log_y = math.log(_AT_CENTRE[name]) + sum(terms.values()) + safe_inter
            in_range = -_LOG_RANGE < log_y < _LOG_RANGE
            if not in_range or (name == "crushing_load_N" and log_y > math.log(MAX_CRUSHING_LOAD_N)):
                key = max(terms, key=lambda k: abs(terms[k]))
                what = (f"{math.exp(log_y):.3g} N, above {MAX_CRUSHING_LOAD_N:.0e} N" if in_range
                        else f"e^{log_y:.4g}, out of floating-point range")
                raise ConfigError(
                    f"The analytic engine's {name} at this point would be {what}: "
                    f"{key} = {float(params.get(key, 0.0)):g} {PARAMETERS[key].unit} is the farthest "
                    f"from its reference; bring it closer.")
            try:  # the product as it always was (the same bits as before this check)
                y = _AT_CENTRE[name] * math.exp(sum(bi * li for bi, li in zip(b, logs)) + inter)
                if name == "crushing_displacement_m":
                    y *= size * stiff ** -0.1
                else:
                    y *= size ** 2 * stiff ** 0.05
            except OverflowError:  # a factor overflowed that the others cancel
                y = math.exp(log_y)
            out.append(y if math.isfinite(y) and y > 0 else math.exp(log_y))
        return out[0], out[1]

    def _curve(self, y1: float, y2: float, max_travel: float) -> tuple[np.ndarray, np.ndarray]:
        n_rise = int(self.n_samples * 0.75)
        n_fall = self.n_samples - n_rise
        rise = np.linspace(0.0, y1, n_rise)
        fall = np.linspace(y1, min(1.15 * y1, y1 + max_travel), n_fall + 1)[1:]
        # starts at 0.1 N so that first contact (detector threshold <= 0.1 N) is travel 0
        f_rise = _CONTACT_N + (y2 - _CONTACT_N) * (rise / y1) ** 1.5
        f_fall = y2 * (1.0 - 0.65 * (fall - y1) / (fall[-1] - y1))
        return np.concatenate([rise, fall]), np.concatenate([f_rise, f_fall])

    def _fails(self, model: dict[str, Any], point: dict[str, Any]) -> bool:
        if self.failure_rate <= 0:
            return False
        h = hashlib.sha256((point_hash(point) + json.dumps(sorted(model.items()), default=str)).encode())
        return int(h.hexdigest()[:8], 16) / 0xFFFFFFFF < self.failure_rate

    def evaluate(self, model: dict[str, Any], points: list[dict[str, Any]]) -> list[RunResult]:
        """One :class:`RunResult` per point (``model`` values overridden by the point)."""
        results = []
        for point in points:
            t0 = time.perf_counter()
            if self.delay_s:
                time.sleep(self.delay_s)
            params = {**model, **point}
            diag = {"engine": self.name, "engine_version": self.version, "packing_hash": "",
                    "n_particles": 0, "n_bonds_formed": 0, "n_bonds_broken": 0}
            if self._fails(model, point):
                diag["wall_s"] = time.perf_counter() - t0
                results.append(RunResult(point=dict(point), status="failed",
                                         message="failure injected by the analytic engine (failure_rate)",
                                         diagnostics=diag))
                continue
            y1, y2 = self.responses(params)
            max_travel = float(params.get("loading.max_travel", 1.5e-3))
            if y1 > max_travel:
                x = np.linspace(0.0, max_travel, self.n_samples)
                f = y2 * (x / y1) ** 1.5
                diag["wall_s"] = time.perf_counter() - t0
                results.append(RunResult(point=dict(point), status="no-crush",
                                         message=f"no crushing within loading.max_travel = {max_travel:g} m",
                                         travel_m=x, force_top_N=f, force_bottom_N=f.copy(),
                                         diagnostics=diag))
                continue
            x, f = self._curve(y1, y2, max_travel)
            diag["wall_s"] = time.perf_counter() - t0
            results.append(RunResult(point=dict(point), status="ok", crushing_displacement_m=y1,
                                     crushing_load_N=y2, travel_m=x, force_top_N=f,
                                     force_bottom_N=f.copy(), diagnostics=diag))
        return results
