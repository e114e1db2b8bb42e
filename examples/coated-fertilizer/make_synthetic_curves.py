"""Make the example tester data: 20 SYNTHETIC repeat compression curves of a coated fertilizer granule.

SYNTHETIC DATA. These files are not measurements. They stand in for the paper's 20 uniaxial
compression tests of 3.98 mm coated fertilizer granules on a universal tester at 0.05 mm/s
(Du et al. 2021, "Uniaxial compression test (actual)", Fig. 3(b)), so that ``bondcal target``
and a study can be tried without a tester.

Each curve (see :mod:`bondcal.experiment.synthetic`) has an approach with tester noise, a
nonlinear rise with small serrations, the crushing peak, a sharp drop and a low residual load.
The 20 crushing points are drawn around the paper's values (SD 35 um and 4.8 N) and then
constrained so that their MEANS are exactly the paper's targets, 0.450 mm and 58.668 N; each
curve is built so that the shared detector (drop fraction 0.3, contact threshold 0.05 N) finds
exactly its drawn point. Sampling is 50 Hz at 0.05 mm/s, i.e. 1 um of travel per sample.

The files are written in the Instron Bluehill 2.0 raw-data layout (time s, extension mm,
load N), one per specimen, as ``tests/Specimen_RawData_<k>.csv``, each marked SYNTHETIC in its
header. Run from anywhere::

    python examples/coated-fertilizer/make_synthetic_curves.py

The output is the same for the same seed (``--seed``, default 2021).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bondcal.experiment.synthetic import constrained_sample, synthetic_curve, write_bluehill2

#: The paper's measured targets (mm, N) and the number of repeats.
PAPER_DISPLACEMENT_MM = 0.450
PAPER_LOAD_N = 58.668
REPEATS = 20
SPEED_MM_S = 0.05
RATE_HZ = 50.0


def make(out: Path, seed: int = 2021) -> list[Path]:
    """Write the 20 curves into ``out`` and return their paths."""
    rng = np.random.default_rng(seed)
    step_m = SPEED_MM_S / RATE_HZ * 1e-3
    disp_um = constrained_sample(rng, PAPER_DISPLACEMENT_MM * 1e3, 35.0, REPEATS, 1.0, 300.0)
    load_e4 = constrained_sample(rng, PAPER_LOAD_N, 4.8, REPEATS, 1e-4, 40.0)  # units of 0.1 mN
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(REPEATS):
        curve = synthetic_curve(rng, int(disp_um[k]) * 1e-6, int(load_e4[k]) * 1e-4, step_m=step_m,
                                speed_m_s=SPEED_MM_S * 1e-3, approach_m=rng.uniform(20e-6, 60e-6),
                                after_peak_m=rng.uniform(80e-6, 150e-6))
        path = out / f"Specimen_RawData_{k + 1}.csv"
        write_bluehill2(path, curve, specimen=f"Specimen {k + 1}", speed_mm_s=SPEED_MM_S, header={
            "Sample I.D.": "Coated fertilizer granule 3.98 mm - SYNTHETIC example data",
            "Note": f"SYNTHETIC curve made by make_synthetic_curves.py (seed {seed}); not a measurement",
            "Specimen diameter": "3.98000 mm",
        })
        paths.append(path)
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=2021)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "tests")
    args = parser.parse_args()
    paths = make(args.out, args.seed)
    print(f"wrote {len(paths)} SYNTHETIC curves to {args.out}")


if __name__ == "__main__":
    main()
