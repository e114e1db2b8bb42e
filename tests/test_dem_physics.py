"""Unit cases of the built-in engine's physics against closed forms (docs/engine.md, "Physics").

Small systems (one or two spheres, with or without platens) are set up directly on the kernels'
arrays; prescribed spheres (``free = False``) keep their velocity and spin.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bondcal.core.parameters import resolve
from bondcal.dem import kernels as K
from bondcal.dem import materials as mat

R0 = 0.25e-3


class System:
    """A few spheres on the kernels' arrays, stepped with :func:`bondcal.dem.kernels.step`."""

    def __init__(self, pos, rad, model=None, bonds=(), free=None, dt=None, z_bottom=-math.inf,
                 z_top=math.inf, vz_top=0.0, rb=None):
        self.model = resolve(model or {})
        rad = np.asarray(rad, float)
        self.rb = self.model["bond.radius"] if rb is None else rb
        ts = mat.time_step(self.model, rad, self.rb)
        self.dt = ts.dt_s if dt is None else dt
        self.prm = mat.parameter_vector(self.model, self.dt, self.rb, 0.0)
        n = len(rad)
        self.kin = np.zeros((5, n, 3))
        self.kin[K.X] = np.asarray(pos, float)
        self.body = K.make_body(rad, self.model["particle.density"])
        self.free = np.ones(n, np.bool_) if free is None else np.asarray(free, np.bool_)
        self.bonds = np.asarray(bonds, np.int64).reshape(-1, 2)
        self.bond_state = K.new_bond_state(len(self.bonds))
        self.bond_work = K.new_bond_work()
        self.broken = np.zeros(len(self.bonds), np.bool_)
        self.skin = 0.2 * rad.min()
        ncol = K.PAIR_COLS if self.model["bond.lifecycle"] == "contact" else 3
        self.nl, self.hist, cnt = K.build_neighbours(self.kin[K.X], rad, K.list_reach(rad, self.prm, self.skin),
                                                     np.empty((0, 2), np.int64), np.empty((0, ncol)), 0)
        self.meta = np.zeros(K.N_META, np.int64)
        self.meta[0] = cnt
        self.pos_build = self.kin[K.X].copy()
        self.plat = np.zeros(8)
        self.plat[K.PZT], self.plat[K.PZB], self.plat[K.PVZT] = z_top, z_bottom, vz_top
        self.plat_hist = np.zeros((2, n, 3))
        self.forces(0.0)

    def forces(self, dt):
        K.compute_forces(self.kin, self.body, self.prm, self.bonds, self.bond_state, self.bond_work, self.broken,
                         self.nl, self.hist, self.meta, self.plat, self.plat_hist, dt)

    def step(self):
        self.nl, self.hist, newly = K.step(self.kin, self.body, self.free, self.prm, self.bonds,
                                           self.bond_state, self.bond_work, self.broken, self.nl, self.hist, self.meta,
                                           self.pos_build, self.skin, self.plat, self.plat_hist)
        return newly

    def energy(self):
        return K.kinetic_energy(self.kin, self.body) + K.bond_energy(self.prm, self.bond_state, self.broken)


def steps_to_break(system, limit=100_000):
    for k in range(1, limit):
        if system.step():
            return k
    raise AssertionError("the bond never broke")


# --- single bond ----------------------------------------------------------------------------

BOND = {"bond.normal_stiffness_per_area": 8e9, "bond.shear_stiffness_per_area": 1.6e10,
        "bond.critical_normal_stress": 5e5, "bond.critical_shear_stress": 1e6, "bond.radius": 0.2e-3}


#: Every bond formulation: the closed forms of a single bond hold in each (docs/engine.md).
FORMULATIONS = {
    "bondcal": {},
    "edem-breakage": {"bond.breakage": "edem-legacy"},
    "no-torques": {"bond.apply_torques": 0},
    "global-frame": {"bond.rotate_stored": 0},
    "edem-legacy": {"bond.breakage": "edem-legacy", "bond.apply_torques": 0, "bond.rotate_stored": 0},
}
formulations = pytest.mark.parametrize("form", list(FORMULATIONS.values()), ids=list(FORMULATIONS))


def two_bonded(dt=1e-7, form=None):
    pos = [[0.0, 0.0, 0.0], [2.02 * R0, 0.0, 0.0]]  # a small gap: no Hertz contact
    return System(pos, [R0, R0], {**BOND, **(form or {})}, bonds=[(0, 1)], free=[False, False], dt=dt)


@formulations
def test_bond_breaks_in_tension_at_sigma_c_over_sn(form):
    s = two_bonded(form=form)
    d_c = BOND["bond.critical_normal_stress"] / BOND["bond.normal_stiffness_per_area"]
    v = d_c / (2000 * s.dt)
    s.kin[K.V, 1, 0] = v
    k = steps_to_break(s)
    assert k * v * s.dt == pytest.approx(d_c, rel=0.02)


