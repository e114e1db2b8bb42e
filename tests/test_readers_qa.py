"""Tester exports a lab hands in, as a hostile user would: units, plausibility, tare, separators.

Every expected value is derived from the SYNTHETIC curve the test writes, not from the reader.
"""

from __future__ import annotations

import numpy as np
import pytest

from bondcal.experiment import curvegen, read_curves


@pytest.fixture(scope="module")
def curve():
    return curvegen.tester_curve(np.random.default_rng(7))


def _write(path, header, xs, fs, sep=",", fmt="{:.6f}", decimal="."):
    lines = [header]
    for a, b in zip(xs, fs):
        lines.append(sep.join(fmt.format(v).replace(".", decimal) for v in (a, b)))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# --- units -------------------------------------------------------------------------------------

@pytest.mark.parametrize("header, sep, force_scale", [
    ("Weg (mm);Kraft (daN)", ";", 10.0),           # Zwick / European, decanewton
    ("Standard travel [mm]\tStandard force [daN]", "\t", 10.0),
    ("Extension (mm),Load (cN)", ",", 1e-2),       # fibre testers, centinewton
    ("Extension (mm),Load (kp)", ",", 9.80665),    # kilopond, the old German kgf
])
def test_common_tester_force_units_are_read(tmp_path, curve, header, sep, force_scale):
    p = _write(tmp_path / "u.csv", header, curve.displacement_m * 1e3, curve.force_N / force_scale, sep=sep,
               fmt="{:.8f}")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.force_N, curve.force_N, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("unit", ["µm", "μm", "um", "microns"])  # micro sign U+00B5 and Greek mu U+03BC
def test_micrometre_spellings_in_names_and_units_rows(tmp_path, curve, unit):
    x_um = curve.displacement_m * 1e6
    (c,) = read_curves(_write(tmp_path / "a.csv", f"Deformation ({unit}),Force (N)", x_um, curve.force_N))
    np.testing.assert_allclose(c.displacement_m, curve.displacement_m, atol=1e-11)
    p = _write(tmp_path / "b.txt", f"Deformation\tForce\n{unit}\tN", x_um, curve.force_N, sep="\t")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.displacement_m, curve.displacement_m, atol=1e-11)


def test_a_daN_units_row_and_an_inch_column(tmp_path, curve):
    p = _write(tmp_path / "in.txt", "Position\tLoad\nin\tdaN", curve.displacement_m / 0.0254,
               curve.force_N / 10, sep="\t", fmt="{:.9f}")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.displacement_m, curve.displacement_m, atol=1e-10)
    np.testing.assert_allclose(c.force_N, curve.force_N, atol=1e-7)
