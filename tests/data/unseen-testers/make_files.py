"""Write the SYNTHETIC curve files of this folder, in the layouts of testers bondcal's readers were
not written for (see README.md), and ``expected.json``: each curve's crushing point, taken from the
values written (first contact: the first sample at or above 0.05 N; crushing: the largest force
before the first fall below 70 % of the running peak), not from bondcal.

Run ``python tests/data/unseen-testers/make_files.py``; the output is the same on every run.
"""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
G_N = 9.80665e-3  # one gram-force in newtons
LBF_N = 4.4482216152605
CONTACT_N = 0.05


def curve(peak_mm: float, peak_N: float, approach: int = 40, step_mm: float = 0.002):
    """(travel mm, force N) of a clean curve: zeros, a power-law rise with a 3 % crack at 60 %
    of the travel, the peak, a fall to 20 %, a low tail. Noise-free, so that the crushing point
    is the samples themselves."""
    n_rise = round(peak_mm / step_mm)
    xs, fs = [], []
    for k in range(approach + n_rise + 40):
        x = k * step_mm
        j = k - approach
        if j < 0:
            f = 0.0
        elif j <= n_rise:
            f = peak_N * (j / n_rise) ** 1.4 * (0.97 if 0.6 * n_rise <= j < 0.6 * n_rise + 3 else 1.0)
        else:
            f = 0.2 * peak_N
        xs.append(round(x, 4))
        fs.append(f)
    return xs, fs


def crushing_point(xs_mm, fs_N):
    """(travel from first contact to the crushing peak in m, the peak in N) of written values."""
    c = next(k for k, f in enumerate(fs_N) if f >= CONTACT_N)
    peak = c
    for k in range(c, len(fs_N)):
        if fs_N[k] < 0.7 * fs_N[peak]:
            break
        if fs_N[k] > fs_N[peak]:
            peak = k
    return (xs_mm[peak] - xs_mm[c]) * 1e-3, fs_N[peak]


def _f(v: float, digits: int) -> str:
    return f"{v:.{digits}f}"


