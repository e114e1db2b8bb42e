"""How likely is a run near the truth to be within 1 %? The targets of bench_calibration.py, probed.

``bench_calibration.py --methods fast`` reaches 1 % in about 13 runs on most engine-made targets
and in 30-40 on about one in fifteen. This benchmark asks whether those slow targets are slow
because of the planner or because of the target's own neighbourhood. It draws the same targets
(``draw_targets``, the same seed), and for each it simulates ``--points`` points at each coded
distance ``r`` from the truth (random directions inside the box, ``default_rng([seed, i, 5])``),
on the profiles' EDEM-equivalent granule with its 3-packing ensemble, and prints:

* the fraction of those points within 1 % (eq. 7, equal weights) of the target: the chance that
  a run placed that close to the truth ends the calibration;
* the median eq. 7 error of those points.

A planner that knew the truth to within r would still need about 1 / fraction runs there.

Usage::

    python benchmarks/bench_target_roughness.py [--seed 0] [--targets 10] [--radii 0.01,0.02,0.05] [--points 10]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_calibration as bc  # noqa: E402
from bench_holdout_floor import sphere_points  # noqa: E402

from bondcal.inference.loggp import Box  # noqa: E402
from bondcal.study.template import EDEM_MODEL  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--targets", type=int, default=10)
    ap.add_argument("--radii", default="0.01,0.02,0.05")
    ap.add_argument("--points", type=int, default=10)
    ap.add_argument("--tolerance", type=float, default=0.01, help="eq. 7, fraction")
    a = ap.parse_args(argv)
    radii = [float(r) for r in a.radii.split(",") if r.strip()]
    engine = bc.Engine("builtin", EDEM_MODEL)
    box = Box(bc.BOX)
    t0 = time.perf_counter()
    targets = bc.draw_targets(engine, a.targets, a.seed)
    print(f"built-in engine, EDEM-equivalent granule; {a.targets} targets of bench_calibration.py (seed {a.seed}); "
          f"{a.points} points at each coded distance {radii} from the truth; within {100 * a.tolerance:g} %")
    print()
    print("| target | " + " | ".join(f"r = {r:g}: within, median error" for r in radii) + " |")
    print("|---|" + "---|" * len(radii))
    for i, (truth, y) in enumerate(targets):
        t = np.array([y[k] for k in bc.RESP])
        u0 = box.encode(np.array([[truth[k] for k in box.keys]]))[0]
        rng = np.random.default_rng([a.seed, i, 5])
        cells = []
        for r in radii:
            U = sphere_points(rng, u0, r, a.points)
            out = engine.evaluate(box.points(box.decode(U)))
            err = np.array([np.inf if res is None else float(np.abs(np.array([res[k] for k in bc.RESP]) - t) / t @ bc.W)
                            for res, _ in out])
            cells.append(f"{int((err < a.tolerance).sum())}/{len(U)}, {100 * np.median(err):.2f} %")
        print(f"| {i + 1} | " + " | ".join(cells) + " |", flush=True)
    print(f"\n{engine.simulated} runs, {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
