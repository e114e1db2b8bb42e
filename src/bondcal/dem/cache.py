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


def _probe(x):
    """A function of this folder, for :func:`ensure_cache_folder` to ask numba where it would cache it."""
    return x


def ensure_cache_folder() -> str:
    """Give numba a cache folder for this process when it has none it can write.

    numba looks for one when a ``cache=True`` function is defined, at the kernel modules' import:
    ``NUMBA_CACHE_DIR``, ``__pycache__`` beside the kernel files, then the user's cache folder.
    When none can be written (a read-only install, a read-only home, ``NUMBA_CACHE_DIR`` on a
    read-only place) the import was numba's ``RuntimeError: cannot cache function ...: no locator
    available`` traceback. Then a temporary folder (removed at exit) takes its place, said in one
    warning line: the kernels are compiled for this process only.

    Returns
    -------
    str
        The temporary folder, or "" when numba has a folder of its own.
    """
    import atexit
    import shutil
    import tempfile

    from numba import njit
    from numba.core import config

    try:
        njit(cache=True)(_probe)
        return ""
    except RuntimeError as exc:
        if "no locator available" not in str(exc):
            raise
    folder = tempfile.mkdtemp(prefix="bondcal-numba.")
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    config.CACHE_DIR = folder
    print("bondcal: warning: numba has no cache folder it can write (NUMBA_CACHE_DIR, the __pycache__ beside the "
          "kernels, the user's cache folder); the DEM kernels are compiled for this process only. Set "
          "NUMBA_CACHE_DIR to a writable folder and run `bondcal warmup`.", file=sys.stderr, flush=True)
    return folder