def main() -> None:
    expected: dict[str, dict[str, list[float]]] = {}

    def record(name, label, xs_mm, fs_N):
        d, f = crushing_point(xs_mm, fs_N)
        expected.setdefault(name, {})[label] = [d, f]

    # Stable Micro Systems Exponent (TA.XTplus): title, test names, grams, two tests side by side, tab
    a, b = curve(0.45, 58.0), curve(0.38, 41.5, approach=25)
    rows = ["Granule batch 7 (SYNTHETIC)", "", "Test 1\t\t\tTest 2\t\t", "\t".join(["Force (g)", "Distance (mm)",
                                                                                   "Time (sec)"] * 2)]
    ga, gb = [_f(f / G_N, 2) for f in a[1]], [_f(f / G_N, 2) for f in b[1]]
    for k in range(max(len(a[0]), len(b[0]))):
        left = [ga[k], _f(a[0][k], 4), _f(a[0][k] / 0.05, 3)] if k < len(a[0]) else ["", "", ""]
        right = [gb[k], _f(b[0][k], 4), _f(b[0][k] / 0.05, 3)] if k < len(b[0]) else ["", "", ""]
        rows.append("\t".join(left + right).rstrip("\t"))
    (HERE / "exponent_side_by_side_g.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
    record("exponent_side_by_side_g.txt", "Test 1", a[0], [float(v) * G_N for v in ga])
    record("exponent_side_by_side_g.txt", "Test 2", b[0], [float(v) * G_N for v in gb])

    # Exponent, one test in kg, recording from a 5 g trigger (no approach), then a summary
    c = curve(0.42, 52.0, approach=0)
    start = next(k for k, f in enumerate(c[1]) if f >= 5 * G_N)
    xs = [round(v - c[0][start], 4) for v in c[0][start:]]
    kg = [_f(f / G_N / 1e3, 5) for f in c[1][start:]]
    rows = ["Sample: granule 3 (SYNTHETIC)", "", "Force (kg)\tDistance (mm)\tTime (sec)"]
    rows += [f"{kg[k]}\t{_f(xs[k], 4)}\t{_f(xs[k] / 0.05, 3)}" for k in range(len(xs))]
    rows += ["", f"Peak Force (kg)\t{max(kg, key=float)}", "Test Speed (mm/sec)\t0.05"]
    (HERE / "exponent_trigger_kg.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
    record("exponent_trigger_kg.txt", "exponent_trigger_kg", xs, [float(v) * G_N * 1e3 for v in kg])

    # Mecmesin Emperor CSV: four columns per test (force, displacement, time, event), side by side
    a, b = curve(0.50, 63.0), curve(0.41, 47.0, approach=30)
    rows = ["Emperor Force export (SYNTHETIC)", "Test 1,,,,Test 2,,,",
            ",".join(["Force (N)", "Displacement (mm)", "Time (s)", "Event"] * 2)]
    fa, fb = [_f(f, 3) for f in a[1]], [_f(f, 3) for f in b[1]]
    for k in range(max(len(a[0]), len(b[0]))):
        left = [fa[k], _f(a[0][k], 4), _f(a[0][k] / 0.05, 3), "0"] if k < len(a[0]) else [""] * 4
        right = [fb[k], _f(b[0][k], 4), _f(b[0][k] / 0.05, 3), "0"] if k < len(b[0]) else [""] * 4
        rows.append(",".join(left + right))
    (HERE / "emperor_side_by_side.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    record("emperor_side_by_side.csv", "Test 1", a[0], [float(v) for v in fa])
    record("emperor_side_by_side.csv", "Test 2", b[0], [float(v) for v in fb])

    # MTI: a date line, numeric settings rows, "Load, Disp, ..." without units (lbf, in), a comma
    # after every row
    d = curve(0.47, 60.0)
    lb = [_f(f / LBF_N, 4) for f in d[1]]
    inch = [_f(x / 25.4, 6) for x in d[0]]
    rows = ["6/11/2018 11:47:32 AM   Width, Thick, Diam. Units Code", "1.0000, 1.0000, 1.0000, 0,",
            "199659.6719,", "Load, Disp, Stress, Time, Temp, Chans 1-20"]
    rows += [f"{lb[k]}, {inch[k]}, {lb[k]}, {_f(d[0][k] / 0.05, 4)},  0.00, -{lb[k]}," for k in range(len(lb))]
    (HERE / "mti_load_disp.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
    record("mti_load_disp.txt", "mti_load_disp", [float(v) * 25.4 for v in inch], [float(v) * LBF_N for v in lb])

    # Matest: UTF-16 (little-endian, no byte-order mark) with CRLF, tab-separated: results as
    # "key: value" lines, GRAPH, names with their units in brackets ("Deform. [mm]"), the data,
    # and a CHECKSUM line after it
    e = curve(0.44, 55.0, approach=20)
    kn = [_f(f / 1e3, 6) for f in e[1]]
    rows = ["MATEST (SYNTHETIC)", "Test: C1", "Test date: 12/03/2020", "Maximum load: 0.055 kN", "Deform.: 0.44 mm",
            "GRAPH", "Load [kN]\tDeform. [mm]\tTime [s]"]
    rows += [f"{kn[k]}\t{_f(e[0][k], 4)}\t{_f(e[0][k] / 0.05, 3)}" for k in range(len(kn))]
    rows += ["CHECKSUM\t5A3F09C1"]
    (HERE / "matest_utf16.txt").write_bytes(("\r\n".join(rows) + "\r\n").encode("utf-16-le"))
    record("matest_utf16.txt", "matest_utf16", e[0], [float(v) * 1e3 for v in kn])

    (HERE / "expected.json").write_text(json.dumps(expected, indent=1, sort_keys=True) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
