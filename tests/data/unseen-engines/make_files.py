"""Write the SYNTHETIC force exports of this folder, in the layouts of simulators bondcal's
force-export reader was not written for (see README.md), and ``expected.json``: for each file the
``[engine]`` options it is read with and its crushing point, computed here from the values written
(first contact: the first sample at or above 0.05 N; crushing: the largest force before the first
fall below 70 % of the running peak; the displacement: the platen travel between them), not by
bondcal.

Run ``python tests/data/unseen-engines/make_files.py``; the output is the same on every run.
"""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
CONTACT_N = 0.05
#: The platen speed (m/s) of the files without a position column: ``loading.platen_speed``'s default.
SPEED = 0.05


def curve(peak_mm: float, peak_N: float, approach: int = 30, step_mm: float = 0.004):
    """(travel mm, force N) of a clean curve: zeros, a power-law rise with a 3 % crack at 60 %
    of the travel, the peak, a fall to 20 %, a low tail."""
    n_rise = round(peak_mm / step_mm)
    xs, fs = [], []
    for k in range(approach + n_rise + 30):
        j = k - approach
        if j < 0:
            f = 0.0
        elif j <= n_rise:
            f = peak_N * (j / n_rise) ** 1.4 * (0.97 if 0.6 * n_rise <= j < 0.6 * n_rise + 3 else 1.0)
        else:
            f = 0.2 * peak_N
        xs.append(k * step_mm)
        fs.append(f)
    return xs, fs


def crushing_point(travel_m, force_N):
    """(travel from first contact to the crushing peak in m, the peak in N) of values read back."""
    c = next(k for k, f in enumerate(force_N) if f >= CONTACT_N)
    peak = c
    for k in range(c, len(force_N)):
        if force_N[k] < 0.7 * force_N[peak]:
            break
        if force_N[k] > force_N[peak]:
            peak = k
    return travel_m[peak] - travel_m[c], force_N[peak]


def num(cell: str) -> float:
    """A written cell read back (a decimal comma is a point)."""
    return float(cell.replace(",", "."))


