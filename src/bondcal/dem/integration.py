"""Velocity-Verlet integration of the built-in engine: the forces of one step, the step itself
(with the Verlet-list rebuild), sphere masses and kinetic energy. State layout:
:mod:`bondcal.dem.state`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bond import bond_forces
from .contact import contact_forces, platen_forces
from .materials import (
    P_CONTACT_RATIO,
    P_DT,
    P_LIFECYCLE,
)
from .neighbours import build_neighbours
from .state import II, IM, PVZT, PZT, ROLL, F, M, R, T, V, W, X


@njit(cache=True, error_model="numpy")
def _kick(kin, body, free, half_dt):
    """Half kick of velocity Verlet, with EDEM type A rolling resistance: the torque
    ``-mu_r Fn R_c w_hat`` summed over contacts (``body[ROLL]``) is applied along ``-w`` and may
    stop a rotation but never reverse it within a step (EDEM's constant torque would otherwise
    chatter around w = 0)."""
    n = kin.shape[1]
    for i in range(n):
        if not free[i]:
            continue
        im = body[IM, i]
        ii = body[II, i]
        for d in range(3):
            kin[V, i, d] += half_dt * kin[F, i, d] * im
            kin[W, i, d] += half_dt * kin[T, i, d] * ii
        roll = body[ROLL, i]
        if roll > 0.0:
            wx, wy, wz = kin[W, i, 0], kin[W, i, 1], kin[W, i, 2]
            wm = math.sqrt(wx * wx + wy * wy + wz * wz)
            dw = half_dt * roll * ii
            if wm <= dw:
                kin[W, i, 0] = 0.0
                kin[W, i, 1] = 0.0
                kin[W, i, 2] = 0.0
            else:
                s = 1.0 - dw / wm
                kin[W, i, 0] = wx * s
                kin[W, i, 1] = wy * s
                kin[W, i, 2] = wz * s


@njit(cache=True, error_model="numpy")
def compute_forces(kin, body, prm, bonds, bond_state, bond_work, broken, nl, hist, meta, plat, plat_hist, dt):
    """All forces of the current positions and (half-step) velocities; returns bonds broken.
    ``bond_work`` is the bonds' scratch block (:func:`bondcal.dem.bond.new_bond_work`)."""
    n = kin.shape[1]
    for i in range(n):
        for d in range(3):
            kin[F, i, d] = 0.0
            kin[T, i, d] = 0.0
        body[ROLL, i] = 0.0
    newly = bond_forces(kin, body, prm, bonds, bond_state, bond_work, broken, dt)
    newly += contact_forces(kin, body, prm, nl, hist, meta, bond_work, dt)
    platen_forces(kin, body, prm, plat, plat_hist, dt)
    return newly


@njit(cache=True, inline="always", error_model="numpy")
def copy_xyz(dst, src):
    """``dst[:, :] = src`` for (n, 3) arrays, as a loop: numba's slice assignment compiles a
    shape-error message formatter (about 4 s of every first compilation)."""
    for i in range(src.shape[0]):
        for d in range(3):
            dst[i, d] = src[i, d]


@njit(cache=True, error_model="numpy")
def list_reach(rad, prm, skin):
    """Distance beyond ``r_i + r_j`` that the Verlet list covers (m): the skin, plus the reach of
    the contact spheres ``(P_CONTACT_RATIO - 1)(r_i + r_j)`` with contact-lifecycle bonds."""
    if prm[P_LIFECYCLE] > 0.0:
        return skin + (prm[P_CONTACT_RATIO] - 1.0) * 2.0 * np.max(rad)
    return skin


@njit(cache=True, error_model="numpy")
def step(kin, body, free, prm, bonds, bond_state, bond_work, broken, nl, hist, meta, pos_build, skin,
         plat, plat_hist):
    """One velocity-Verlet step (with rotation; spheres, so no gyroscopic term).

    Kick (half), drift, move the top platen, rebuild the Verlet list when a sphere has moved more
    than ``skin / 2`` since the last build, forces, kick (half). Forces use the half-step
    velocities, so the incremental springs integrate exactly the drift's displacement. With
    contact-lifecycle bonds the list reaches :func:`list_reach` (the contact spheres plus the
    skin).

    Returns ``(nl, hist, newly_broken)``; ``nl``/``hist`` are new arrays after a rebuild.
    """
    dt = prm[P_DT]
    n = kin.shape[1]
    _kick(kin, body, free, 0.5 * dt)
    moved2 = 0.0
    for i in range(n):
        m2 = 0.0
        for d in range(3):
            kin[X, i, d] += kin[V, i, d] * dt
            e = kin[X, i, d] - pos_build[i, d]
            m2 += e * e
        if m2 > moved2:
            moved2 = m2
    plat[PZT] += plat[PVZT] * dt
    if moved2 > 0.25 * skin * skin:
        nl, hist, cnt = build_neighbours(kin[X], body[R], list_reach(body[R], prm, skin), nl, hist, meta[0])
        meta[0] = cnt
        meta[1] += 1
        copy_xyz(pos_build, kin[X])
    newly = compute_forces(kin, body, prm, bonds, bond_state, bond_work, broken, nl, hist, meta, plat, plat_hist, dt)
    _kick(kin, body, free, 0.5 * dt)
    return nl, hist, newly


@njit(cache=True, error_model="numpy")
def make_body(rad, density):
    """``body`` array of spheres of radii ``rad`` (m) and ``density`` (kg/m^3)."""
    n = rad.shape[0]
    body = np.zeros((5, n))
    for i in range(n):
        m = 4.0 / 3.0 * math.pi * rad[i] ** 3 * density
        body[R, i] = rad[i]
        body[M, i] = m
        body[IM, i] = 1.0 / m
        body[II, i] = 1.0 / (0.4 * m * rad[i] ** 2)
    return body


@njit(cache=True, error_model="numpy")
def kinetic_energy(kin, body):
    """Translational plus rotational kinetic energy (J)."""
    e = 0.0
    for i in range(kin.shape[1]):
        v2 = kin[V, i, 0] ** 2 + kin[V, i, 1] ** 2 + kin[V, i, 2] ** 2
        w2 = kin[W, i, 0] ** 2 + kin[W, i, 1] ** 2 + kin[W, i, 2] ** 2
        e += 0.5 * body[M, i] * v2 + 0.5 / body[II, i] * w2
    return e


from .cache import tolerate_unwritable_cache  # noqa: E402 (after the kernels it wraps)

tolerate_unwritable_cache(globals())