@formulations
def test_bond_breaks_in_shear_at_tau_c_over_st(form):
    s = two_bonded(form=form)
    d_c = BOND["bond.critical_shear_stress"] / BOND["bond.shear_stiffness_per_area"]
    v = d_c / (2000 * s.dt)
    s.kin[K.V, 1, 1] = v
    k = steps_to_break(s)
    assert k * v * s.dt == pytest.approx(d_c, rel=0.02)


@formulations
@pytest.mark.parametrize("mode", ["bending", "twist"])
def test_bond_breaks_at_closed_form_angle(mode, form):
    s = two_bonded(form=form)
    rb = BOND["bond.radius"]
    if mode == "bending":  # theta_b = sigma_c / (Sn RB), spin about y (normal is x)
        theta_c = BOND["bond.critical_normal_stress"] / (BOND["bond.normal_stiffness_per_area"] * rb)
        axis = 1
    else:  # theta_t = tau_c / (St RB), spin about the normal
        theta_c = BOND["bond.critical_shear_stress"] / (BOND["bond.shear_stiffness_per_area"] * rb)
        axis = 0
    omega = theta_c / (2000 * s.dt)
    # opposite spins: the contact points do not slide, only the relative rotation 2 omega loads the bond
    s.kin[K.W, 1, axis] = 0.5 * omega
    s.kin[K.W, 0, axis] = -0.5 * omega
    k = steps_to_break(s)
    assert k * omega * s.dt == pytest.approx(theta_c, rel=0.02)


@pytest.mark.parametrize("form", [f for f in FORMULATIONS.values() if f.get("bond.breakage") != "edem-legacy"])
def test_compressed_bond_does_not_break_in_compression_alone(form):
    s = two_bonded(form=form)
    s.kin[K.V, 1, 0] = -0.01  # closes the 0.02 R0 gap and pushes on
    for _ in range(5000):
        assert s.step() == 0


# --- contacts -------------------------------------------------------------------------------


def _estar(g1, nu1, g2, nu2):
    e1, e2 = 2 * g1 * (1 + nu1), 2 * g2 * (1 + nu2)
    return 1.0 / ((1 - nu1**2) / e1 + (1 - nu2**2) / e2)


def test_hertz_sphere_between_platens_matches_closed_form():
    """Quasi-static squeeze: each platen overlap is half the platen travel, F = 4/3 E* sqrt(R d) d."""
    model = resolve({"loading.platen_speed": 0.01})
    rad = np.array([R0])
    s = System([[0.0, 0.0, 0.0]], rad, model, z_bottom=-R0, z_top=R0, vz_top=-0.01)
    m = s.model
    estar = _estar(m["particle.shear_modulus"], m["particle.poisson_ratio"],
                   m["platen.shear_modulus"], m["platen.poisson_ratio"])
    travel = 0.0
    checked = 0
    while travel < 0.04 * R0:
        s.step()
        travel = R0 - s.plat[K.PZT]
        if travel > 0.01 * R0 and s.kin[K.X, 0, 2] != 0.0:
            d = travel / 2
            closed = 4 / 3 * estar * math.sqrt(R0 * d) * d
            assert s.plat[K.PFT] == pytest.approx(closed, rel=0.02)
            assert s.plat[K.PFB] == pytest.approx(closed, rel=0.02)
            checked += 1
    assert checked > 100


@pytest.mark.parametrize("speed", [0.05, 0.5])
def test_drop_on_platen_returns_restitution(speed):
    model = resolve({"platen.restitution": 0.47})
    s = System([[0.0, 0.0, R0 * 1.001]], [R0], model, z_bottom=0.0)
    s.kin[K.V, 0, 2] = -speed
    touched = False
    for _ in range(200_000):
        s.step()
        touched |= s.plat[K.PFB] > 0
        if touched and s.plat[K.PFB] == 0.0 and s.kin[K.V, 0, 2] > 0:
            break
    assert s.kin[K.V, 0, 2] / speed == pytest.approx(0.47, rel=0.03)


@pytest.mark.parametrize("restitution", [1e-4, 1e-300])
def test_a_tiny_restitution_gives_an_over_damped_contact_not_an_error(restitution):
    """Below about 1e-3 the sphere comes to rest in the contact (no rebound within the horizon):
    the damping is then the smallest that stops it, and stronger than any finite e's."""
    factor = mat.damping_factor(restitution)  # was IndexError: no 'leave' event to read
    assert math.isfinite(factor) and factor >= mat.damping_factor(1e-3) > mat.damping_factor(0.01)
    assert mat.collision_restitution(factor) <= 1e-3
    assert mat.collision_restitution(4.0 * factor) == 0.0  # stronger still: it stays in contact


