"""The small format helpers every reader and writer shares: JSON values, delimiters, TOML tables.

* :func:`jsonable` — a JSON-ready copy of a result (numpy to Python, non-finite floats to
  ``null``), for the files people and other programs read (stage files, model.json, ``--json``);
* :func:`json_default` — the ``default=`` hook of :func:`json.dumps` for canonical forms that
  keep NaN as written (the store's settings and diagnostics);
* :func:`sniff_delimiter` — tab, semicolon or comma, as tester exports and exchanged tables use;
* :func:`flatten` — a TOML table to dotted parameter keys (``[model.bond] radius`` and
  ``"bond.radius"`` alike);
* :func:`read_regular_file` / :func:`read_text_file` — the one reader of every file a user gives:
  regular files only, size checked before reading;
* :func:`parse_toml` — TOML with its nesting depth bounded (:data:`MAX_NESTING`).
"""

from __future__ import annotations

import math
import os
import re
import stat
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import BondcalError, ConfigError, InputFileError

#: Delimiters tried, in order of preference: a decimal comma never hides a tab or a semicolon.
DELIMITERS = ("\t", ";", ",")


def jsonable(obj: Any) -> Any:
    """JSON-ready copy of ``obj``.

    Mappings get string keys, tuples and arrays become lists, numpy scalars become Python ones,
    and non-finite floats (NaN, +-inf) become ``None``, so the text is strict JSON. Anything else
    is returned as it is.
    """
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def json_default(o: Any) -> Any:
    """``default=`` of :func:`json.dumps`: numpy scalars and arrays as Python, anything else as text."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def sniff_delimiter(lines: Iterable[str], candidates: Sequence[str] = DELIMITERS) -> str | None:
    """The delimiter of delimited text lines, or None (whitespace-separated, or no delimiter).

    The first of ``candidates`` found the same, non-zero number of times on every non-blank line;
    failing that (ragged rows: several specimens of different lengths, quoted cells), the first
    found on every non-blank line.

    Parameters
    ----------
    lines : iterable of str
        The lines to judge (callers pass a sample: the data lines, or the whole small table).
    candidates : sequence of str
        Delimiters in order of preference.
    """
    sample = [ln for ln in lines if ln.strip()]
    if not sample:
        return None
    for d in candidates:
        counts = {ln.count(d) for ln in sample}
        if len(counts) == 1 and counts.pop() > 0:
            return d
    for d in candidates:
        if all(ln.count(d) for ln in sample):
            return d
    return None


def flatten(table: Mapping[str, Any], prefix: str = "", *, where: str = "the table") -> dict[str, Any]:
    """A nested TOML table as dotted keys.

    ``{"bond": {"radius": 2e-4}, "loading.platen_speed": 0.1}`` gives
    ``{"bond.radius": 2e-4, "loading.platen_speed": 0.1}``; values are not validated here.

    Raises
    ------
    ConfigError
        One key written twice (a quoted ``"bond.radius"`` and a dotted ``bond.radius``: one of
        them would be dropped), or a table nested deeper than :data:`MAX_NESTING`.
    """
    out: dict[str, Any] = {}
    stack = [(prefix, iter(table.items()))]  # iterative, in file order: any depth is safe to walk
    while stack:
        pre, items = stack[-1]
        item = next(items, None)
        if item is None:
            stack.pop()
            continue
        k, v = item
        key = f"{pre}.{k}" if pre else str(k)
        if isinstance(v, Mapping):
            if len(stack) >= MAX_NESTING:
                raise ConfigError(f"{where}: tables nested more than {MAX_NESTING} deep under '{key}'.")
            stack.append((key, iter(v.items())))
        elif key in out:
            raise ConfigError(f"{where}: the key '{key}' is written twice (quoted and dotted, or in two tables); "
                              f"keep one.")
        else:
            out[key] = v
    return out


#: Deepest nesting of tables and arrays a TOML file (and any table bondcal flattens) may have. A
#: study config needs 4 (``[ascent.factorial_range] "bond.radius" = [lo, hi]``); 32 leaves room
#: for any hand-written file and keeps every recursive walk far from Python's recursion limit.
MAX_NESTING = 32

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a named pipe"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, for a message: ``"a named pipe"``, ``"a folder"``, ...
    (``"a regular file"`` for one)."""
    if stat.S_ISREG(mode):
        return "a regular file"
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def read_regular_file(path: str | Path, max_bytes: float, what: str, *, limit: str = "",
                      error: type[BondcalError] = InputFileError) -> bytes:
    """The bytes of ``path``, which must be a regular file of at most ``max_bytes`` bytes.

    The one reader of every file a user gives bondcal (configs, tester curves, results tables,
    packings, ``model.json``). The file is opened without blocking (a named pipe never hangs),
    its kind and size are checked on the open descriptor before anything is read (``/dev/zero``,
    a folder or a sparse 400 MiB file are one line, never an allocation), and at most
    ``max_bytes + 1`` bytes are read, whatever the file claims.

    Parameters
    ----------
    path : str or Path
    max_bytes : float
        Largest size accepted, bytes.
    what : str
        What the file is, for the message (``"study config"``).
    limit : str, optional
        The environment variable that sets ``max_bytes`` (named in the message).
    error : type
        The :class:`BondcalError` raised.

    Raises
    ------
    FileNotFoundError
        No such file (callers say what to do about it).
    BondcalError
        ``error``: not a regular file, too large, or unreadable; one line naming the file.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror or exc}).") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{path}: is {file_kind(st.st_mode)}, not a file; the {what} must be a regular file.")
        if st.st_size > max_bytes:
            raise error(_too_large(path, st.st_size, max_bytes, what, limit))
        chunks, n = [], 0
        while n <= max_bytes:
            b = os.read(fd, min(1 << 20, int(max_bytes) + 1 - n))
            if not b:
                break
            chunks.append(b)
            n += len(b)
        if n > max_bytes:  # it grew while being read
            raise error(_too_large(path, n, max_bytes, what, limit))
        return b"".join(chunks)
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror or exc}).") from None
    finally:
        os.close(fd)


def _too_large(path: Path, size: float, max_bytes: float, what: str, limit: str) -> str:
    return (f"{path}: {size / 2**20:.4g} MiB, larger than the limit of {max_bytes / 2**20:.4g} MiB for a {what}"
            f"{f' ({limit})' if limit else ''}; not a {what}, or raise the limit.")


def read_text_file(path: str | Path, max_bytes: float, what: str, *, encoding: str = "utf-8", limit: str = "",
                   error: type[BondcalError] = InputFileError) -> str:
    """:func:`read_regular_file` decoded; a byte that is not ``encoding`` is one line naming its offset."""
    raw = read_regular_file(path, max_bytes, what, limit=limit, error=error)
    try:
        return raw.decode(encoding)
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not {encoding} text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
                    f"the {what} must be a text file.") from None


_TOML_TOKENS = re.compile(r'"""(?:[^\\]|\\.)*?"""|\'\'\'.*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'|#[^\n]*|[\[\]{}=,.\n]',
                          re.S)


def toml_depth(text: str) -> int:
    """An upper bound of the nesting depth of TOML text, from a cheap scan (no parsing).

    Counts the open ``[ ]`` and ``{ }`` and the dots of the key being read (a dotted key
    ``a.b.c = 1`` or a header ``[a.b.c]`` nests as deep as brackets do); strings and comments
    are skipped, and a dot in a value (``1.5``) is not a key's.
    """
    stack: list[str] = []  # "h" header, "[" array, "{" inline table
    in_key, dots, header_dots, deepest = True, 0, 0, 0
    for m in _TOML_TOKENS.finditer(text):
        c = m.group()
        if c == "\n":
            if not stack or stack[-1] == "h":
                stack.clear()
                in_key, dots = True, 0
        elif c == "[":
            if in_key and (not stack or stack[-1] == "h"):
                stack.append("h")  # a header, [a.b] or [[a.b]]
                header_dots = 0
            else:
                stack.append("[")
                in_key = False
        elif c == "{":
            stack.append("{")
            in_key, dots = True, 0
        elif c in "]}":
            if stack:
                closed = stack.pop()
                if closed == "h" and (not stack or stack[-1] != "h"):
                    header_dots = dots + 1  # the keys below it nest under the header's tables
                    dots = 0
        elif c == "=":
            in_key = False
        elif c == ",":
            if stack and stack[-1] == "{":
                in_key, dots = True, 0
        elif c == "." and in_key:
            dots += 1
        deepest = max(deepest, len(stack) + dots + (header_dots if not stack or stack[-1] != "h" else 0))
    return deepest


def nesting_depth(obj: Any) -> int:
    """Deepest nesting of mappings and lists in ``obj`` (iterative: any depth is safe to measure)."""
    deepest, todo = 0, [(obj, 0)]
    while todo:
        node, d = todo.pop()
        if isinstance(node, Mapping):
            children = node.values()
        elif isinstance(node, list):
            children = node
        else:
            continue
        deepest = max(deepest, d + 1)
        if d + 1 > 4 * MAX_NESTING:
            break  # deep enough to refuse; the rest need not be walked
        todo.extend((c, d + 1) for c in children)
    return deepest


def parse_toml(text: str, path: str | Path, what: str, *, error: type[BondcalError] = ConfigError) -> dict[str, Any]:
    """Parse TOML ``text`` read from ``path``, refusing a document nested deeper than :data:`MAX_NESTING`.

    The brackets and key dots are counted before parsing (:func:`toml_depth`: tomllib recurses
    once per level of brackets, and is quadratic in the parts of a dotted key); the parsed
    tables are measured again (dotted keys and headers nest without brackets), and a
    ``RecursionError`` is caught as the last line of defence.

    Raises
    ------
    BondcalError
        ``error``: not TOML (line and column), or nested too deeply; one line naming the file.
    """
    deep = f"{path}: nested more than {MAX_NESTING} tables or arrays deep; not a bondcal {what}."
    if toml_depth(text) > MAX_NESTING:
        raise error(deep)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}.") from None
    except RecursionError:
        raise error(deep) from None
    if nesting_depth(raw) > MAX_NESTING:
        raise error(deep)
    return raw
