"""Figures of an earlier report that are still up to date: kept instead of drawn again.

A figure drawn from ``inputs`` (:meth:`bondcal.report.context.ReportContext.figure`) is a function
of those values, of the code that draws it and of matplotlib's set-up. Its key is the SHA-256 of
all of them (:func:`figure_key`): the figure's name and drawing function, every value of
``inputs`` (:func:`digest`), the source of the ``bondcal`` package, the versions of Python and of
matplotlib, numpy, Pillow, pandas, scipy and scikit-learn, matplotlib's rc parameters and the
font it finds. ``report/figures/inputs.json``
holds, per figure, its key and the SHA-256 of its PNG and SVG as written. The next build keeps a
figure whose key and both files' hashes are unchanged (:meth:`FigureCache.reuse`), and draws the
rest; the files are then the same, byte for byte, as a build that draws every figure.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..atomic import atomic_write_bytes
from ..core.errors import BondcalError

#: The record of the figures written, in ``report/figures/``.
RECORD = "inputs.json"

#: The distributions whose version is part of every key.
LIBRARIES = ("matplotlib", "numpy", "pillow", "pandas", "scipy", "scikit-learn")

_CODE: list[str] = []  # the package source's SHA-256, computed once per process


def digest(value: Any) -> str | None:
    """SHA-256 of a figure's input value, or None when it holds something this cannot read.

    Numbers, text, bytes, paths, lists, tuples, dicts (in their order: a legend's order follows
    it), sets, numpy arrays and scalars, pandas frames and series (index, columns, dtypes and
    values), dataclasses and plain objects (their type and attributes) are read; anything else
    (a function, an open file, a random generator) makes the value unreadable, and its figure is
    drawn every time.
    """
    h = hashlib.sha256()
    try:
        _feed(h, value, set())
    except TypeError:
        return None
    return h.hexdigest()


def _feed(h, v: Any, seen: set[int]) -> None:
    """Add ``v`` to hash ``h``, tagged with its type; TypeError for what :func:`digest` cannot read."""
    t = type(v)
    h.update(f"<{t.__module__}.{t.__qualname__}>".encode())
    if v is None or isinstance(v, (bool, int, float, complex, str, np.generic)):
        h.update(repr(v).encode())
    elif isinstance(v, (bytes, bytearray, Path)):
        h.update(bytes(v) if not isinstance(v, Path) else str(v).encode())
    elif isinstance(v, np.ndarray):
        h.update(f"{v.dtype.str}{v.shape}".encode())
        if v.dtype.hasobject:
            _feed(h, v.tolist(), seen)
        else:
            h.update(np.ascontiguousarray(v).tobytes())
    elif id(v) in seen:
        raise TypeError("a value that holds itself")
    else:
        _feed_container(h, v, seen | {id(v)})


def _feed_container(h, v: Any, seen: set[int]) -> None:
    """The containers and objects of :func:`_feed`."""
    if isinstance(v, (list, tuple)):
        h.update(str(len(v)).encode())
        for x in v:
            _feed(h, x, seen)
    elif isinstance(v, dict):
        _feed(h, list(v.items()), seen)
    elif isinstance(v, (set, frozenset)):
        h.update("".join(sorted(digest(x) or "?" for x in v)).encode())
    elif isinstance(v, pd.DataFrame):
        _feed(h, [v.index, list(v.columns), [(str(d), v.iloc[:, i]) for i, d in enumerate(v.dtypes)]], seen)
    elif isinstance(v, (pd.Series, pd.Index)):
        _feed(h, [str(v.dtype), getattr(v, "name", None), v.to_numpy()], seen)
    elif dataclasses.is_dataclass(v) and not isinstance(v, type):
        _feed(h, [(f.name, getattr(v, f.name)) for f in dataclasses.fields(v)], seen)
    elif hasattr(v, "__dict__") and not callable(v) and not isinstance(v, type):
        _feed(h, vars(v), seen)
    else:
        raise TypeError(f"cannot digest a {type(v).__name__}")


def _code() -> str:
    """SHA-256 of every ``.py`` file of the ``bondcal`` package (its drawing code) and the versions
    of Python and of the libraries that draw, encode or compute what is drawn; once per process."""
    if not _CODE:
        h = hashlib.sha256()
        root = Path(__file__).resolve().parents[1]
        for p in sorted(root.rglob("*.py")):
            h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes())
        h.update(repr([platform.python_version(), *map(_version, LIBRARIES)]).encode())
        _CODE.append(h.hexdigest())
    return _CODE[0]


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _setup() -> str:
    """matplotlib's rc parameters (a user's ``matplotlibrc``) and the font it finds."""
    import matplotlib
    from matplotlib import font_manager

    rc = sorted((k, repr(v)) for k, v in matplotlib.rcParams.items())
    return digest([rc, font_manager.findfont(font_manager.FontProperties())]) or ""


def figure_key(name: str, draw: Any, inputs: tuple) -> str | None:
    """The key of figure ``name`` drawn by ``draw(*inputs)``, or None when ``inputs`` cannot be
    read (:func:`digest`)."""
    values = digest(inputs)
    if values is None:
        return None
    what = f"{getattr(draw, '__module__', '')}.{getattr(draw, '__qualname__', type(draw).__qualname__)}"
    return digest([name, what, values, _code(), _setup()])


def file_hash(data: bytes) -> str:
    """SHA-256 of a figure file's bytes."""
    return hashlib.sha256(data).hexdigest()


