"""The bond formulation switches and the contact lifecycle, each against its closed form.

``bond.breakage``, ``bond.apply_torques`` and ``bond.rotate_stored`` switch between bondcal's
parallel bond and EDEM's legacy bond as its API example writes it; ``bond.lifecycle = "contact"``
keeps a bond in its contact, as EDEM does. docs/engine.md describes them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_dem_physics import BOND, R0, System, steps_to_break

from bondcal.dem import kernels as K

AREA = math.pi * BOND["bond.radius"] ** 2
JPOL = 0.5 * math.pi * BOND["bond.radius"] ** 4
SN, ST = BOND["bond.normal_stiffness_per_area"], BOND["bond.shear_stiffness_per_area"]
SIGC = BOND["bond.critical_normal_stress"]


def pair(form, gap=0.02, dt=1e-7, free=(False, False)):
    pos = [[0.0, 0.0, 0.0], [(2.0 + gap) * R0, 0.0, 0.0]]
    return System(pos, [R0, R0], {**BOND, **form}, bonds=[(0, 1)], free=list(free), dt=dt)


# --- breakage expression ------------------------------------------------------------------------


@pytest.mark.parametrize("breakage, breaks", [("bondcal", False), ("edem-legacy", True)])
def test_compression_breaks_only_the_edem_legacy_bond(breakage, breaks):
    """EDEM's |-|Fn|/A + ...| counts compression: the bond fails at a closure of sigma_c / Sn."""
    s = pair({"bond.breakage": breakage}, gap=0.4)  # wide gap: no Hertz contact while closing
    d_c = SIGC / SN
    v = d_c / (2000 * s.dt)
    s.kin[K.V, 1, 0] = -v
    steps = [k for k in range(1, 2600) if s.step()]
    if breaks:
        assert steps and steps[0] * v * s.dt == pytest.approx(d_c, rel=0.02)
    else:
        assert not steps


@pytest.mark.parametrize("breakage", ["bondcal", "edem-legacy"])
def test_tension_and_bending_add_or_cancel(breakage):
    """Held at 0.6 sigma_c of tension, then bent: bondcal adds the bending stress (breaks at
    0.4 sigma_c of it), EDEM's |-|Fn|/A + 2|Mt|RB/J| lets it cancel the tension (1.6 sigma_c)."""
    s = pair({"bond.breakage": breakage})
    rb = BOND["bond.radius"]
    d = 0.6 * SIGC / SN
    v = d / (1000 * s.dt)
    s.kin[K.V, 1, 0] = v
    for _ in range(1000):
        assert not s.step()
    s.kin[K.V, 1, 0] = 0.0
    assert -K.bond_state_rows(s.bond_state, 1)[0, 0] / AREA == pytest.approx(0.6 * SIGC, rel=1e-3)
    # bending stress 2 |Mt| RB / J with |Mt| = Sn (J/2) theta: sigma_b = Sn RB theta
    target = 0.4 if breakage == "bondcal" else 1.6
    theta_c = target * SIGC / (SN * rb)
    omega = theta_c / (2000 * s.dt)
    s.kin[K.W, 1, 1], s.kin[K.W, 0, 1] = 0.5 * omega, -0.5 * omega
    k = steps_to_break(s)
    assert k * omega * s.dt == pytest.approx(theta_c, rel=0.02)


# --- torque application -------------------------------------------------------------------------


@pytest.mark.parametrize("apply", [1, 0])
def test_bond_moment_acts_on_the_spheres_only_when_applied(apply):
    """Bent by theta (opposite spins, no sliding), the bond stores Mt = Sn J/2 theta in both
    settings; it turns the spheres (torque -Mt on j, +Mt on i) only with apply_torques = 1."""
    s = pair({"bond.apply_torques": apply})
    theta = 0.2 * SIGC / (SN * BOND["bond.radius"])
    omega = theta / (1000 * s.dt)
    s.kin[K.W, 1, 2], s.kin[K.W, 0, 2] = 0.5 * omega, -0.5 * omega
    for _ in range(1000):
        s.step()
    mt = SN * 0.5 * JPOL * theta
    assert -K.bond_state_rows(s.bond_state, 1)[0, 11] == pytest.approx(mt, rel=1e-3)
    assert s.kin[K.T, 1, 2] == pytest.approx(-mt * apply, abs=1e-6 * mt)
    assert s.kin[K.T, 0, 2] == pytest.approx(mt * apply, abs=1e-6 * mt)


