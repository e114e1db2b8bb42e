"""numba's on-disk cache of the kernels, when it cannot be written.

Every kernel is ``njit(cache=True)``: numba compiles it on its first call and saves the machine
code beside its file (or under ``NUMBA_CACHE_DIR``). numba picks the cache folder when the module
is imported, by writing an empty file there, so a disk that is full (or a quota reached, or a
folder made read-only later) fails only at the save, after the compilation: the run stopped with
numba's ``OSError`` traceback. The kernel is compiled by then, so each kernel module wraps its
dispatchers' caches (:func:`tolerate_unwritable_cache`): a save that fails is one warning line on
stderr, once a process, and the kernels run compiled in memory (the next process compiles again).
"""

from __future__ import annotations

import sys
from typing import Any

_warned = False


class TolerantCache:
    """A numba dispatcher's cache whose failing save is a warning, not an error.

    Parameters
    ----------
    cache : numba.core.caching.Cache
        The dispatcher's cache; everything but :meth:`save_overload` goes to it.
    """

    def __init__(self, cache: Any):
        self._inner = cache

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def save_overload(self, sig: Any, data: Any) -> None:
        """Save the compiled ``sig`` like numba; an ``OSError`` (a full disk, a read-only folder)
        is said once (:func:`warn_unsaved`) and the kernel stays compiled in this process."""
        try:
            self._inner.save_overload(sig, data)
        except OSError as exc:
            warn_unsaved(self._inner, exc)


def warn_unsaved(cache: Any, exc: OSError) -> None:
    """One line on stderr, once a process: numba could not save a compiled kernel."""
    global _warned
    if _warned:
        return
    _warned = True
    where = getattr(cache, "cache_path", None) or getattr(exc, "filename", None) or "its cache folder"
    print(f"bondcal: warning: numba cannot write its cache in {where} ({exc.strerror or exc}); the DEM kernels "
          f"run compiled in memory, and the next process compiles them again. Free space there, or set "
          f"NUMBA_CACHE_DIR to a writable folder, and run `bondcal warmup`.", file=sys.stderr, flush=True)


def tolerate_unwritable_cache(namespace: dict[str, Any]) -> None:
    """Wrap the cache of every numba dispatcher in ``namespace`` (a kernel module's ``globals()``)
    in a :class:`TolerantCache`; a dispatcher without an on-disk cache is left as it is."""
    from numba.core.caching import Cache

    for obj in list(namespace.values()):
        cache = getattr(obj, "_cache", None)
        if isinstance(cache, Cache):
            obj._cache = TolerantCache(cache)
