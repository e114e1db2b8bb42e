"""The built-in DEM engine: packing, neighbour search, bonds, contacts, integration, the
compression test (:mod:`bondcal.dem.kernels` lists the kernel modules).

numba caches each compiled function beside the file that defines it and checks only that file
when it loads the cache, not the files of the functions it calls or the constants it reads
(:mod:`bondcal.dem.materials`' parameter indices). So that an edited or upgraded kernel file
never leaves a stale compiled caller behind, importing this package clears the cached kernels
whenever the kernel files differ from the ones they were compiled from (a hash kept in
``__pycache__``, with the LLVM options of :mod:`bondcal.dem.vectorise`). Where ``__pycache__``
cannot be written, numba uses its own cache folder and this check is skipped.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from .cache import ensure_cache_folder
from .vectorise import LLVM_OPTIONS, configure_llvm

_KERNEL_FILES = ("vectorise.py", "state.py", "neighbours.py", "bond.py", "contact.py", "integration.py", "driver.py",
                 "materials.py", "packing.py")


def _clear_stale_kernel_cache() -> None:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    try:
        for name in _KERNEL_FILES:
            digest.update((here / name).read_bytes())
        digest.update(" ".join(LLVM_OPTIONS).encode())
    except OSError:
        return
    stamp = here / "__pycache__" / "bondcal-kernels.stamp"
    try:
        if stamp.read_text() == digest.hexdigest():
            return
    except OSError:
        pass
    try:
        stamp.parent.mkdir(exist_ok=True)
        for cached in stamp.parent.glob("*.nb[ic]"):
            cached.unlink(missing_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:
        pass


configure_llvm()
_clear_stale_kernel_cache()
ensure_cache_folder()  # before the kernel modules define their cache=True functions

_announced = False


def announce_compilation(*dispatchers) -> None:
    """Say once, on stderr, that the kernels are being compiled, when numba has not cached them.

    The first run on a fresh clone compiles for about 45 s; without a word it looks like a hang.
    One line per process, never on stdout (``--json``), and not in a worker process (a Dask
    worker, which finds the cache the main process wrote).
    """
    global _announced
    import multiprocessing
    import sys

    if _announced or multiprocessing.parent_process() is not None:
        return
    from .warm import dispatcher_cached

    if all(dispatcher_cached(d) for d in dispatchers):
        return
    _announced = True
    print("bondcal: compiling the DEM kernels (first run only, about a minute)...", file=sys.stderr, flush=True)
