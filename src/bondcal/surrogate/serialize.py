"""Save and load trained surrogates as versioned JSON (never pickle).

The file holds the format tag and version, the kind, the constructor parameters (seed included),
factor and response names and units, the data range, the learned state of that kind (network
weights, scaling and split; GP kernel hyper-parameters and training data; RSM coefficients) and
the metrics. Floats are written with Python's shortest round-trip repr, so a loaded model gives
bit-identical predictions.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from bondcal import __version__
from bondcal.errors import ConfigError, InputFileError

from .baselines import BPRegressor, GPRegressor, QuadraticRSM
from .base import SurrogateBase
from .psobp import PSOBPRegressor

FORMAT = "bondcal-surrogate"
VERSION = 1

#: Surrogate kinds by name (the ``--model`` choices).
KINDS: dict[str, type[SurrogateBase]] = {
    "pso-bp": PSOBPRegressor,
    "bp": BPRegressor,
    "gp": GPRegressor,
    "rsm": QuadraticRSM,
}


def make_surrogate(kind: str, **params) -> SurrogateBase:
    """A new, unfitted surrogate of ``kind`` ("pso-bp", "bp", "gp", "rsm")."""
    if kind not in KINDS:
        from bondcal.errors import suggest

        raise ConfigError(f"Unknown surrogate kind {kind!r}.{suggest(kind, KINDS)} Valid kinds: {', '.join(KINDS)}.")
    cls = KINDS[kind]
    valid = cls().get_params()
    unknown = [p for p in params if p not in valid]
    if unknown:
        from bondcal.errors import unknown_key

        raise unknown_key(unknown[0], valid, f"the {kind} surrogate")
    return cls(**params)


def _plain(obj):
    """JSON-ready copy: numpy to Python, tuples to lists, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def surrogate_to_dict(model: SurrogateBase) -> dict:
    """The JSON document of a fitted surrogate."""
    if not hasattr(model, "response_names_"):
        raise ConfigError(f"This {model.kind} surrogate is not fitted yet; call fit() before saving it.")
    params = model.get_params()
    return _plain(
        {
            "format": FORMAT,
            "version": VERSION,
            "kind": model.kind,
            "bondcal_version": __version__,
            "params": params,
            "seed": params.get("seed"),
            "data": model._common_state(),
            "state": model._state(),
            "metrics": model.metrics_,
        }
    )


def surrogate_from_dict(doc: dict, source: str = "the model") -> SurrogateBase:
    """Rebuild a surrogate from :func:`surrogate_to_dict`'s document."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise InputFileError(f"{source} is not a bondcal surrogate (format {got!r}, expected {FORMAT!r}).")
    if doc.get("version") != VERSION:
        raise InputFileError(
            f"{source} is a bondcal surrogate of version {doc.get('version')!r}; this bondcal "
            f"reads version {VERSION}: train it again with `bondcal train`."
        )
    kind = doc.get("kind")
    if kind not in KINDS:
        raise InputFileError(f"{source} holds an unknown surrogate kind {kind!r} (known: {', '.join(KINDS)}).")
    try:
        cls = KINDS[kind]
        defaults = cls().get_params()
        params = {}
        for key, value in doc["params"].items():
            if key in defaults:
                params[key] = tuple(value) if isinstance(defaults[key], tuple) else value
        model = cls(**params)
        model._load_common_state(doc["data"])
        model._load_state(doc["state"])
        model.metrics_ = doc.get("metrics")
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFileError(f"{source} is a damaged bondcal surrogate ({type(exc).__name__}: {exc}).") from None
    return model


def save_surrogate(model: SurrogateBase, path) -> Path:
    """Write a fitted surrogate to ``path`` (JSON) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(surrogate_to_dict(model), indent=1, allow_nan=False) + "\n")
    return path


def load_surrogate(path) -> SurrogateBase:
    """Read a surrogate written by :func:`save_surrogate`.

    Raises
    ------
    InputFileError
        Missing or unreadable file, not JSON, not a bondcal surrogate, another format version.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputFileError(f"Cannot read model file {path}: {exc.strerror or exc}.") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{path} is not a bondcal surrogate (not JSON: {exc.msg}, line {exc.lineno}).") from None
    return surrogate_from_dict(doc, source=str(path))
