"""Size limits checked before anything large is allocated or started.

Each limit has a default and an environment variable that overrides it (a plain number; ``1e8``
and ``100000`` both work). The values are read at every check, so a variable set in the shell
applies to ``bondcal run`` and to the Dask workers it starts. docs/limits.md lists them.

=====================  =========================  =========  ===============================
limit                  variable                   default    what
=====================  =========================  =========  ===============================
``max_steps``          ``BONDCAL_MAX_STEPS``      1e8        time steps of one simulation
                                                             (upper bound: gap + granule
                                                             height + max travel)
``max_record_rows``    ``BONDCAL_MAX_RECORD_ROWS`` 2e6       recorded force samples of one
                                                             simulation (48 bytes each)
``max_spheres``        ``BONDCAL_MAX_SPHERES``    100000     fraction spheres of a packing
``max_memory``         ``BONDCAL_MAX_MEMORY``     2 GiB      arrays of one simulation
                                                             (records, snapshots, state), bytes
``max_runs``           ``BONDCAL_MAX_RUNS``       100000     runs of one design; also caps
                                                             other counts (ascent steps,
                                                             swarm particles, inverse starts)
``max_hidden``         ``BONDCAL_MAX_HIDDEN``     500        hidden neurons of a network
                                                             (Levenberg-Marquardt stores a
                                                             square matrix of the weights)
``max_model_bytes``    ``BONDCAL_MAX_MODEL_BYTES`` 64 MiB    size of a surrogate model.json
``max_config_bytes``   ``BONDCAL_MAX_CONFIG_BYTES`` 1 MiB    size of a TOML config
``max_data_bytes``     ``BONDCAL_MAX_DATA_BYTES`` 64 MiB     size of a data file (tester
                                                             curves, results, packing CSV)
``max_gp_runs``        ``BONDCAL_MAX_GP_RUNS``    5000       runs a Gaussian process is fitted
                                                             to (an n x n matrix: 200 MB);
                                                             also the sequential budget
``max_batch``          ``BONDCAL_MAX_BATCH``      256        points of one sequential batch
                                                             (each refits the GP)
``max_workers``        ``BONDCAL_MAX_WORKERS``    4096       cores or Dask workers of a run
``max_repeats``        ``BONDCAL_MAX_REPEATS``    1e6        repeats behind a measured target
=====================  =========================  =========  ===============================
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from .core.errors import BondcalError, ConfigError, InputFileError
from .core.io import parse_toml, read_regular_file, read_text_file

_VARS = {
    "max_steps": ("BONDCAL_MAX_STEPS", 1e8),
    "max_record_rows": ("BONDCAL_MAX_RECORD_ROWS", 2e6),
    "max_spheres": ("BONDCAL_MAX_SPHERES", 1e5),
    "max_memory": ("BONDCAL_MAX_MEMORY", float(2 * 1024**3)),
    "max_runs": ("BONDCAL_MAX_RUNS", 1e5),
    "max_hidden": ("BONDCAL_MAX_HIDDEN", 500.0),
    "max_model_bytes": ("BONDCAL_MAX_MODEL_BYTES", float(64 * 1024**2)),
    "max_config_bytes": ("BONDCAL_MAX_CONFIG_BYTES", float(1024**2)),
    "max_data_bytes": ("BONDCAL_MAX_DATA_BYTES", float(64 * 1024**2)),
    "max_gp_runs": ("BONDCAL_MAX_GP_RUNS", 5000.0),
    "max_batch": ("BONDCAL_MAX_BATCH", 256.0),
    "max_workers": ("BONDCAL_MAX_WORKERS", 4096.0),
    "max_repeats": ("BONDCAL_MAX_REPEATS", 1e6),
}


@dataclass(frozen=True)
class Limits:
    """The limits in force (see the module docstring for units and defaults)."""

    max_steps: float
    max_record_rows: float
    max_spheres: float
    max_memory: float
    max_runs: float
    max_hidden: float
    max_model_bytes: float
    max_config_bytes: float
    max_data_bytes: float
    max_gp_runs: float
    max_batch: float
    max_workers: float
    max_repeats: float

    @staticmethod
    def variable(name: str) -> str:
        """The environment variable of limit ``name``."""
        return _VARS[name][0]


def limits() -> Limits:
    """The limits: defaults overridden by the environment.

    Raises
    ------
    ConfigError
        A variable that is not a positive number.
    """
    values = {}
    for name, (var, default) in _VARS.items():
        text = os.environ.get(var)
        if text is None or not text.strip():
            values[name] = default
            continue
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"The environment variable {var} must be a positive number. Got {text!r} instead.")
        values[name] = v
    return Limits(**values)


def check_count(n: float, what: str, owner: str, limit: str = "max_runs", advice: str = "") -> None:
    """Raise :class:`ConfigError` when ``n`` exceeds the limit ``limit``.

    Parameters
    ----------
    n : float
        The count (may be huge or inf; it is never allocated).
    what : str
        What is counted, with the key that sets it: ``"runs of the full factorial (100^4)"``.
    owner : str
        Where the value comes from (a file, a command).
    """
    lim = getattr(limits(), limit)
    if not n <= lim:
        raise ConfigError(f"{owner}: {count_text(n)} {what}, above the limit of {count_text(lim)} "
                          f"({Limits.variable(limit)}){'; ' + advice if advice else ''}.")


def count_text(n: float) -> str:
    """``100000`` for a moderate whole count, ``1e+08`` for a large or fractional one."""
    if math.isfinite(n) and n < 1e7 and float(n).is_integer():
        return str(int(n))
    return f"{n:.3g}"


def read_input(path, what: str, limit: str = "max_data_bytes", *, error: type[BondcalError] = InputFileError) -> bytes:
    """The bytes of a file a user gives, at most the size limit ``limit`` (bytes).

    :func:`bondcal.core.io.read_regular_file` with the limit in force: a regular file only (a
    named pipe, a device or a folder is one line, and never read), its size checked before
    reading. A missing file raises :class:`FileNotFoundError` (the caller says what to do).
    """
    return read_regular_file(path, getattr(limits(), limit), what, limit=Limits.variable(limit), error=error)


def read_input_text(path, what: str, limit: str = "max_data_bytes", *, encoding: str = "utf-8",
                    error: type[BondcalError] = InputFileError) -> str:
    """:func:`read_input` decoded (one line naming the offset of a byte that is not ``encoding``)."""
    return read_text_file(path, getattr(limits(), limit), what, encoding=encoding, limit=Limits.variable(limit),
                          error=error)


def read_toml(path, what: str, *, error: type[BondcalError] = ConfigError) -> dict:
    """A TOML config (at most ``max_config_bytes``, UTF-8, nested at most
    :data:`bondcal.core.io.MAX_NESTING` deep), parsed. A missing file raises FileNotFoundError.

    A leading UTF-8 byte order mark (Windows Notepad writes one) is dropped: tomllib refuses it
    as "Invalid statement (at line 1, column 1)", which does not say what is wrong.
    """
    text = read_input_text(path, what, "max_config_bytes", error=error).removeprefix("\ufeff")
    return parse_toml(text, path, what, error=error)
