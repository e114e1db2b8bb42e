"""Default granule on the built-in engine and on Yade: crushing values and wall times.

Run: ``.venv/bin/python benchmarks/compare_engines.py [--set KEY=VALUE ...]``. Needs Yade
(``apt-get install -y yade python3-yade``). Prints one Markdown table (docs/engines.md quotes it).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

from bondcal.core.parameters import parse_set_option, resolve
from bondcal.dem.packing import packing_from_model
from bondcal.engines import get_engine


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    model = resolve(dict(parse_set_option(s) for s in args.set))
    t = time.perf_counter()
    packing = packing_from_model(model)
    print(f"packing: {packing.n} spheres, {time.perf_counter() - t:.1f} s "
          f"({platform.processor() or platform.machine()}, {os.cpu_count()} cores)")
    rows = []
    for name, opts in (("builtin", {"workers": 1}), ("yade", {})):
        eng = get_engine(name, **opts)
        eng.evaluate(model, [{}]) if name == "builtin" else None  # builtin: compile numba first
        t = time.perf_counter()
        r, = eng.evaluate(model, [{}])
        wall = time.perf_counter() - t
        d = r.diagnostics
        rows.append((name, d.get("engine_version", ""), r.status, r.crushing_displacement_m * 1e3,
                     r.crushing_load_N, d.get("n_bonds_formed"), d.get("n_bonds_broken"), d.get("steps"), wall))
    print("| engine | version | status | crushing displacement (mm) | crushing load (N) | bonds formed | "
          "bonds broken | steps | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        print("| {} | {} | {} | {:.3f} | {:.2f} | {} | {} | {} | {:.1f} |".format(*row))


if __name__ == "__main__":
    main()
