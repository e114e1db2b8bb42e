"""LLVM settings that let the bond law compile to vector instructions.

The bond law runs as one loop over the columns of the bond table
(:func:`bondcal.dem.bond.bond_forces`). numba cannot tell LLVM that the table's rows do not
overlap, so LLVM's loop vectoriser would need a run-time overlap check per pair of rows read and
written (about 500), far beyond its default limits (8 and 128), and leaves the loop scalar.
Raising the limits lets it vectorise; the checks run once per call, not per bond. Vector
instructions do the same IEEE operations lane by lane (no fast-math), so the numbers are the
same bits as the scalar loop's: only the speed changes (``benchmarks/bench_engine.py``).

The settings are process-wide LLVM options. They only allow more loops to be vectorised with
run-time checks; they change no result of any numba code.
"""

from __future__ import annotations

#: The options, set before any kernel is compiled; part of the kernels' cache stamp
#: (:mod:`bondcal.dem`), so a cache compiled without them is rebuilt.
LLVM_OPTIONS = ("-runtime-memory-check-threshold=1024", "-vectorize-memory-check-threshold=1024")


def configure_llvm() -> None:
    """Set :data:`LLVM_OPTIONS` (idempotent). Must run before the kernels compile."""
    import llvmlite.binding as llvm

    for opt in LLVM_OPTIONS:
        llvm.set_option("bondcal", opt)
