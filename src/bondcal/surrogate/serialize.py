"""Save and load trained surrogates as versioned JSON (never pickle).

The file holds the format tag and version, the kind, the constructor parameters (seed included),
factor and response names and units, the data range, the learned state of that kind (network
weights, scaling and split; GP kernel hyper-parameters and training data; RSM coefficients) and
the metrics. Floats are written with Python's shortest round-trip repr, so a loaded model gives
bit-identical predictions.

A file is checked before it is used (:func:`load_surrogate`, :func:`check_document`): at most
``BONDCAL_MAX_MODEL_BYTES`` (:mod:`bondcal.limits`, 64 MiB), UTF-8 JSON without NaN or Infinity,
the schema of its kind, every array's shape against the factors and responses, finite numbers,
and finite predictions over the factor box. Anything else is one :class:`InputFileError` line
naming the file and the field.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bondcal import __version__
from bondcal.core.errors import ConfigError, InputFileError
from bondcal.core.io import jsonable

from .base import MAX_EXTRAPOLATION, SurrogateBase, widths_outside
from .registry import SURROGATES

FORMAT = "bondcal-surrogate"
VERSION = 1

#: Surrogate kinds by name (the ``--model`` choices): the registry
#: :data:`bondcal.surrogate.registry.SURROGATES` (name -> :class:`~bondcal.surrogate.registry.SurrogateKind`).
KINDS = SURROGATES


def make_surrogate(kind: str, **params) -> SurrogateBase:
    """A new, unfitted surrogate of ``kind`` (a name of :data:`~bondcal.surrogate.registry.SURROGATES`:
    "pso-bp", "bp", "gp", "rsm", and any kind registered)."""
    if kind not in KINDS:
        from bondcal.core.errors import suggest

        raise ConfigError(f"Unknown surrogate kind {kind!r}.{suggest(kind, KINDS)} Valid kinds: {', '.join(KINDS)}.")
    cls = KINDS[kind].cls
    valid = cls().get_params()
    unknown = [p for p in params if p not in valid]
    if unknown:
        from bondcal.core.errors import unknown_key

        raise unknown_key(unknown[0], valid, f"the {kind} surrogate")
    return cls(**params)


def surrogate_to_dict(model: SurrogateBase) -> dict:
    """The JSON document of a fitted surrogate."""
    if not hasattr(model, "response_names_"):
        raise ConfigError(f"This {model.kind} surrogate is not fitted yet; call fit() before saving it.")
    params = model.get_params()
    return jsonable(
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


class _Bad(Exception):
    """A field of the document that does not fit the schema (message: the field and why)."""


def _field(d, key: str, where: str):
    if not isinstance(d, dict):
        raise _Bad(f"'{where}' must be an object")
    if key not in d:
        raise _Bad(f"'{where}.{key}' is missing" if where else f"'{key}' is missing")
    return d[key]


def _names(d, key: str, where: str, n: int | None = None) -> list[str]:
    v = _field(d, key, where)
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise _Bad(f"'{where}.{key}' must be a list of strings")
    if n is None and (not v or len(set(v)) != len(v) or not all(x.strip() for x in v)):
        raise _Bad(f"'{where}.{key}' must be distinct non-empty names")
    if n is not None and len(v) != n:
        raise _Bad(f"'{where}.{key}' has {len(v)} entries for {n} columns")
    return v


def _array(v, name: str, shape: tuple) -> np.ndarray:
    """``v`` as a finite float array of ``shape`` (None in ``shape``: any length)."""
    if not isinstance(v, list):
        raise _Bad(f"'{name}' must be a list of numbers")
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise _Bad(f"'{name}' must hold numbers only (a ragged or non-numeric list)") from None
    if a.ndim != len(shape) or any(want is not None and got != want for got, want in zip(a.shape, shape)):
        want = " x ".join("n" if w is None else str(w) for w in shape)
        raise _Bad(f"'{name}' has shape {' x '.join(map(str, a.shape)) or 'scalar'}, expected {want}")
    bad = _not_a_number(v, len(shape))
    if bad is not None:  # numpy reads true as 1.0 and "2.5" as 2.5
        raise _Bad(f"'{name}' must hold numbers only. Got {json.dumps(bad)[:40]}")
    if a.size and not np.all(np.isfinite(a)):
        raise _Bad(f"'{name}' holds a non-finite value (NaN, null or infinite)")
    return a


def _not_a_number(v: list, depth: int):
    """The first leaf of the ``depth``-deep list ``v`` that is not a JSON number or null (a bool, a
    string), else None."""
    rows = [v]
    for _ in range(depth - 1):
        rows = [x for r in rows for x in r]
    for row in rows:
        for x in row:
            if type(x) is not float and type(x) is not int and x is not None:
                return x
    return None


def _int(v, name: str, lo: int, hi: float) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise _Bad(f"'{name}' must be a whole number in [{lo}, {hi:.6g}]. Got {str(v)[:40]!r}")
    return v


@dataclass(frozen=True)
class StateShape:
    """What the ``state`` of a surrogate document is checked against (a kind's ``check_state``).

    Attributes
    ----------
    n_factors, n_responses, n_samples : int
        ``i``, ``k`` and ``n`` of the document's checked ``data``.
    limits : Limits
        :func:`bondcal.limits.limits` (the sizes a document may ask for).
    data : dict, optional
        The checked ``data`` (its ``input_min/max`` and ``output_min/max``: the range every kind
        scales by).
    """

    n_factors: int
    n_responses: int
    n_samples: int
    limits: Any
    data: dict | None = None

    def scaling(self, state, name: str, m: int) -> None:
        """``state.scaling.<name>``: ``min`` and ``max`` of ``m`` columns, max > min, the data's
        range of that side (every kind fits its scaling to all its runs; a scaling of 1e308 mapped
        every input to -1 and ``invert`` searched a flat surface)."""
        sc = _field(_field(state, "scaling", "state"), name, "state.scaling")
        lo = _array(_field(sc, "min", f"state.scaling.{name}"), f"state.scaling.{name}.min", (m,))
        hi = _array(_field(sc, "max", f"state.scaling.{name}"), f"state.scaling.{name}.max", (m,))
        if np.any(hi <= lo):
            raise _Bad(f"'state.scaling.{name}' has max <= min for a column (a constant column cannot be scaled)")
        if self.data is not None and not (np.array_equal(lo, self.data[f"{name}_min"])
                                          and np.array_equal(hi, self.data[f"{name}_max"])):
            raise _Bad(f"'state.scaling.{name}' is not the range of the training runs ('data.{name}_min/max')")


def check_network_state(state, shape: StateShape) -> None:
    """The state of a network kind (pso-bp, bp): hidden size, weights, scaling, split, training record."""
    from .network import n_weights

    i, k, n = shape.n_factors, shape.n_responses, shape.n_samples
    h = _int(_field(state, "hidden", "state"), "state.hidden", 1, shape.limits.max_hidden)
    _array(_field(state, "weights", "state"), "state.weights", (n_weights(i, h, k),))
    shape.scaling(state, "input", i)
    shape.scaling(state, "output", k)
    split = _field(state, "split", "state")
    if not isinstance(split, dict):
        raise _Bad("'state.split' must be an object")
    for part, idx in split.items():
        a = _array(idx, f"state.split.{part}", (None,))
        if a.size and (np.any(a < 0) or np.any(a >= n) or np.any(a != np.round(a))):
            raise _Bad(f"'state.split.{part}' holds a row index outside 0..{n - 1}")
    _check_train_record(_field(state, "train_record", "state"))


def _check_train_record(rec) -> None:
    """``state.train_record`` (the per-epoch MSEs the report plots): its keys and their kinds. An
    unknown key was a TypeError quoted from the record's constructor."""
    if not isinstance(rec, dict):
        raise _Bad("'state.train_record' must be an object")
    lists, known = ("perf", "vperf", "tperf", "mu"), ("perf", "vperf", "tperf", "mu", "best_epoch", "stop")
    for key, v in rec.items():
        name = f"state.train_record.{key}"
        if key not in known:
            raise _Bad(f"'{name}' is not a key of a training record (keys: {', '.join(known)})")
        if key in lists and (not isinstance(v, list) or _not_a_number(v, 1) is not None):
            raise _Bad(f"'{name}' must be a list of numbers (an MSE per epoch; null for none)")
    if "best_epoch" in rec:
        _int(rec["best_epoch"], "state.train_record.best_epoch", 0, 1e12)
    if not isinstance(rec.get("stop", ""), str):
        raise _Bad("'state.train_record.stop' must be a string (why training stopped)")


def check_gp_state(state, shape: StateShape) -> None:
    """The state of the Gaussian process: its size against the memory limit, scaling, kernel hyper-parameters."""
    from bondcal.limits import Limits

    from .baselines import _gp_kernel

    i, k, n = shape.n_factors, shape.n_responses, shape.n_samples
    if 8.0 * n * n > shape.limits.max_memory:  # loading refits the GP on its n x n kernel matrix
        raise _Bad(f"'data.n_samples' = {n} needs a {n} x {n} kernel matrix, above the memory limit "
                   f"({Limits.variable('max_memory')})")
    shape.scaling(state, "input", i)
    theta = _field(state, "kernel_theta", "state")
    if not isinstance(theta, list) or len(theta) != k:
        raise _Bad(f"'state.kernel_theta' must hold one list per response ({k})")
    kernel = _gp_kernel(i)
    m = kernel.theta.size
    lo_b, hi_b = kernel.bounds[:, 0] - 1e-6, kernel.bounds[:, 1] + 1e-6  # ln of the fit's bounds
    for c, t in enumerate(theta):
        a = _array(t, f"state.kernel_theta[{c}]", (m,))
        if np.any(a < lo_b) or np.any(a > hi_b):  # exp() of it overflows in scikit-learn, with warnings
            j = int(np.argmax((a < lo_b) | (a > hi_b)))
            raise _Bad(f"'state.kernel_theta[{c}][{j}]' = {a[j]:.4g} lies outside the kernel's bounds "
                       f"[{kernel.bounds[j, 0]:.4g}, {kernel.bounds[j, 1]:.4g}] (ln of the hyper-parameter)")


def check_rsm_state(state, shape: StateShape) -> None:
    """The state of the quadratic response surface: scaling, its terms and coefficients."""
    from .baselines import n_quadratic_terms, quadratic_terms

    i, k = shape.n_factors, shape.n_responses
    shape.scaling(state, "input", i)
    terms = _field(state, "terms", "state")
    m = n_quadratic_terms(i)  # counted before they are built: a file of 1e6 factors asked for 5e11
    if not isinstance(terms, list) or len(terms) != m or terms != [list(t) for t in quadratic_terms(i)]:
        raise _Bad(f"'state.terms' must be the {m} terms of a quadratic in {i} factors")
    _array(_field(state, "coef", "state"), "state.coef", (m, k))


def _range_of(data: dict, side: str, A: np.ndarray, names: list[str], key: str) -> None:
    """``data.<side>_min`` and ``_max`` must be the range of the training runs ``data.<key>``, with
    max > min: the search box of ``invert`` and the range its targets are checked against (min >
    max, or a range the runs do not have, was searched as given, without a word)."""
    lo, hi = np.asarray(data[f"{side}_min"], float), np.asarray(data[f"{side}_max"], float)
    for c, name in enumerate(names):
        if not (lo[c] == A[:, c].min() and hi[c] == A[:, c].max()):
            raise _Bad(f"'data.{side}_min/max' of '{name}' [{lo[c]:.6g}, {hi[c]:.6g}] is not the range of "
                       f"its training runs in 'data.{key}' [{A[:, c].min():.6g}, {A[:, c].max():.6g}]")
        if not lo[c] < hi[c]:
            raise _Bad(f"'data.{side}_min/max' of '{name}' is [{lo[c]:.6g}, {hi[c]:.6g}]: the column is constant in "
                       f"'data.{key}', and a surrogate is never trained on that")


def check_document(doc, source: str = "the model") -> None:
    """Check a surrogate document's schema, shapes and values before it is used.

    The common fields here; the ``state`` by its kind's ``check_state``
    (:class:`~bondcal.surrogate.registry.SurrogateKind`).

    Raises
    ------
    InputFileError
        One line naming ``source`` and the first field that does not fit.
    """
    from bondcal.limits import limits

    lim = limits()
    try:
        data = _field(doc, "data", "")
        fn = _names(data, "factor_names", "data")
        rn = _names(data, "response_names", "data")
        i, k = len(fn), len(rn)
        _names(data, "factor_units", "data", i)
        _names(data, "response_units", "data", k)
        n = _int(_field(data, "n_samples", "data"), "data.n_samples", 1, 10 * lim.max_runs)
        for key, m in (("input_min", i), ("input_max", i), ("output_min", k), ("output_max", k)):
            _array(_field(data, key, "data"), f"data.{key}", (m,))
        _range_of(data, "input", _array(_field(data, "X", "data"), "data.X", (n, i)), fn, "X")
        _range_of(data, "output", _array(_field(data, "Y", "data"), "data.Y", (n, k)), rn, "Y")
        state = _field(doc, "state", "")
        if not isinstance(doc.get("params", {}), dict):
            raise _Bad("'params' must be an object")
        kind = doc["kind"]
        entry = SURROGATES.get(kind) if isinstance(kind, str) else None
        check = entry.state_checker() if entry is not None else None
        if check is not None:
            check(state, StateShape(i, k, n, lim, data))
    except _Bad as exc:
        raise InputFileError(f"{source}: not a usable bondcal surrogate: {exc}.") from None


#: Training runs at which a loaded model's predictions are checked (evenly spread over the runs).
CHECKED_RUNS = 1000


def _check_predictions(model: SurrogateBase, source: str) -> None:
    """The model must predict finite values at the centre and the corners of its factor box, and
    at its own training runs values within :data:`~bondcal.surrogate.base.MAX_EXTRAPOLATION` widths
    of their range (weights of 1e300 predicted -1.9e300 N there, and ``invert`` printed it)."""
    lo, hi = np.asarray(model.input_min_, float), np.asarray(model.input_max_, float)
    X = np.vstack([0.5 * (lo + hi), lo, hi])
    with np.errstate(all="ignore"):
        Y = model.predict(X)
    if not np.all(np.isfinite(Y)):
        raise InputFileError(f"{source}: the surrogate predicts non-finite values inside its factor box "
                             f"(damaged weights or coefficients); train it again with `bondcal train`.")
    rows = np.unique(np.linspace(0, model.n_samples_ - 1, min(model.n_samples_, CHECKED_RUNS)).round().astype(int))
    with np.errstate(all="ignore"):
        Y = model.predict(model.X_train_[rows])
    far = widths_outside(Y, model.output_min_, model.output_max_) > MAX_EXTRAPOLATION
    if far.any():
        r, c = (int(a[0]) for a in np.nonzero(far))
        name = model.response_names_[c]
        raise InputFileError(f"{source}: the surrogate predicts {name} = {Y[r, c]:.4g} at its training run "
                             f"{rows[r] + 1}, more than {MAX_EXTRAPOLATION:g} times the width of the training range "
                             f"[{model.output_min_[c]:.6g}, {model.output_max_[c]:.6g}] outside it (damaged weights "
                             f"or coefficients); train it again with `bondcal train`.")


def surrogate_from_dict(doc: dict, source: str = "the model") -> SurrogateBase:
    """Rebuild a surrogate from :func:`surrogate_to_dict`'s document (checked first, see
    :func:`check_document`)."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise InputFileError(f"{source} is not a bondcal surrogate (format {got!r}, expected {FORMAT!r}).")
    if isinstance(doc.get("version"), bool) or doc.get("version") != VERSION:  # true == 1 in Python
        raise InputFileError(
            f"{source} is a bondcal surrogate of version {doc.get('version')!r}; this bondcal "
            f"reads version {VERSION}: train it again with `bondcal train`."
        )
    kind = doc.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        raise InputFileError(f"{source} holds an unknown surrogate kind {str(kind)[:40]!r} (known: {', '.join(KINDS)}).")
    check_document(doc, source)
    try:
        cls = KINDS[kind].cls
        defaults = cls().get_params()
        params = {}
        for key, value in doc["params"].items():
            if key in defaults:
                params[key] = tuple(value) if isinstance(defaults[key], tuple) else value
        model = cls(**params)
        model._load_common_state(doc["data"])
        model._load_state(doc["state"])
        model.metrics_ = doc.get("metrics")
        _check_predictions(model, source)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, ArithmeticError) as exc:
        text = str(exc).splitlines()[0][:200] if str(exc) else ""
        raise InputFileError(f"{source} is a damaged bondcal surrogate ({type(exc).__name__}: {text}).") from None
    return model


def save_surrogate(model: SurrogateBase, path) -> Path:
    """Write a fitted surrogate to ``path`` (JSON, atomically) and return the path."""
    from bondcal.atomic import atomic_write_text

    path = Path(path)
    text = json.dumps(surrogate_to_dict(model), indent=1, allow_nan=False) + "\n"
    try:
        atomic_write_text(path, text)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot write the model ({exc.strerror or exc}).") from None
    return path


def load_surrogate(path) -> SurrogateBase:
    """Read a surrogate written by :func:`save_surrogate`.

    Raises
    ------
    InputFileError
        Missing or unreadable file, not JSON, not a bondcal surrogate, another format version.
    """
    from bondcal.limits import read_input

    path = Path(path)
    try:  # a regular file of at most max_model_bytes, never more read whatever the file claims
        raw = read_input(path, "model file", "max_model_bytes")
    except FileNotFoundError:
        raise InputFileError(f"Cannot read model file {path}: no such file.") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{path} is not a bondcal surrogate (not UTF-8 text: byte 0x{raw[exc.start]:02x} "
                             f"at offset {exc.start}).") from None

    def no_constant(name):
        raise ValueError(f"{name} is not a number bondcal accepts")

    try:
        doc = json.loads(text, parse_constant=no_constant)
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{path} is not a bondcal surrogate (not JSON: {exc.msg}, line {exc.lineno}).") from None
    except ValueError as exc:
        raise InputFileError(f"{path} is not a bondcal surrogate ({exc}).") from None
    except RecursionError:
        raise InputFileError(f"{path} is not a bondcal surrogate (JSON nested too deeply).") from None
    return surrogate_from_dict(doc, source=str(path))