# --- stored vectors ---------------------------------------------------------------------------------


def _orbit(s, total_angle, n_steps):
    """Turn the bonded pair rigidly about z through its midpoint: each sphere orbits and spins
    at the same rate, so the contact points do not move relative to each other."""
    omega = total_angle / (n_steps * s.dt)
    c = 0.5 * (s.kin[K.X, 0] + s.kin[K.X, 1])
    for _ in range(n_steps):
        for i in (0, 1):
            rel = s.kin[K.X, i] - c
            s.kin[K.V, i] = np.cross([0.0, 0.0, omega], rel)
            s.kin[K.W, i] = [0.0, 0.0, omega]
        assert not s.step()


@pytest.mark.parametrize("rotate", [1, 0])
def test_stored_shear_force_turns_with_the_bond_only_when_rotated(rotate):
    """Sheared along y by delta (Ft = -St A delta on j), then turned by 60 degrees about z:
    re-projected (rotate_stored = 1) the force stays normal to the bond with its magnitude; in the
    global frame (0) it keeps its direction, so part of it now lies along the bond."""
    s = pair({"bond.rotate_stored": rotate}, dt=2e-8)
    delta = 0.3 * BOND["bond.critical_shear_stress"] / ST
    v = delta / (1000 * s.dt)
    s.kin[K.V, 1, 1] = v
    for _ in range(1000):
        assert not s.step()
    s.kin[K.V, 1, 1] = 0.0
    ft0 = K.bond_state_rows(s.bond_state, 1)[0, 3:6].copy()
    assert ft0[1] == pytest.approx(-ST * AREA * delta, rel=1e-3)
    _orbit(s, math.pi / 3, 3000)
    n = s.kin[K.X, 1] - s.kin[K.X, 0]
    n /= np.linalg.norm(n)
    ft = K.bond_state_rows(s.bond_state, 1)[0, 3:6]
    if rotate:
        assert abs(ft @ n) <= 1e-6 * np.linalg.norm(ft0)
        assert np.linalg.norm(ft) == pytest.approx(np.linalg.norm(ft0), rel=1e-3)
    else:
        np.testing.assert_allclose(ft, ft0, rtol=1e-3, atol=1e-3 * np.linalg.norm(ft0))
        assert abs(ft @ n) > 0.8 * np.linalg.norm(ft0)  # about sin 60 of it now lies along the bond


def test_global_frame_bond_keeps_the_normal_force_as_a_vector():
    """With rotate_stored = 0 the normal force is stored as a vector along the bond it was made
    on: stretched, Fn = -Sn A d along x, in columns 0-2."""
    s = pair({"bond.rotate_stored": 0})
    d = 0.5 * SIGC / SN
    v = d / (1000 * s.dt)
    s.kin[K.V, 1, 0] = v
    for _ in range(1000):
        s.step()
    np.testing.assert_allclose(K.bond_state_rows(s.bond_state, 1)[0, 0:3], [-SN * AREA * d, 0.0, 0.0], rtol=1e-3,
                               atol=1e-9 * SN * AREA * d)


# --- contact lifecycle ------------------------------------------------------------------------


def lifecycle_pair(gap, ratio=1.1, dt=1e-7):
    form = {"bond.lifecycle": "contact", "packing.contact_radius_ratio": ratio}
    pos = [[0.0, 0.0, 0.0], [(2.0 + gap) * R0, 0.0, 0.0]]
    return System(pos, [R0, R0], {**BOND, **form}, free=[False, False], dt=dt)


