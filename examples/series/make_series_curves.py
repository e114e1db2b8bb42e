"""Make the series example: SYNTHETIC repeat compression curves of three size classes of one granule.

SYNTHETIC DATA. These files are not measurements. They stand in for uniaxial compression tests of
the paper's coated fertilizer (Du et al. 2021) in three size classes, so that a multi-series study
(``bondcal init DIR --profile series``) can be tried, and checked, against KNOWN parameters:

* ``d3.35``, ``d3.98``, ``d4.75``: granules of 3.35, 3.98 (the paper's) and 4.75 mm, the paper's
  class and the ISO 565 R40/3 sieve openings on either side of 4.00 mm. The next one up (5.6 mm,
  811 spheres) would cost four times a 3.98 mm run (282 spheres); 4.75 mm (489) costs two;
* 20 repeats per class, each a different granule: its own packing (seeds 101-120; the study's
  model averages packings 1-3, so no specimen is one of the model's own packings);
* every curve made by the built-in DEM engine on the EDEM-equivalent granule
  (``bondcal.study.template.EDEM_MODEL``) at the true set :data:`TRUE_PARAMETERS`, inside the
  paper's screening box (``PAPER_FACTORS``; the paper's own calibrated set, X1 1.006e10 and
  X2 1.021e10 N/m^3, lies outside it, where the sequential method cannot search), chosen so
  that the 3.98 mm class crushes near the paper's 58.7 N;
* then recorded as a tester would (``bondcal.experiment.curvegen.dress_engine_curve``): sampled
  every 2.5 um (0.05 mm/s at 20 Hz) with a sample on the engine's failure record, 20-40 um of
  approach, the engine's record to 0.15 mm past crushing, load-cell noise 0.05 N, written at
  0.01 N resolution and clipped at zero.

Contact threshold. With ``granule.force_scale`` 21 the engine counts travel from where its force
reaches 0.05 N x 21 = 1.05 N (docs/features.md); targets from these curves must use the same
(``bondcal target --contact-threshold 1.05``, ``[target] contact_threshold_N = 1.05``).

Held-out class: ``d4.75`` (:data:`HELD_OUT`). The check "the calibrated set predicts a held-out
size class within 5 % on each feature" calibrates on d3.35 and d3.98 and predicts d4.75, an
extrapolation in size (and the cheap way round: the calibration's runs are the small granules).

Output (``--out``, default the packaged copy ``src/bondcal/data/series-example``)::

    tests/<class>/Specimen_RawData_<k>.csv   Instron Bluehill 2.0 layout, headers marked SYNTHETIC
    truth.json                               the true set, model, seeds and each repeat's engine point

``truth.json`` also holds, per class, ``engine_mean`` (the repeats' mean features, from the
engine's own curves) and ``model_at_truth`` (the study's model, the mean of packings 1-3, at the
true set): their difference is the packing scatter that no calibration can remove. Run::

    python examples/series/make_series_curves.py      # 69 DEM runs: 9 minutes on 2 busy cores

The output is the same for the same seed (``--seed``, default 2021).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bondcal.core.crushing import detect_crushing
from bondcal.core.features import FEATURES, curve_features
from bondcal.dem.compression import run_batch
from bondcal.experiment.curvegen import dress_engine_curve
from bondcal.experiment.synthetic import write_bluehill2
from bondcal.study.template import EDEM_MODEL

#: The known bond parameters the curves are made with (SI); X3 at its model default.
TRUE_PARAMETERS = {
    "bond.normal_stiffness_per_area": 8.8e9,  # X1, N/m^3
    "bond.shear_stiffness_per_area": 1.5e10,  # X2, N/m^3
    "bond.critical_normal_stress": 5.0e5,  # X3, Pa
    "bond.critical_shear_stress": 0.95e6,  # X4, Pa
    "bond.radius": 0.19e-3,  # X5, m
}
#: Size classes: name -> granule diameter (m).
CLASSES = {"d3.35": 3.35e-3, "d3.98": 3.98e-3, "d4.75": 4.75e-3}
HELD_OUT = "d4.75"
REPEATS = 20
FIRST_SEED = 101
MODEL_SEEDS = (1, 2, 3)  # the study model's packings (packing.seed 1, packing.ensemble 3)
SPEED_MM_S = 0.05
RATE_HZ = 20.0
NOISE_N = 0.05
RESOLUTION_N = 0.01
#: Travel the engine runs past the crushing point (m), all of it recorded: three times the default,
#: so that the record holds the sustained fall after the engine's drop (which can last one record,
#: 10-60 um past the peak, the fall coming 50 um later) for the tester's detector to see; the
#: crushing point does not depend on it.
STOP_AFTER_CRUSH_M = 0.15e-3
#: The engine's contact threshold (N): 0.05 N x granule.force_scale.
CONTACT_N = 0.05 * EDEM_MODEL["granule.force_scale"]


def _features(travel_m, force_N) -> dict[str, float]:
    return curve_features(travel_m, force_N, contact_threshold_N=CONTACT_N, source="engine curve")


def _mean(rows: list[dict[str, float]]) -> dict[str, float | None]:
    """Mean of each feature over the rows (SI), NaNs left out; None where every row is NaN."""
    out: dict[str, float | None] = {}
    for f in FEATURES:
        v = np.array([r[f.name] for r in rows], float)
        out[f.name] = float(v[np.isfinite(v)].mean()) if np.isfinite(v).any() else None
    return out


def _runs(diameter_m: float, seeds) -> list:
    model = {**EDEM_MODEL, "packing.ensemble": 1, "loading.stop_travel_after_crush": STOP_AFTER_CRUSH_M, **TRUE_PARAMETERS}
    runs = run_batch(model, [{"granule.diameter": diameter_m, "packing.seed": s} for s in seeds])
    bad = [r for r in runs if not r.ok]
    if bad:
        raise SystemExit(f"engine run not ok at d = {diameter_m} m: {bad[0].message}")
    return runs


def make_class(out: Path, name: str, rng: np.random.Generator, seed: int) -> dict:
    """Run, dress and write the repeats of class ``name``; return its entry of truth.json."""
    d = CLASSES[name]
    seeds = list(range(FIRST_SEED, FIRST_SEED + REPEATS))
    folder = out / "tests" / name
    folder.mkdir(parents=True, exist_ok=True)
    repeats, feats = [], []
    for k, run in enumerate(_runs(d, seeds)):
        curve = dress_engine_curve(rng, run.travel_m, run.force_top_N, contact_N=CONTACT_N,
                                   step_m=SPEED_MM_S / RATE_HZ * 1e-3, speed_m_s=SPEED_MM_S * 1e-3,
                                   approach_m=float(rng.uniform(20e-6, 40e-6)), after_m=STOP_AFTER_CRUSH_M,
                                   noise_N=NOISE_N,
                                   resolution_N=RESOLUTION_N)
        seen = detect_crushing(curve.displacement_m, curve.force_N, contact_threshold_N=CONTACT_N)
        if seen.peak_index != curve.peak_index:  # the tester's detector must see the engine's failure
            raise SystemExit(f"{name} packing {seeds[k]}: the recorded curve's crushing point is not the "
                             f"engine's ({seen.reason or seen.peak_index}); raise STOP_AFTER_CRUSH_M")
        write_bluehill2(folder / f"Specimen_RawData_{k + 1}.csv", curve, specimen=f"Specimen {k + 1}",
                        speed_mm_s=SPEED_MM_S, header={
                            "Sample I.D.": f"Coated fertilizer granule {d * 1e3:.2f} mm - SYNTHETIC example data",
                            "Note": f"SYNTHETIC curve made by the bondcal DEM engine at known parameters "
                                    f"(make_series_curves.py, seed {seed}, packing seed {seeds[k]}); not a measurement",
                            "Specimen diameter": f"{d * 1e3:.5f} mm",
                        })
        feats.append(_features(run.travel_m, run.force_top_N))
        repeats.append({"file": f"tests/{name}/Specimen_RawData_{k + 1}.csv", "packing.seed": seeds[k],
                        "engine_crushing_displacement_m": run.crushing_displacement_m,
                        "engine_crushing_load_N": run.crushing_load_N,
                        "recorded_crushing_load_N": curve.crushing_load_N})
    model = [_features(r.travel_m, r.force_top_N) for r in _runs(d, MODEL_SEEDS)]
    return {"granule.diameter": d, "held_out": name == HELD_OUT, "repeats": repeats,
            "engine_mean": _mean(feats), "model_at_truth": _mean(model)}


def make(out: Path, seed: int = 2021) -> dict:
    """Write every class's curves and ``truth.json`` into ``out``; return the truth."""
    rng = np.random.default_rng(seed)
    truth = {
        "SYNTHETIC": "curves made by the bondcal DEM engine at these parameters; not measurements",
        "made_by": "examples/series/make_series_curves.py", "seed": seed,
        "parameters": TRUE_PARAMETERS, "model": EDEM_MODEL, "engine": "builtin",
        "contact_threshold_N": CONTACT_N, "held_out": HELD_OUT,
        "tester": {"speed_m_s": SPEED_MM_S * 1e-3, "step_m": SPEED_MM_S / RATE_HZ * 1e-3,
                   "noise_N": NOISE_N, "resolution_N": RESOLUTION_N},
        "classes": {},
    }
    for name in CLASSES:
        truth["classes"][name] = make_class(out, name, rng, seed)
    (out / "truth.json").write_text(json.dumps(truth, indent=1) + "\n", encoding="utf-8")
    return truth


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=2021)
    parser.add_argument("--out", type=Path,
                        default=Path(__file__).resolve().parents[2] / "src" / "bondcal" / "data" / "series-example")
    args = parser.parse_args()
    truth = make(args.out, args.seed)
    for name, c in truth["classes"].items():
        e, m = c["engine_mean"], c["model_at_truth"]
        print(f"{name}: engine mean {e['crushing_displacement_m'] * 1e3:.4f} mm {e['crushing_load_N']:.3f} N; "
              f"model at truth {m['crushing_displacement_m'] * 1e3:.4f} mm {m['crushing_load_N']:.3f} N")
    print(f"wrote {REPEATS * len(CLASSES)} SYNTHETIC curves and truth.json to {args.out}")


if __name__ == "__main__":
    main()
