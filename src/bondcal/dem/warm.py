"""Compile the built-in engine's numba kernels once, or load them from numba's on-disk cache.

A fresh process (a new Dask worker, the first ``bondcal simulate`` of a clone) otherwise pays
the compilation inside its first run. :func:`warm_kernels` runs the smallest compression case
that reaches every kernel entry point: a packing of 5 spheres is generated (FIRE), bonded and
crushed (``compress_point``), then compacted in its mould (the ``compacted`` formation's
kernel). Its numbers are thrown away; the kernels' results do not depend on having been warmed.
On a fresh cache with two or more cores, a second process compiles the packing kernels while
this one compiles the compression kernels on a packing written by hand; the full case then runs
on what they cached.

The cache lives beside the kernel files (``src/bondcal/dem/__pycache__`` for an editable
install) unless ``NUMBA_CACHE_DIR`` says otherwise; processes started from the same environment
(Dask workers of a ``LocalCluster``, pytest-xdist workers) share it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

#: The smallest case: 5 spheres, a fast platen, little travel; it crushes in about 750 steps.
WARM_MODEL = {
    "granule.diameter": 1.2e-3,
    "bond.radius": 0.15e-3,
    "loading.platen_speed": 0.5,
    "loading.max_travel": 0.3e-3,
}


def _entry_points() -> dict:
    """The kernels called from Python (the others are compiled into these), by name."""
    from . import kernels as K
    from . import neighbours, packing

    return {"compress_point": K.compress_point, "bonded_pairs": K.bonded_pairs,
            "pairs_within_nb": neighbours.pairs_within_nb, "packing._fire": packing._fire,
            "packing._hertz_mould_fire": packing._hertz_mould_fire}


def _cache_counts() -> tuple[int, int]:
    """(cache hits, cache misses) of the entry points so far in this process."""
    hits = misses = 0
    for disp in _entry_points().values():
        st = disp.stats
        hits += sum(st.cache_hits.values())
        misses += sum(st.cache_misses.values())
    return hits, misses


def kernels_cached() -> bool:
    """Whether every entry-point kernel has a current on-disk cache (False: the next run compiles).

    Reads numba's small index files only (their source stamp and version must match); an index
    entry for another CPU would still count as cached, so this is a strong hint, not a promise.
    """
    return all(dispatcher_cached(d) for d in _entry_points().values())


def dispatcher_cached(disp) -> bool:
    """Whether one numba dispatcher is compiled in this process or has a current on-disk cache."""
    if disp.signatures:
        return True  # already compiled or loaded in this process
    try:
        return bool(disp._cache._cache_file._load_index())  # {} when missing, stale or another numba
    except (AttributeError, OSError, EOFError, ValueError):
        return False


@dataclass(frozen=True)
class WarmReport:
    """What :func:`warm_kernels` did.

    Attributes
    ----------
    seconds : float
        Wall time of the warm-up (s).
    compiled : int
        Kernel signatures compiled (cache misses) in this process.
    loaded : int
        Kernel signatures loaded from the on-disk cache (cache hits).
    cache_dir : str
        Folder of the cache of ``compress_point``.
    """

    seconds: float
    compiled: int
    loaded: int
    cache_dir: str

    def line(self) -> str:
        """One line for a terminal or a log."""
        if self.compiled:
            what = f"compiled {self.compiled} kernel signature(s)"
            if self.loaded:
                what += f", loaded {self.loaded} from the cache"
        elif self.loaded:
            what = f"loaded {self.loaded} kernel signature(s) from the numba cache"
        else:
            what = "kernels were already loaded in this process"
        return f"DEM kernels ready in {self.seconds:.1f} s: {what} ({self.cache_dir})"


def _hand_packing():
    """Five touching spheres of the warm-up granule's size, placed by hand (no packing kernel)."""
    import numpy as np

    from .packing import Packing

    r = 0.25e-3
    pos = np.array([[0.0, 0.0, 0.0], [2 * r, 0.0, 0.0], [-2 * r, 0.0, 0.0], [0.0, 2 * r, 0.0],
                    [0.0, 0.0, 2 * r]])
    return Packing(pos - pos.mean(axis=0), np.full(5, r), source="warm-up, by hand", shape="sphere")


def warm_packing_kernels() -> None:
    """Compile (or load) the packing kernels: generation, compaction and the pair search of the
    warm-up granule. Run in a second process by :func:`warm_kernels` on a fresh cache, beside
    the compression kernels' compilation, which takes the other core."""
    from ..core.model import Model
    from .compression import granule_for
    from .neighbours import pairs_within
    from .packing import compact_packing

    granule = granule_for(Model(WARM_MODEL, "the warm-up case"))
    pairs_within(granule.positions, granule.radii, 1.0)
    compact_packing(granule.packing, 0.6, max_steps=100)


def _start_packing_warmup():
    """A child process running :func:`warm_packing_kernels`, or None on one core (or if it
    cannot start: the main process then compiles everything itself)."""
    import os
    import subprocess
    import sys

    if (os.cpu_count() or 1) < 2:
        return None
    try:
        return subprocess.Popen([sys.executable, "-c", "from bondcal.dem.warm import warm_packing_kernels as w; w()"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    except OSError:
        return None


def _join(helper) -> None:
    """Wait for the packing warm-up; a failure there is only a lost head start (the main
    process compiles what is missing), so it is not raised."""
    try:
        helper.communicate(timeout=900)
    except Exception:  # noqa: BLE001 - the head start is optional; the warm-up below checks
        helper.kill()


def warm_kernels() -> WarmReport:
    """Compile or load every kernel of the built-in engine by running :data:`WARM_MODEL`.

    Returns
    -------
    WarmReport

    Raises
    ------
    EngineError
        When the warm-up case does not run to its end (a broken install).
    """
    from ..core.errors import EngineError
    from ..core.model import Model
    from . import kernels as K
    from .compression import granule_for, run_batch
    from .neighbours import pairs_within
    from .packing import compact_packing

    h0, m0 = _cache_counts()
    t0 = time.perf_counter()
    model = Model(WARM_MODEL, "the warm-up case")
    helper = _start_packing_warmup() if not kernels_cached() else None
    if helper is not None:  # the compression kernels here, on a packing written by hand
        run_batch(model, [{}], workers=1, packing=_hand_packing())
        _join(helper)
    (res,) = run_batch(model, [{}], workers=1)
    if res.status in ("failed", "unstable"):
        raise EngineError(f"The DEM warm-up case failed: {res.message}")
    granule = granule_for(model)
    pairs_within(granule.positions, granule.radii, 1.0)  # the pair search of `bondcal packing`
    compact_packing(granule.packing, 0.6, max_steps=100)  # packing.formation = "compacted"
    seconds = time.perf_counter() - t0
    h1, m1 = _cache_counts()
    try:
        cache_dir = str(K.compress_point._cache._cache_path)
    except AttributeError:
        cache_dir = "no on-disk cache"
    return WarmReport(seconds, m1 - m0, h1 - h0, cache_dir)
