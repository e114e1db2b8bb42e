"""Material and interaction properties of the built-in engine, and its time steps.

Everything a kernel needs about one design point is packed into one float64 vector (indices
``P_*`` below), so that a batch of points is a ``(B, N_PARAMS)`` matrix: the kernels take only
numbers and arrays.

Formulas (EDEM "Hertz-Mindlin (no slip)", Potyondy & Cundall 2004 parallel bond):

* effective Young's modulus ``1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2``, ``E = 2 G (1 + nu)``;
* effective shear modulus ``1/G* = (2 - nu1)/G1 + (2 - nu2)/G2``
  (the same as ``2 (2 - nu)(1 + nu)/E`` per body);
* damping ``c = 2 sqrt(5/6) |beta| sqrt(S m*)`` as EDEM, but with the factor
  ``2 sqrt(5/6) |beta|`` solved so that a Hertz collision gives back the restitution coefficient
  (EDEM's ``beta = ln e / sqrt(ln^2 e + pi^2)`` is exact only for a linear spring; see
  :func:`damping_factor`);
* Rayleigh step ``T_R = pi R_min sqrt(rho / G) / (0.1631 nu + 0.8766)``;
* bond critical step ``2 sqrt(m_min / (S A))`` with ``A = pi RB^2``; ``S`` is the larger of the
  normal and tangential stiffness per area (the tangential mode is the stiffer one at the
  paper's values, so checking only ``Sn`` would not be safe).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

# --- the parameter vector of one design point -----------------------------------------------
P_DT = 0  # time step (s)
P_SPEED = 1  # top platen speed (m/s)
P_RHO = 2  # particle density (kg/m^3)
P_ESTAR_PP = 3  # particle-particle effective Young's modulus (Pa)
P_GSTAR_PP = 4  # particle-particle effective shear modulus (Pa)
P_DAMP_PP = 5  # 2 sqrt(5/6) |beta| particle-particle
P_MU_PP = 6  # static friction particle-particle
P_MUR_PP = 7  # rolling friction particle-particle
P_ESTAR_PW = 8  # particle-platen ("wall") effective Young's modulus (Pa)
P_GSTAR_PW = 9
P_DAMP_PW = 10
P_MU_PW = 11
P_MUR_PW = 12
P_SN = 13  # bond normal stiffness per area (N/m^3)
P_ST = 14  # bond tangential stiffness per area (N/m^3)
P_SIGC = 15  # critical normal stress (Pa)
P_TAUC = 16  # critical shear stress (Pa)
P_RB = 17  # bonded disk radius (m)
P_DROP = 18  # crushing drop fraction
P_STOP_AFTER = 19  # travel past the crushing point (m)
P_MAX_TRAVEL = 20  # maximum travel from first contact (m)
P_RECORD_EVERY = 21  # record every K steps
P_GAP = 22  # initial gap above the granule (m)
P_CONTACT_N = 23  # force that defines first contact (N)
P_BREAK_RATIO = 24  # break a bond when its centres are farther than this x (r_i + r_j); 0 = never
P_APPLY_TORQUES = 25  # 1: the bond moments act on the spheres; 0: computed, not applied (EDEM's)
P_ROTATE_STORED = 26  # 1: stored shear force / moment re-projected each step; 0: kept in the global frame
P_BREAKAGE = 27  # 0: sigma = -Fn/A + 2|Mt|RB/J (tension positive); 1: EDEM's |-|Fn|/A + 2|Mt|RB/J|
P_LIFECYCLE = 28  # 0: bonds formed once at formation; 1: a bond lives in its contact (EDEM API)
P_CONTACT_RATIO = 29  # contact radius / physical radius (bond formation and, lifecycle 1, its end)
P_FORCE_SCALE = 30  # recorded platen forces are this factor times the simulated ones
P_SETTLE_STEPS = 31  # most steps of the release-and-settle phase before loading (0: none)
P_SETTLE_DAMPING = 32  # fraction of every velocity removed per settle step
P_SETTLE_VTOL = 33  # settle until the largest sphere speed is below this (m/s)
N_PARAMS = 34

#: Force (N) at which the platen is taken to touch the granule (as bondcal.core.crushing's default).
CONTACT_THRESHOLD_N = 0.05


def youngs_modulus(shear_modulus: float, poisson_ratio: float) -> float:
    """``E = 2 G (1 + nu)`` (Pa)."""
    return 2.0 * shear_modulus * (1.0 + poisson_ratio)


def effective_youngs_modulus(g1: float, nu1: float, g2: float, nu2: float) -> float:
    """Hertz effective modulus ``E*`` (Pa) of two bodies given shear moduli (Pa) and Poisson's ratios."""
    return 1.0 / ((1.0 - nu1**2) / youngs_modulus(g1, nu1) + (1.0 - nu2**2) / youngs_modulus(g2, nu2))


