"""The built-in engine: :mod:`bondcal.dem`, batched over design points.

All points of one ``evaluate`` call that share a packing run as ONE batch over ``workers`` cores
(one compiled, GIL-free call a point, on threads); each point's numbers are the same
whether it runs alone or in a batch, and for any worker count.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..core.model import Model, as_model
from ..core.results import RunResult
from ..dem import compression
from .base import all_keys_but


class BuiltinEngine:
    """Engine running :func:`bondcal.dem.compression.run_batch`.

    Parameters
    ----------
    workers : int, optional
        Cores to use (default: all numba sees).
    progress : bool
        Show progress on a terminal for batches longer than 2 s.
    """

    name = "builtin"
    version = compression.ENGINE_VERSION
    OPTIONS: tuple[str, ...] = ()
    simulates = True
    #: Every model key but the platens' density: its platens are walls moved at a set speed.
    MODEL_KEYS = all_keys_but("platen.density")

    def __init__(self, *, workers: int | None = None, progress: bool = False) -> None:
        self.workers = workers
        self.progress = progress
        self._packed: tuple[Model, compression.Granule] | None = None  # the last base model's packing

    def _granule(self, full: Model) -> compression.Granule:
        """The packing and bonds of a validated base model; looked up once per Model object (the
        study's model is one object for its settings key and every chunk)."""
        if self._packed is None or self._packed[0] is not full:
            self._packed = (full, compression.granule_for(full))
        return self._packed[1]

    def evaluate(self, model: Mapping[str, Any], points: list[dict[str, Any]]) -> list[RunResult]:
        """Simulate each point (``model`` overridden by the point); one result per point, in order.

        ``model`` is validated here unless it is a :class:`~bondcal.core.model.Model` already
        (then it is trusted as it is, and passed on).

        Raises
        ------
        BondcalError
            When the base model itself is invalid (a point's own bad value gives a ``failed``
            result instead).
        """
        full = as_model(model, "the base model")
        if not any(k in compression.STRUCTURE_KEYS for p in points for k in p):
            self._granule(full)  # a bad packing concerns every point: raise here
        return compression.run_batch(full, list(points), workers=self.workers, progress=self.progress)

    def warmup(self) -> str:
        """Compile the kernels or load them from numba's cache (:func:`bondcal.dem.warm.warm_kernels`)."""
        from ..dem.warm import warm_kernels

        return warm_kernels().line()

    def settings_key(self, model: Mapping[str, Any]) -> dict[str, Any]:
        """Engine name and version, and the packing's hash and bond count (they set the numbers)."""
        granule = self._granule(as_model(model, "the base model"))
        return {
            "engine": self.name,
            "version": self.version,
            "packing_hash": granule.packing.sha256,
            "n_particles": int(granule.packing.n),
            "n_bonds": int(granule.bonds.shape[0]),
        }
