"""``bondcal warmup``: compile the built-in engine's kernels (or load them from numba's cache)."""

from __future__ import annotations

import json


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "warmup",
        help="compile the built-in DEM engine's kernels now (or load them from the numba cache)",
        description="Run the smallest compression case (5 spheres) so that every numba kernel of the "
        "built-in engine is compiled and written to numba's on-disk cache, or loaded from it. Later "
        "processes (`bondcal simulate`, `bondcal run`, Dask workers, tests) then start warm. Prints "
        "what was compiled or loaded and how long it took.",
    )
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..dem.warm import kernels_cached, warm_kernels

    cached = kernels_cached()
    report = warm_kernels()
    if args.json:
        print(json.dumps({"cached_before": cached, "seconds": report.seconds, "compiled": report.compiled,
                          "loaded": report.loaded, "cache_dir": report.cache_dir}))
    else:
        print(report.line())
    return 0