def main() -> None:
    expected: dict[str, dict] = {}

    def record(name, options, travel_m, force_N, text, encoding="utf-8", newline="\n"):
        d, f = crushing_point(travel_m, force_N)
        expected[name] = {"engine": options, "crushing_displacement_m": d, "crushing_load_N": f}
        (HERE / name).write_bytes(text.replace("\n", newline).encode(encoding))

    edem_head = ["EDEM Results Data Export (SYNTHETIC)", "Deck: granule_compression.dem", "Query: Platen forces", ""]

    # 1. EDEM Analyst text export, comma: top and bottom platen side by side, position in mm by its label
    x, f = curve(0.46, 58.0)
    rows = [(f"{0.02 * k:.2f}", f"{5.0 - xi:.4f}", f"{-fi:.6f}", f"{fi + 0.0004:.6f}")
            for k, (xi, fi) in enumerate(zip(x, f))]
    text = "\n".join([*edem_head, "Time (s),Top Plate Position Z (mm),Top Plate Total Force Z (N),"
                      "Bottom Plate Total Force Z (N)", *(",".join(r) for r in rows)]) + "\n"
    z = [num(r[1]) * 1e-3 for r in rows]
    record("screening-001_edem_side_by_side.csv",
           {"force_column": "Top Plate Total Force Z", "position_column": "Top Plate Position Z"},
           [abs(zi - z[0]) for zi in z], [abs(num(r[2])) for r in rows], text)

    # 2. EDEM text export as a European Excel saves it: semicolons, decimal commas, quoted labels,
    # a units row, Windows line ends; the force a magnitude
    x, f = curve(0.42, 61.0)
    rows = [(f"{0.02 * k:.2f}".replace(".", ","), f"{4.0 - xi:.4f}".replace(".", ","), f"{fi:.5f}".replace(".", ","))
            for k, (xi, fi) in enumerate(zip(x, f))]
    text = "\n".join(['"Time";"Top Plate Position Z";"Top Plate Total Force Magnitude"', '"s";"mm";"N"',
                      *(";".join(r) for r in rows)]) + "\n"
    z = [num(r[1]) * 1e-3 for r in rows]
    record("screening-002_edem_units_row.csv", {"force_column": "Force Magnitude", "position_column": "Position Z"},
           [abs(zi - z[0]) for zi in z], [num(r[2]) for r in rows], text, newline="\r\n")

    # 3. Excel "Unicode Text" of a time-only export: UTF-16 with its mark, tabs, CRLF; the platen
    # still for 40 samples (settling) before it moves at SPEED: travel = time x speed
    x, f = curve(0.50, 55.0)
    dt = 0.004e-3 / SPEED  # one step of travel at the platen speed
    rows = [(f"{dt * k:.7f}", f"{-fi:.6f}") for k, fi in enumerate([0.0] * 40 + f)]
    text = "\n".join(["Time [s]\tGeometry Total Force Z [N]", *("\t".join(r) for r in rows)]) + "\n"
    t = [num(r[0]) for r in rows]
    record("screening-003_edem_utf16_time_only.txt", {"time_column": "Time", "force_column": "Total Force Z"},
           [(ti - t[0]) * SPEED for ti in t], [abs(num(r[1])) for r in rows], text, encoding="utf-16", newline="\r\n")

    # 4. an EDEM export of two time ranges appended to one file: the header again, the seam's row twice;
    # position in m
    x, f = curve(0.44, 59.0)
    rows = [(f"{0.02 * k:.2f}", f"{0.005 - xi * 1e-3:.7f}", f"{-fi:.6f}") for k, (xi, fi) in enumerate(zip(x, f))]
    head = "Time (s),Top Plate Position Z (m),Top Plate Total Force Z (N)"
    cut = 2 * len(rows) // 3
    lines = [*edem_head, head, *(",".join(r) for r in rows[:cut]), *edem_head, head,
             *(",".join(r) for r in rows[cut - 1:])]
    z = [num(r[1]) for r in rows]
    record("screening-004_edem_appended.csv", {"force_column": "Total Force Z", "position_column": "Position Z"},
           [abs(zi - z[0]) for zi in z], [abs(num(r[2])) for r in rows], "\n".join(lines) + "\n")

    # 5. Yade plot.saveDataTxt: "# " and the names sorted, joined by two tabs; the data by one tab;
    # SI (the top platen's z in m, its force in N)
    x, f = curve(0.48, 57.0)
    rows = [(repr(fi), repr(round(2e-4 * k, 6)), repr(round(0.004 - xi * 1e-3, 9))) for k, (xi, fi) in enumerate(zip(x, f))]
    text = "# F\t\tt\t\tz\n" + "".join("\t".join(r) + "\n" for r in rows)
    z = [num(r[2]) for r in rows]
    record("screening-005_yade_savedatatxt.txt", {"force_column": "F", "position_column": "z"},
           [abs(zi - z[0]) for zi in z], [num(r[0]) for r in rows], text)

    # 6. LIGGGHTS/LAMMPS fix ave/time: two comment lines, "# TimeStep" and the values' names, spaces
    x, f = curve(0.45, 60.0)
    rows = [(str(100 * k), f"{1e-5 * k:.6e}", f"{0.004 - xi * 1e-3:.9e}", f"{-fi:.9e}") for k, (xi, fi) in enumerate(zip(x, f))]
    text = ("# Time-averaged data for fix ftop\n# TimeStep v_t v_ztop f_ftop[3]\n"
            + "".join(" ".join(r) + "\n" for r in rows))
    z = [num(r[2]) for r in rows]
    record("screening-006_liggghts_fix_ave_time.txt", {"force_column": "f_ftop[3]", "position_column": "v_ztop"},
           [abs(zi - z[0]) for zi in z], [abs(num(r[3])) for r in rows], text)

    (HERE / "expected.json").write_text(json.dumps(expected, indent=1, sort_keys=True) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
