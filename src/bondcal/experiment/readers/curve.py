"""One measured curve, as every reader returns it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Samples below which a curve is more likely a results table's column (one row per specimen)
#: than raw data: the reader looks past such a table above the data, the targets name it.
MIN_CURVE_SAMPLES = 10


@dataclass(eq=False)  # arrays: compare curves by identity, not elementwise
class Curve:
    """One measured force-displacement curve, in SI units.

    Attributes
    ----------
    name : str
        Specimen name (from the file's metadata, its specimen column, or the file name); unique
        within one :func:`read_curves` call.
    source : str
        The file it was read from.
    displacement_m : ndarray, shape (n,)
        Platen travel (m), positive in compression; its origin is the tester's.
    force_N : ndarray, shape (n,)
        Compressive force (N), positive in compression.
    metadata : dict
        JSON-serialisable: ``layout``, ``columns`` (names used), ``units`` (as written),
        ``sign_flipped`` (which channels were negated), ``rows`` (first and last data row of
        the file, 1-based), ``header`` (the key/value rows above the data), ``encoding``,
        ``delimiter``.
    time_s : ndarray of shape (n,), or None
        Test time (s) when the file has a time column.
    """

    name: str
    source: str
    displacement_m: np.ndarray
    force_N: np.ndarray
    metadata: dict = field(default_factory=dict)
    time_s: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.displacement_m.size)

