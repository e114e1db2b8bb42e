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
=====================  =========================  =========  ===============================
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from .core.errors import ConfigError

_VARS = {
    "max_steps": ("BONDCAL_MAX_STEPS", 1e8),
    "max_record_rows": ("BONDCAL_MAX_RECORD_ROWS", 2e6),
    "max_spheres": ("BONDCAL_MAX_SPHERES", 1e5),
    "max_memory": ("BONDCAL_MAX_MEMORY", float(2 * 1024**3)),
    "max_runs": ("BONDCAL_MAX_RUNS", 1e5),
    "max_hidden": ("BONDCAL_MAX_HIDDEN", 500.0),
    "max_model_bytes": ("BONDCAL_MAX_MODEL_BYTES", float(64 * 1024**2)),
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
