"""The sub-commands of ``bondcal`` (one module each) and what they share."""

from __future__ import annotations

import os
from pathlib import Path

from ..core.errors import ConfigError


def check_out_path(path: str | os.PathLike, flag: str, *, folder: bool = False, parents: bool = False,
                   inputs: tuple = ()) -> Path:
    """Check, before any work, that an output path given on the command line can be written.

    Parameters
    ----------
    path : path
        The file (or, with ``folder``, the folder) to write.
    flag : str
        The option that named it (``--out``), for the message.
    folder : bool
        ``path`` is a folder the command creates (with its parents) when it is missing.
    parents : bool
        The command creates the missing folders above the file.
    inputs : tuple of paths
        The files the command reads: the output may not be one of them (it would overwrite it).

    Raises
    ------
    ConfigError
        One line: the folder does not exist, a part of the path is a file, the path is a folder
        where a file is expected, the folder is not writable, the path is an input file, or it is
        a study's own file (its config, store, log, or under its ``stages/`` or ``curves/``).
    """
    p = Path(path)
    if not str(path).strip():
        raise ConfigError(f"{flag} needs a path. Got {str(path)!r} instead.")
    _refuse_inputs(p, flag, inputs)
    _refuse_study_file(p, flag)
    if folder:
        if p.exists() and not p.is_dir():
            raise ConfigError(f"{flag} {p}: exists and is not a folder.")
        probe = p
        while not probe.exists():
            if probe.parent == probe:
                break
            probe = probe.parent
        if probe.exists() and not probe.is_dir():
            raise ConfigError(f"{flag} {p}: {probe} is a file, not a folder.")
        if not os.access(probe if probe.exists() else Path.cwd(), os.W_OK | os.X_OK):
            raise ConfigError(f"{flag} {p}: the folder {probe} is not writable.")
        return p
    if p.is_dir():
        raise ConfigError(f"{flag} {p}: is a folder; give a file name.")
    _refuse_special_file(p, flag)
    if parents and not p.parent.exists():
        check_out_path(p.parent, flag, folder=True)
        return p
    parent = p.parent
    if not parent.exists():
        raise ConfigError(f"{flag} {p}: the folder {parent} does not exist; create it first.")
    if not parent.is_dir():
        raise ConfigError(f"{flag} {p}: {parent} is a file, not a folder.")
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ConfigError(f"{flag} {p}: not writable (permission denied).")
    return p


def _refuse_inputs(p: Path, flag: str, inputs) -> None:
    """An output that is one of the command's input files would overwrite it (a lost model or table)."""
    for src in inputs:
        try:
            same = os.path.samefile(p, src)
        except (OSError, ValueError):
            same = False
        if same:
            raise ConfigError(f"{flag} {p}: is the input file {src}; writing it would overwrite the input. "
                              f"Give another name.")


def _refuse_special_file(p: Path, flag: str) -> None:
    """An output that exists as a named pipe, a device or a socket: writing a FIFO hung until a
    reader came, and an output written through a temporary file and a rename replaced the pipe
    (as root, ``--out /dev/null`` would replace the device)."""
    import stat

    from ..core.io import file_kind

    try:
        mode = os.stat(p).st_mode
    except (OSError, ValueError):
        return
    if not stat.S_ISREG(mode):
        raise ConfigError(f"{flag} {p}: is {file_kind(mode)}, not a regular file; bondcal writes its outputs as "
                          f"regular files. Give a file name.")


#: The files and folders of a study folder that only bondcal writes (docs/layout.md).
STUDY_OWN = ("study.toml", "store.sqlite", "store.sqlite-wal", "store.sqlite-shm", "store.lock", "log.jsonl",
             "stages", "curves")


def _refuse_study_file(p: Path, flag: str) -> None:
    """An output inside a study folder's own files (its store, config, log, stages/ or curves/)
    would replace a stored result; the study folder itself and its other folders are fine."""
    full = Path(os.path.abspath(p))
    for study in full.parents:
        if (study / "study.toml").is_file() or (study / "store.sqlite").is_file():
            top = full.relative_to(study).parts[0]
            if top in STUDY_OWN:
                raise ConfigError(f"{flag} {p}: is inside the study {study}'s own files ({top}); writing it "
                                  f"would replace a stored result. Write elsewhere (e.g. {study / 'export'}).")


def write_error(path: str | os.PathLike, exc: OSError, what: str = "the output"):
    """The one-line :class:`ConfigError` for an OSError while writing ``path``."""
    return ConfigError(f"{path}: cannot write {what} ({exc.strerror or exc}).")


def seed(text: str) -> int:
    """argparse type of ``--seed``: a whole number >= 0 (numpy's generators refuse negative seeds)."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text!r}")
    return value


def nonempty(text: str) -> str:
    """argparse type of a name option (``--executor``): not empty or blank (``""`` was read as not
    given, so the config's value was used without a word)."""
    import argparse

    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty; leave the option out for the config's value")
    return text


def out_path(text: str) -> str:
    """argparse type of an output option (``--out``, ``--csv``, ``--plot``...): not empty or blank
    (``--csv ''``, an unset shell variable, was read as not given: no file written, or the default
    folder written, without a word; docs/limits.md)."""
    import argparse

    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty; give a path, or leave the option out to write no file")
    return text