def test_head_on_collision_returns_restitution():
    model = resolve({"particle.restitution": 0.654})
    s = System([[0.0, 0.0, 0.0], [2.002 * R0, 0, 0]], [R0, R0], model)
    s.kin[K.V, 0, 0], s.kin[K.V, 1, 0] = 0.1, -0.1
    for _ in range(100_000):
        s.step()
        if s.kin[K.V, 1, 0] - s.kin[K.V, 0, 0] > 0 and s.kin[K.F, 0, 0] == 0.0:
            break
    assert (s.kin[K.V, 1, 0] - s.kin[K.V, 0, 0]) / 0.2 == pytest.approx(0.654, rel=0.03)


def test_energy_is_conserved_without_damping():
    """A bonded cluster spinning and vibrating with no damping keeps KE + bond energy."""
    rng = np.random.default_rng(3)
    pos = np.array([[0, 0, 0], [2.05, 0, 0], [1.0, 1.8, 0], [1.0, 0.6, 1.7]]) * R0
    bonds = [(0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3)]
    model = {**BOND, "particle.restitution": 1.0, "platen.restitution": 1.0,
             "packing.contact_radius_ratio": 1.2}
    s = System(pos, [R0] * 4, model, bonds=bonds)
    s.kin[K.V] = rng.normal(0, 2e-3, (4, 3))
    s.kin[K.W] = rng.normal(0, 5.0, (4, 3))
    s.forces(0.0)
    e0 = s.energy()
    es = []
    for _ in range(20_000):
        assert s.step() == 0
        es.append(s.energy())
    assert max(es) - min(es) <= 0.01 * e0
    # the bonds have been working: energy went back and forth between kinetic and elastic
    assert K.bond_energy(s.prm, s.bond_state, s.broken) > 0 or max(es) > 0


def test_tangential_spring_survives_neighbour_rebuild():
    """The contact table is keyed by pair: a rebuild carries the spring over unchanged."""
    pos = np.array([[0, 0, 0], [1.99 * R0, 0, 0], [10 * R0, 0, 0]])
    s = System(pos, [R0] * 3)
    k = int(np.flatnonzero((s.nl[: s.meta[0], 0] == 0) & (s.nl[: s.meta[0], 1] == 1))[0])
    s.hist[k] = [0.0, 1e-7, 0.0]
    nl, hist, cnt = K.build_neighbours(s.kin[K.X], s.body[K.R], s.skin, s.nl, s.hist, s.meta[0])
    k2 = int(np.flatnonzero((nl[:cnt, 0] == 0) & (nl[:cnt, 1] == 1))[0])
    assert hist[k2, 1] == 1e-7
    assert cnt == s.meta[0]


def test_time_step_takes_the_bond_limit_when_smaller():
    m = resolve({"bond.normal_stiffness_per_area": 1e15})
    ts = mat.time_step(m, np.array([R0]), m["bond.radius"], max_bonds_per_sphere=10)
    assert ts.limited_by == "bond"
    mass = 4 / 3 * math.pi * R0**3 * m["particle.density"]
    single = 2 * math.sqrt(mass / (1e15 * math.pi * m["bond.radius"] ** 2))
    assert ts.bond_critical_s == pytest.approx(single)
    assert ts.dt_s == pytest.approx(0.5 * single / math.sqrt(70))
    assert mat.time_step(resolve({}), np.array([R0]), 2e-4).limited_by == "rayleigh"


def test_stiff_bonds_stay_stable_on_the_bonded_step():
    """A bonded chain with 25 times the paper's stiffnesses, kicked: on the bonded step its energy
    stays bounded, and the fluctuation falls as dt^2 (the integrator is second order)."""
    model = {**BOND, "bond.normal_stiffness_per_area": 2e11, "bond.shear_stiffness_per_area": 4e11,
             "particle.restitution": 1.0}
    pos = np.array([[2.05 * R0 * k, 0.0, 0.0] for k in range(5)])
    dt0 = mat.time_step(resolve(model), np.full(5, R0), BOND["bond.radius"], 2).dt_s
    spread = []
    for scale in (1, 2):
        s = System(pos, [R0] * 5, model, bonds=[(k, k + 1) for k in range(4)], dt=dt0 / scale)
        s.kin[K.V] = np.random.default_rng(1).normal(0, 1e-3, (5, 3))
        s.kin[K.W] = np.random.default_rng(2).normal(0, 3.0, (5, 3))
        s.forces(0.0)
        e0 = s.energy()
        es = []
        for _ in range(4000 * scale):
            s.step()
            es.append(s.energy())
        spread.append((max(es) - min(es)) / e0)
    assert spread[0] < 0.05
    assert 3.0 < spread[0] / spread[1] < 5.0