def _read(path: Path) -> bytes:
    """The bytes of a file of the last build: a regular file of at most ``BONDCAL_MAX_DATA_BYTES``,
    read without blocking (a named pipe put at ``figures/inputs.json`` or at a figure's name hung
    ``bondcal report``); :class:`BondcalError` otherwise."""
    from ..core.io import read_regular_file
    from ..limits import limits

    return read_regular_file(path, limits().max_data_bytes, "report figure file")


class FigureCache:
    """The figures of ``directory`` (``report/figures/``) that an earlier build recorded, and
    those this build writes.

    Parameters
    ----------
    directory : Path
        The report's ``figures/`` folder.
    """

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self.written: dict[str, dict[str, str]] = {}
        try:
            old = json.loads(_read(self.directory / RECORD).decode("utf-8"))
        except (OSError, ValueError, BondcalError):  # none yet, not a file, unreadable or damaged: all drawn
            old = {}
        self.old = old if isinstance(old, dict) else {}

    def reuse(self, name: str, key: str | None) -> bytes | None:
        """The PNG bytes of figure ``name`` when its files are the ones recorded with ``key``
        (each file there and its SHA-256 the recorded one), else None (it must be drawn)."""
        entry = self.old.get(name)
        if key is None or not isinstance(entry, dict) or entry.get("key") != key:
            return None
        try:
            png, svg = _read(self.directory / f"{name}.png"), _read(self.directory / f"{name}.svg")
        except (OSError, BondcalError):  # gone, or a pipe, a device, a folder put there: drawn again
            return None
        if file_hash(png) != entry.get("png") or file_hash(svg) != entry.get("svg"):
            return None  # deleted, edited or damaged since
        self.written[name] = entry
        return png

    def record(self, name: str, key: str | None, png: bytes, svg: bytes) -> None:
        """Note figure ``name`` as just written from inputs of ``key`` (not kept when None)."""
        if key is not None:
            self.written[name] = {"key": key, "png": file_hash(png), "svg": file_hash(svg)}

    def save(self) -> None:
        """Write ``inputs.json``: the figures of this build with a key, in name order."""
        text = json.dumps(dict(sorted(self.written.items())), indent=1) + "\n"
        atomic_write_bytes(self.directory / RECORD, text.encode())