def effective_shear_modulus(g1: float, nu1: float, g2: float, nu2: float) -> float:
    """Mindlin effective shear modulus ``G*`` (Pa)."""
    return 1.0 / ((2.0 - nu1) / g1 + (2.0 - nu2) / g2)


def edem_damping_factor(restitution: float) -> float:
    """EDEM's ``2 sqrt(5/6) |beta|`` with ``beta = ln e / sqrt(ln^2 e + pi^2)`` (0 for e = 1).

    That ``beta`` is exact for a linear spring-dashpot; on the Hertz spring (damping
    ``~ d^(1/4) vn``, normal force kept non-negative) it gives back a larger restitution than asked
    (0.526 for 0.47), which is why :func:`damping_factor` is used instead.
    """
    le = math.log(restitution)
    beta = le / math.sqrt(le * le + math.pi**2)
    return 2.0 * math.sqrt(5.0 / 6.0) * abs(beta)


def collision_restitution(factor: float) -> float:
    """Restitution of a Hertz collision with damping ``c = factor sqrt(Sn m*)``.

    The damped Hertz contact ``m x'' = -4/3 E* sqrt(R) x^1.5 - factor sqrt(2 E* sqrt(R) x^0.5 m) x'``
    (force kept >= 0) has a restitution independent of the impact speed, E*, R and m, so it is
    solved once in units where ``m = 1`` and ``4/3 E* sqrt(R) = 1``, from ``x = 0, x' = 1``.

    Returns
    -------
    float
        Rebound speed over impact speed (dimensionless); 0 when the damping is so strong (a
        ``factor`` above about 45) that the sphere comes to rest in the contact instead of
        leaving it within the integration horizon (t = 100 in these units, about 30 times the
        undamped contact time).
    """
    from scipy.integrate import solve_ivp

    c = factor * math.sqrt(1.5)

    def rhs(_t, y):
        x, v = y
        xp = max(x, 0.0)
        f = -(xp**1.5) - c * xp**0.25 * v
        return [v, min(f, 0.0)]

    def leave(_t, y):
        return y[0]

    leave.terminal = True
    leave.direction = -1
    sol = solve_ivp(rhs, (0.0, 100.0), [0.0, 1.0], method="DOP853", events=leave, rtol=1e-9,
                    atol=1e-12, max_step=0.1)
    if not len(sol.y_events[0]):  # over-damped: it never leaves the contact
        return 0.0
    return float(-sol.y_events[0][0][1])


@functools.lru_cache(maxsize=256)
def damping_factor(restitution: float) -> float:
    """Damping factor (``2 sqrt(5/6) |beta|`` in EDEM's notation) that makes a Hertz collision
    give back exactly ``restitution``: :func:`collision_restitution` inverted (0 for e = 1).

    Hand-written because EDEM's closed form (:func:`edem_damping_factor`) misses the asked
    restitution by about 10% on the Hertz spring; the issue asks for the restitution back within 3%.
    """
    from scipy.optimize import brentq

    if restitution >= 1.0:
        return 0.0
    lo = edem_damping_factor(restitution)  # gives back more than asked: a lower bound
    hi = 2.5 * lo + 0.1
    while collision_restitution(hi) > restitution:
        hi *= 2.0
    return float(brentq(lambda f: collision_restitution(f) - restitution, lo, hi, xtol=1e-9, rtol=1e-9))