def _row(s):
    k = np.flatnonzero((s.nl[: s.meta[0], 0] == 0) & (s.nl[: s.meta[0], 1] == 1))
    return int(k[0]) if k.size else -1


def _status(s):
    k = _row(s)
    return float(s.hist[k, K.PAIR_STATUS]) if k >= 0 else 0.0


def _bond_fn(s):
    return float(s.hist[_row(s), K.PAIR_BOND])


def test_contact_bond_forms_with_zero_force_where_contact_spheres_overlap():
    """Approaching spheres bond as their contact spheres meet (centres 2.2 R0 apart at ratio 1.1),
    with zero force there: moving on in, the bond is a spring Sn A times the closure since."""
    s = lifecycle_pair(gap=0.3)
    assert _status(s) == 0.0 and s.meta[2] == 0
    v = 0.1 * R0 / (500 * s.dt)
    s.kin[K.V, 1, 0] = -v
    seen = []
    while s.kin[K.X, 1, 0] > 2.12 * R0:
        s.step()
        if _status(s) == 1.0:
            seen.append((s.kin[K.X, 1, 0], _bond_fn(s)))
    x, fn = np.array(seen).T
    assert x[0] == pytest.approx(2.2 * R0, abs=v * s.dt * 1.01)
    np.testing.assert_allclose(fn, SN * AREA * (2.2 * R0 - x), rtol=0.01, atol=2 * SN * AREA * v * s.dt)
    assert s.meta[2] == 1


def test_contact_bond_ends_where_contact_spheres_part():
    """A bond formed at 2.02 R0 pulled apart is a tension spring Sn A times the stretch until the
    centres reach 2.2 R0 (the contact spheres part); then bond and record are gone."""
    s = lifecycle_pair(gap=0.02)
    assert _status(s) == 1.0
    v = 0.1 * R0 / (500 * s.dt)
    s.kin[K.V, 1, 0] = v
    seen = []
    while s.kin[K.X, 1, 0] < 2.25 * R0:
        s.step()
        if _status(s) == 1.0:
            seen.append((s.kin[K.X, 1, 0], _bond_fn(s)))
    x, fn = np.array(seen).T
    np.testing.assert_allclose(fn, -SN * AREA * (x - 2.02 * R0), rtol=0.01, atol=2 * SN * AREA * v * s.dt)
    assert x[-1] == pytest.approx(2.2 * R0, abs=v * s.dt * 1.01)
    assert _status(s) == 0.0 and s.kin[K.F, 1, 0] == 0.0


def test_broken_contact_bond_stays_broken_until_the_contact_spheres_part():
    """Broken in shear while the contact spheres overlap, the bond does not re-form; once they
    part and meet again a new bond forms, with zero force."""
    s = lifecycle_pair(gap=0.02)
    s.forces(0.0)
    assert _status(s) == 1.0
    d_c = BOND["bond.critical_shear_stress"] / ST
    v = d_c / (1000 * s.dt)
    s.kin[K.V, 1, 1] = v
    k = steps_to_break(s)
    assert k * v * s.dt == pytest.approx(d_c, rel=0.02)
    s.kin[K.V, 1, 1] = 0.0
    for _ in range(200):
        s.step()
        assert _status(s) == 2.0
    s.kin[K.V, 1, 0] = 0.3 * R0 / (500 * s.dt)  # part
    for _ in range(500):
        s.step()
    assert _status(s) == 0.0
    s.kin[K.V, 1, 0] = -s.kin[K.V, 1, 0]  # and meet again
    for _ in range(500):
        s.step()
        if _status(s) == 1.0:
            break
    assert _status(s) == 1.0
    assert np.linalg.norm(s.kin[K.X, 1] - s.kin[K.X, 0]) == pytest.approx(2.2 * R0, abs=2 * abs(s.kin[K.V, 1, 0]) * s.dt)
    assert abs(_bond_fn(s)) <= SN * AREA * 2 * abs(s.kin[K.V, 1, 0]) * s.dt
    assert s.meta[2] == 2 and s.meta[3] == 1  # formed at the start, and once more
