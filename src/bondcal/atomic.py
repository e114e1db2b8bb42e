"""Files written through a temporary file and a rename, so that none is ever half-written."""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO


def new_file_mode() -> int:
    """Permission bits of a new file under the umask (0644 for the usual 022), as ``open(path,
    "w")`` makes it. A temporary file of :func:`tempfile.mkstemp` is 0600, which the rename kept:
    a report only its owner could open."""
    return 0o666 & ~_umask()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (unique temporary file beside it, then rename).

    The file gets the permissions a plain ``open(path, "w")`` leaves: an existing file's own, else
    ``0o666`` less the umask (the temporary file is created ``0o600``, which made a model or table
    unreadable to the rest of a lab). The temporary file is removed on any failure; the caller
    turns ``OSError`` into its message.
    """
    with atomic_open(path) as fh:
        fh.write(data)
    return Path(path)


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb", **kwargs) -> Iterator[IO]:
    """A file object on a temporary file beside ``path``, renamed onto ``path`` when the block
    ends without an error and removed when it raises (see :func:`atomic_write_bytes`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    perms = _mode_of(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, perms)
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _mode_of(path: Path) -> int:
    """The permission bits ``open(path, "w")`` would leave on ``path``."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return new_file_mode()


def _umask() -> int:
    """The process's umask, read without changing it where Linux tells it (``os.umask`` sets it,
    for a moment, for every thread)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    umask = os.umask(0o022)
    os.umask(umask)
    return umask


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write_bytes`)."""
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_write_csv(path: str | os.PathLike, frame, **to_csv) -> Path:
    """Write a DataFrame as CSV to ``path`` atomically: a write error (a full disk, a file size
    limit) leaves no partial table and the old file as it was. ``to_csv``: pandas' options. The
    table is streamed to the temporary file, never held as one string."""
    with atomic_open(path, "w", encoding="utf-8", newline="") as fh:
        frame.to_csv(fh, **to_csv)
    return Path(path)