def rayleigh_time_step(r_min: float, density: float, shear_modulus: float, poisson_ratio: float) -> float:
    """Rayleigh time step (s) of the smallest sphere."""
    return math.pi * r_min * math.sqrt(density / shear_modulus) / (0.1631 * poisson_ratio + 0.8766)


def bond_critical_time_step(m_min: float, stiffness_per_area: float, bond_radius: float) -> float:
    """Critical step ``2 sqrt(m_min / (S A))`` (s) of the lightest sphere on one bond spring ``S A``.

    Parameters
    ----------
    m_min : float
        Mass of the lightest sphere (kg).
    stiffness_per_area : float
        Bond stiffness per unit area ``S`` (N/m^3).
    bond_radius : float
        Bonded disk radius ``RB`` (m); ``A = pi RB^2`` (m^2).

    Returns
    -------
    float
        The step (s); ``inf`` when the spring ``S A`` is so soft that it is 0 in floating point
        (e.g. ``RB = 1e-200`` m, whose square underflows): no bond spring then limits the step.
    """
    spring = stiffness_per_area * math.pi * bond_radius**2  # N/m
    if spring <= 0.0:
        return math.inf
    return 2.0 * math.sqrt(m_min / spring)


def bonded_stability_step(m_min: float, stiffness_per_area: float, bond_radius: float,
                          max_bonds_per_sphere: int) -> float:
    """Lower bound (s) of the critical step of a sphere held by ``max_bonds_per_sphere`` bonds.

    The single-spring step :func:`bond_critical_time_step` is not a safe limit on its own: the
    shear spring acting at the contact point also turns the sphere (a solid sphere's rotational
    mode is 2.5 times stiffer, so translation plus rotation 3.5 times), two free spheres vibrate
    on the reduced mass (2 times), and a sphere may hold ``z`` bonds (Gershgorin: at most ``z``
    times). The highest frequency is then below ``sqrt(7 z S A / m_min)``, and the step is
    ``2 sqrt(m_min / (7 z S A))``. (Observed: 25 times the paper's bond stiffnesses blew up at
    0.2 of the single-spring step.)
    """
    z = max(int(max_bonds_per_sphere), 1)
    return bond_critical_time_step(m_min, stiffness_per_area, bond_radius) / math.sqrt(7.0 * z)


@dataclass(frozen=True)
class TimeStep:
    """The time step of one design point.

    Attributes
    ----------
    dt_s : float
        Time step used (s): ``min(fraction * rayleigh_s, BOND_STEP_FRACTION * bond_stability_s)``.
    rayleigh_s : float
        Rayleigh step of the smallest sphere (s).
    bond_critical_s : float
        Single-spring bond critical step ``2 sqrt(m_min / (S A))`` (s), as usually quoted.
    bond_stability_s : float
        Its lower bound for a sphere held by several bonds (s), see :func:`bonded_stability_step`.
    limited_by : {"rayleigh", "bond"}
        Which of the two set ``dt_s``.
    """

    dt_s: float
    rayleigh_s: float
    bond_critical_s: float
    bond_stability_s: float
    limited_by: str


#: Fraction of the bonded stability bound used when it limits the step.
BOND_STEP_FRACTION = 0.5


def time_step(model: dict[str, Any], radii: np.ndarray, bond_radius: float,
              max_bonds_per_sphere: int = 12) -> TimeStep:
    """Time step of a model on spheres of ``radii`` (m) with bonded disks of ``bond_radius`` (m).

    ``loading.time_step_fraction`` of the Rayleigh step, unless half the bonded stability bound
    (:func:`bonded_stability_step`, with ``S = max(Sn, St)``) is smaller. At the paper's values
    the Rayleigh step governs by a wide margin.
    """
    r_min = float(np.min(radii))
    rho = model["particle.density"]
    t_r = rayleigh_time_step(r_min, rho, model["particle.shear_modulus"], model["particle.poisson_ratio"])
    m_min = 4.0 / 3.0 * math.pi * r_min**3 * rho
    s = max(model["bond.normal_stiffness_per_area"], model["bond.shear_stiffness_per_area"])
    t_b = bond_critical_time_step(m_min, s, bond_radius)
    t_s = bonded_stability_step(m_min, s, bond_radius, max_bonds_per_sphere)
    dt_r = model["loading.time_step_fraction"] * t_r
    dt_b = BOND_STEP_FRACTION * t_s
    if dt_b < dt_r:
        return TimeStep(dt_b, t_r, t_b, t_s, "bond")
    return TimeStep(dt_r, t_r, t_b, t_s, "rayleigh")


