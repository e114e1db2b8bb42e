"""Draw docs/detector-noisy-curves.png: noisy SYNTHETIC tester curves with their detected points.

Top row: the four noisy tester fixtures (tests/fixtures/noisy/, read as ``bondcal target`` reads
them); bottom row: curves from :mod:`bondcal.experiment.curvegen` with a spike and a dropout, a
seating toe (toe compensation), a record that starts at a preload, and coarse sampling. Each
panel marks the detected first contact and crushing point, the known crushing point, and what the
plain rule (first sample at 0.05 N, first sample 30 % below the running peak) finds; the inset
zooms on first contact. Run from the repository root::

    .venv/bin/python docs/detector_figure.py
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bondcal.core.crushing import detect_crushing  # noqa: E402
from bondcal.experiment import read_curves  # noqa: E402
from bondcal.experiment.curvegen import tester_curve  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NOISY = ROOT / "tests" / "fixtures" / "noisy"
OUT = ROOT / "docs" / "detector-noisy-curves.png"


def plain_rule(x, f, drop=0.3, thr=0.05):
    """The plain definition on raw samples (what bondcal did before the noise rules)."""
    c = int(np.argmax(f >= thr))
    run = np.maximum.accumulate(f[c:])
    d = int(np.argmax(f[c:] < (1 - drop) * run))
    p = c + int(np.argmax(f[c:c + max(d, 1)]))
    return x[p] - x[c], f[p]


def panels():
    """(title, travel m, force N, known displacement m, known load N, toe compensation)."""
    truth = json.loads((NOISY / "expected.json").read_text())
    titles = {"bluehill2_noisy.csv": "Bluehill 2.0 CSV",
              "bluehill_universal_noisy_kN.csv": "Bluehill Universal, kN (a spike)",
              "testxpert_noisy_de.txt": "testXpert TXT, cp1252, 0,05",
              "european_semicolon_noisy.csv": "semicolon CSV, 0,05 (a dropout)"}
    for name, title in titles.items():
        c = read_curves(NOISY / name)[0]
        t = truth[name]
        yield (title, c.displacement_m, c.force_N, t["crushing_displacement_m"],
               t["crushing_load_N"], False)
    rng = np.random.default_rng
    made = [
        ("2 spikes + 2 dropouts, 0.4 N",
         tester_curve(rng(31), 0.42e-3, 52.0, noise_N=0.4, spikes=2, dropouts=2), False),
        ("seating toe, toe compensation",
         tester_curve(rng(32), 0.48e-3, 61.0, exponent=1.0, softening=1.0, seating_toe_m=35e-6,
                      seating_load_N=2.0, cracks=2), True),
        ("record starts at a 0.5 N preload",
         tester_curve(rng(33), 0.44e-3, 57.0, approach_m=0.0, preload_N=0.5), False),
        ("coarse: 3 um a sample, 3 cracks",
         tester_curve(rng(34), 0.46e-3, 59.0, step_m=3e-6, cracks=3), False),
    ]
    for title, c, toe in made:
        known = c.toe_compensated_displacement_m if toe else c.crushing_displacement_m
        yield title, c.displacement_m, c.force_N, known, c.crushing_load_N, toe


def main() -> None:
    fig, axes = plt.subplots(2, 4, figsize=(14.0, 6.6), layout="constrained", sharey=True)
    for ax, (title, x, f, d_true, f_true, toe) in zip(axes.flat, panels()):
        cp = detect_crushing(x, f, toe_compensation=toe)
        xr = (x - cp.origin_m) * 1e3
        k1 = min(len(x), cp.drop_index + 40)
        ax.plot(xr[:k1], f[:k1], lw=0.6, color="0.5")
        ax.plot((cp.contact_m - cp.origin_m) * 1e3, 0.05, "^", color="tab:green", ms=6, zorder=4)
        ax.plot(cp.displacement_m * 1e3, cp.load_N, "o", color="tab:blue", ms=6, zorder=4)
        ax.plot(d_true * 1e3, f_true, "+", color="black", ms=12, mew=1.2, zorder=5)
        d_old, f_old = plain_rule(x, f)
        err_d, err_f = (cp.displacement_m - d_true) * 1e3, (cp.load_N / f_true - 1) * 100
        ax.set_title(title, fontsize=9)
        text = (f"detected {cp.displacement_m * 1e3:.3f} mm, {cp.load_N:.2f} N\n"
                f"known {d_true * 1e3:.3f} mm, {f_true:.2f} N "
                f"({err_d * 1e3:+.1f} um, {err_f:+.2f} %)\n"
                f"noise floor {cp.noise_floor_N:.2f} N\n"
                f"plain rule {d_old * 1e3:.3f} mm, {f_old:.2f} N")
        ax.text(0.03, 0.97, text, fontsize=7, va="top", transform=ax.transAxes)
        ins = ax.inset_axes([0.55, 0.08, 0.42, 0.36])
        zoom = (xr > -0.06) & (xr < 0.08)
        ins.plot(xr[zoom], f[zoom], lw=0.6, color="0.5")
        ins.plot((cp.contact_m - cp.origin_m) * 1e3, 0.05, "^", color="tab:green", ms=5)
        ins.axvline(0.0, ls=":", lw=0.8, color="black")
        ins.set_xlim(-0.06, 0.08)
        ins.set_ylim(0, max(1.0, float(np.percentile(f[zoom], 99)) * 1.1) if zoom.any() else 1.0)
        ins.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("displacement from the detected origin (mm)")
    for ax in axes[:, 0]:
        ax.set_ylabel("load (N)")
    axes[0, 0].plot([], [], "^", color="tab:green", label="detected first contact (at 0.05 N)")
    axes[0, 0].plot([], [], "o", color="tab:blue", label="detected crushing point")
    axes[0, 0].plot([], [], "+", color="black", label="known crushing point")
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=3,
               fontsize=8, frameon=False)
    fig.suptitle("SYNTHETIC noisy tester curves: the detector's first contact and crushing point",
                 fontsize=11)
    fig.savefig(OUT, dpi=110)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
