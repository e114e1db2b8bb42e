"""Files written through a temporary file and a rename, so that none is ever half-written."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

#: The process's umask, read once when this module is imported (reading it means setting it, which
#: another thread creating a file at that moment would see).
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def new_file_mode() -> int:
    """Permission bits of a file written through a temporary one: a new file's under the umask
    (0644 for the usual 022), as ``open(path, "w")`` makes it. A temporary file of
    :func:`tempfile.mkstemp` is 0600, which the rename kept: a report only its owner could open."""
    return 0o666 & ~_UMASK


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (unique temporary file beside it, then rename), with
    the permissions of :func:`new_file_mode`.

    The temporary file is removed on any failure; the caller turns ``OSError`` into its message.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, new_file_mode())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write_bytes`)."""
    return atomic_write_bytes(path, text.encode(encoding))