def parameter_vector(model: dict[str, Any], dt_s: float, bond_radius: float, break_ratio: float) -> np.ndarray:
    """Pack a validated model (:func:`bondcal.core.parameters.resolve`) into the kernels' vector.

    Parameters
    ----------
    model : dict
        Complete parameter dict (SI).
    dt_s : float
        Time step (s), from :func:`time_step`.
    bond_radius : float
        Bonded disk radius actually used (m), after any resolution scaling.
    break_ratio : float
        Bonds break when the centre distance exceeds ``break_ratio * (r_i + r_j)``; 0 disables.
    """
    g, nu = model["particle.shear_modulus"], model["particle.poisson_ratio"]
    gp, nup = model["platen.shear_modulus"], model["platen.poisson_ratio"]
    p = np.zeros(N_PARAMS)
    p[P_DT] = dt_s
    p[P_SPEED] = model["loading.platen_speed"]
    p[P_RHO] = model["particle.density"]
    p[P_ESTAR_PP] = effective_youngs_modulus(g, nu, g, nu)
    p[P_GSTAR_PP] = effective_shear_modulus(g, nu, g, nu)
    p[P_DAMP_PP] = damping_factor(model["particle.restitution"])
    p[P_MU_PP] = model["particle.static_friction"]
    p[P_MUR_PP] = model["particle.rolling_friction"]
    p[P_ESTAR_PW] = effective_youngs_modulus(g, nu, gp, nup)
    p[P_GSTAR_PW] = effective_shear_modulus(g, nu, gp, nup)
    p[P_DAMP_PW] = damping_factor(model["platen.restitution"])
    p[P_MU_PW] = model["platen.static_friction"]
    p[P_MUR_PW] = model["platen.rolling_friction"]
    p[P_SN] = model["bond.normal_stiffness_per_area"]
    p[P_ST] = model["bond.shear_stiffness_per_area"]
    p[P_SIGC] = model["bond.critical_normal_stress"]
    p[P_TAUC] = model["bond.critical_shear_stress"]
    p[P_RB] = bond_radius
    p[P_DROP] = model["loading.drop_fraction"]
    p[P_STOP_AFTER] = model["loading.stop_travel_after_crush"]
    p[P_MAX_TRAVEL] = model["loading.max_travel"]
    p[P_RECORD_EVERY] = model["loading.record_every"]
    p[P_GAP] = model["loading.initial_gap"]
    p[P_CONTACT_N] = CONTACT_THRESHOLD_N * model["granule.force_scale"]
    p[P_BREAK_RATIO] = break_ratio
    p[P_APPLY_TORQUES] = float(model["bond.apply_torques"])
    p[P_ROTATE_STORED] = float(model["bond.rotate_stored"])
    p[P_BREAKAGE] = 1.0 if model["bond.breakage"] == "edem-legacy" else 0.0
    p[P_LIFECYCLE] = 1.0 if model["bond.lifecycle"] == "contact" else 0.0
    p[P_CONTACT_RATIO] = model["packing.contact_radius_ratio"]
    p[P_FORCE_SCALE] = model["granule.force_scale"]
    if model["packing.formation"] == "compacted":
        p[P_SETTLE_STEPS] = model["packing.settle_max_steps"]
    p[P_SETTLE_DAMPING] = model["packing.settle_damping"]
    p[P_SETTLE_VTOL] = model["packing.settle_speed_tolerance"]
    return p
