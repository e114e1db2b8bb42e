"""The parallel bond (paper eq. 1-3) of the built-in engine: one bond's update, the bonds formed
once at formation, and their stored energy.

Written by hand (numba) because no maintained library has EDEM's bonded-particle model in a
compiled, batched form. The switches between bondcal's bond and EDEM's legacy bond are described
at :func:`_bond_update` and in docs/engine.md. State layout: :mod:`bondcal.dem.state`.
"""

from __future__ import annotations

import math

from numba import njit

from .materials import (
    P_APPLY_TORQUES,
    P_BREAK_RATIO,
    P_BREAKAGE,
    P_LIFECYCLE,
    P_RB,
    P_ROTATE_STORED,
    P_SIGC,
    P_SN,
    P_ST,
    P_TAUC,
)
from .state import F, R, T, V, W, X


@njit(cache=True, inline="always")
def _project_keep(vx, vy, vz, nx, ny, nz):
    """Re-project v onto the plane normal to the current n (its normal component removed).

    The magnitude is not restored: what a step's rotation ``dtheta`` removes is ``dtheta^2 / 2``
    of it (about 1e-9 per step in a compression test), and skipping the rescale saves a square
    root and a division per bond vector, a third of the bond loop's cost.
    """
    dn = vx * nx + vy * ny + vz * nz
    return vx - dn * nx, vy - dn * ny, vz - dn * nz


#: Columns of one bond's stored state (``bond_state`` rows; with ``P_ROTATE_STORED = 1`` the
#: normal force and twisting moment are scalars along ``n`` in columns 0 and 6):
#: ``Fn(3), Ft(3), Mn(3), Mt(3)`` acting on ``j`` (``-`` on ``i``).
N_BOND_STATE = 12
#: Columns of the pair table with contact-lifecycle bonds: tangential spring (3), bond status
#: (0 none, 1 intact, 2 broken, until the contact spheres part), bond state (N_BOND_STATE).
PAIR_STATUS = 3
PAIR_BOND = 4
PAIR_COLS = PAIR_BOND + N_BOND_STATE


@njit(cache=True, inline="always")
def _contact_velocity(kin, i, j, nx, ny, nz, ri, rj):
    """Velocity (m/s) of sphere ``j`` relative to sphere ``i`` at their contact point:
    ``v_j + w_j x (-rj n) - v_i - w_i x (ri n)``. Shared by the bond (:func:`_bond_update`) and the
    Hertz contacts (:func:`bondcal.dem.contact.contact_forces`), which place the point differently
    (``ri``, ``rj``).

    Parameters
    ----------
    kin : ndarray
        Kinematic state (:mod:`bondcal.dem.state`; velocities m/s, spins rad/s).
    i, j : int
        The spheres.
    nx, ny, nz : float
        Unit vector from ``i`` to ``j``.
    ri, rj : float
        Distances (m) from the centres of ``i`` and ``j`` to the contact point.
    """
    wix, wiy, wiz = kin[W, i, 0], kin[W, i, 1], kin[W, i, 2]
    wjx, wjy, wjz = kin[W, j, 0], kin[W, j, 1], kin[W, j, 2]
    vx = kin[V, j, 0] - kin[V, i, 0] - rj * (wjy * nz - wjz * ny) - ri * (wiy * nz - wiz * ny)
    vy = kin[V, j, 1] - kin[V, i, 1] - rj * (wjz * nx - wjx * nz) - ri * (wiz * nx - wix * nz)
    vz = kin[V, j, 2] - kin[V, i, 2] - rj * (wjx * ny - wjy * nx) - ri * (wix * ny - wiy * nx)
    return vx, vy, vz


@njit(cache=True, inline="always")
def _split_normal(x, y, z, nx, ny, nz):
    """Component of ``(x, y, z)`` along the unit vector ``n`` and the part normal to it
    (same units as the vector): ``(a_n, a_x - a_n n_x, a_y - a_n n_y, a_z - a_n n_z)``."""
    an = x * nx + y * ny + z * nz
    return an, x - an * nx, y - an * ny, z - an * nz


@njit(cache=True, inline="always")
def _bond_clear(st, row, off):
    """Zero one bond's stored state ``st[row, off:off+12]`` (a broken bond)."""
    for c in range(N_BOND_STATE):
        st[row, off + c] = 0.0


@njit(cache=True, inline="always")
def _bond_store(rotate, st, row, off, fn, mn, fnx, fny, fnz, ftx, fty, ftz, mnx, mny, mnz,
                mtx, mty, mtz):
    """Write the intact bond's new state into ``st[row, off:off+12]`` (normal force and twisting
    moment as scalars along ``n`` with ``P_ROTATE_STORED`` 1, vectors with 0); N and N m."""
    if rotate:
        st[row, off] = fn
        st[row, off + 6] = mn
    else:
        st[row, off] = fnx
        st[row, off + 1] = fny
        st[row, off + 2] = fnz
        st[row, off + 6] = mnx
        st[row, off + 7] = mny
        st[row, off + 8] = mnz
    st[row, off + 3] = ftx
    st[row, off + 4] = fty
    st[row, off + 5] = ftz
    st[row, off + 9] = mtx
    st[row, off + 10] = mty
    st[row, off + 11] = mtz


@njit(cache=True, inline="always")
def _bond_apply(kin, rotate, torques, i, j, ri, rj, nx, ny, nz, fnx, fny, fnz, ftx, fty, ftz, mnx, mny, mnz,
                mtx, mty, mtz):
    """Add the bond's force (N, ``+`` on ``j``, ``-`` on ``i``) and the torques (N m) to the
    spheres. The force acts at the contact point (``ri``, ``rj`` from the centres, m): the torque
    on ``j`` is ``(-rj n) x F``, on ``i`` ``(ri n) x (-F)``; with the stored normal force along
    ``n`` only the shear force turns the spheres. The bond moments are added only with
    ``P_APPLY_TORQUES`` 1."""
    fx = fnx + ftx
    fy = fny + fty
    fz = fnz + ftz
    kin[F, j, 0] += fx
    kin[F, j, 1] += fy
    kin[F, j, 2] += fz
    kin[F, i, 0] -= fx
    kin[F, i, 1] -= fy
    kin[F, i, 2] -= fz
    if rotate:
        cx = ny * ftz - nz * fty
        cy = nz * ftx - nx * ftz
        cz = nx * fty - ny * ftx
    else:
        cx = ny * fz - nz * fy
        cy = nz * fx - nx * fz
        cz = nx * fy - ny * fx
    mx = 0.0
    my = 0.0
    mz = 0.0
    if torques:
        mx = mnx + mtx
        my = mny + mty
        mz = mnz + mtz
    kin[T, j, 0] += -rj * cx + mx
    kin[T, j, 1] += -rj * cy + my
    kin[T, j, 2] += -rj * cz + mz
    kin[T, i, 0] += -ri * cx - mx
    kin[T, i, 1] += -ri * cy - my
    kin[T, i, 2] += -ri * cz - mz


@njit(cache=True, inline="always")
def bond_law(prm, dt):
    """The constants of the bond law for one step: ``(RB m, A m^2, J m^4, Sn A dt, St A dt,
    St J dt, Sn J/2 dt, break ratio, rotate stored, apply torques, |sigma| breakage, sigma_c Pa,
    tau_c Pa)``, read once per step rather than once per bond (the same expressions, so the same
    bits)."""
    rb = prm[P_RB]
    area = math.pi * rb * rb
    jpol = 0.5 * math.pi * rb ** 4
    return (rb, area, jpol, prm[P_SN] * area * dt, prm[P_ST] * area * dt, prm[P_ST] * jpol * dt,
            prm[P_SN] * 0.5 * jpol * dt, prm[P_BREAK_RATIO], prm[P_ROTATE_STORED] > 0.0,
            prm[P_APPLY_TORQUES] > 0.0, prm[P_BREAKAGE] > 0.0, prm[P_SIGC], prm[P_TAUC])


@njit(cache=True, inline="always")
def _bond_update(kin, body, law, i, j, st, row, off):
    """Advance the parallel bond between ``i`` and ``j`` whose state is ``st[row, off:off+12]``,
    add its forces and moments to the spheres, and return True when it breaks this step.

    Paper eq. 1-3, incremental: ``dFn = -vn Sn A dt``, ``dFt = -vt St A dt``,
    ``dMn = -wn St J dt``, ``dMt = -wt Sn J/2 dt``, ``A = pi RB^2``, ``J = pi RB^4 / 2``, with
    ``v``, ``w`` the velocity and spin of ``j`` relative to ``i`` at the contact point (which
    splits the centre distance in the ratio of the radii). Three switches (EDEM's legacy bond as
    its API example writes it against bondcal's):

    * ``P_ROTATE_STORED`` 1: each step the stored shear force and bending moment are projected
      onto the plane normal to the current ``n`` and the normal parts kept as scalars along it;
      0: every stored vector stays in the global frame and only the increments follow ``n``;
    * ``P_APPLY_TORQUES`` 1: the bond moments act on the spheres; 0: they are kept for the
      breakage check only (the shear force still acts at the contact point);
    * ``P_BREAKAGE`` 0: ``sigma = -Fn/A + 2 |Mt| RB / J`` with ``Fn < 0`` in tension (a compressed
      bond fails only by bending or shear); 1: ``sigma = | -|Fn|/A + 2 |Mt| RB / J |`` (compression
      counts, tension and bending partly cancel). Both: ``tau = |Ft|/A + |Mn| RB / J``; the bond
      breaks when ``sigma >= sigma_c`` or ``tau >= tau_c``, and with ``P_BREAK_RATIO > 0`` when the
      centres part beyond that ratio times ``r_i + r_j``.
    Bonds carry no damping, as in EDEM. A broken bond's state is zeroed.

    Inlined into the bond loops, it runs for every bond at every step. The law itself (relative
    motion, increments, breakage test) stays in one piece, to be read against eq. 1-3 in order;
    its shared parts and its writes are inlined helpers (no call cost): :func:`_contact_velocity`
    and :func:`_split_normal` (also used by the Hertz contacts), :func:`_bond_clear`,
    :func:`_bond_store` and :func:`_bond_apply` (forces and moments on the spheres). A finer split (the relative motion,
    the normal and tangential increments and the breakage test as helpers too, bit-identical)
    was measured slower with ``benchmarks/bench_refactor.py``: 16 % fewer particle-steps per
    CPU second with formation bonds (median of 5 alternated pairs; no slowdown with contact
    bonds), so it was not kept.
    """
    rb, area, jpol, kn, kt, kmn, kmt, brk, rotate, torques, breakage, sigc, tauc = law
    dx = kin[X, j, 0] - kin[X, i, 0]
    dy = kin[X, j, 1] - kin[X, i, 1]
    dz = kin[X, j, 2] - kin[X, i, 2]
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    if (brk > 0.0 and dist > brk * (body[R, i] + body[R, j])) or not dist > 0.0:
        _bond_clear(st, row, off)
        return True
    nx = dx / dist
    ny = dy / dist
    nz = dz / dist
    ri = dist * body[R, i] / (body[R, i] + body[R, j])
    rj = dist - ri
    vx, vy, vz = _contact_velocity(kin, i, j, nx, ny, nz, ri, rj)
    vn, vtx, vty, vtz = _split_normal(vx, vy, vz, nx, ny, nz)
    on, otx, oty, otz = _split_normal(kin[W, j, 0] - kin[W, i, 0], kin[W, j, 1] - kin[W, i, 1],
                                      kin[W, j, 2] - kin[W, i, 2], nx, ny, nz)
    if rotate:
        ftx, fty, ftz = _project_keep(st[row, off + 3], st[row, off + 4], st[row, off + 5], nx, ny, nz)
        mtx, mty, mtz = _project_keep(st[row, off + 9], st[row, off + 10], st[row, off + 11], nx, ny, nz)
        fn = st[row, off] - vn * kn
        mn = st[row, off + 6] - on * kmn
        fnx = fn * nx
        fny = fn * ny
        fnz = fn * nz
        mnx = mn * nx
        mny = mn * ny
        mnz = mn * nz
        fn_signed = fn
        fn_mag = abs(fn)
        mn_mag = abs(mn)
    else:
        fnx = st[row, off] - vn * kn * nx
        fny = st[row, off + 1] - vn * kn * ny
        fnz = st[row, off + 2] - vn * kn * nz
        ftx, fty, ftz = st[row, off + 3], st[row, off + 4], st[row, off + 5]
        mnx = st[row, off + 6] - on * kmn * nx
        mny = st[row, off + 7] - on * kmn * ny
        mnz = st[row, off + 8] - on * kmn * nz
        mtx, mty, mtz = st[row, off + 9], st[row, off + 10], st[row, off + 11]
        fn = 0.0
        mn = 0.0
        fn_signed = fnx * nx + fny * ny + fnz * nz
        fn_mag = math.sqrt(fnx * fnx + fny * fny + fnz * fnz)
        mn_mag = math.sqrt(mnx * mnx + mny * mny + mnz * mnz)
    ftx -= vtx * kt
    fty -= vty * kt
    ftz -= vtz * kt
    mtx -= otx * kmt
    mty -= oty * kmt
    mtz -= otz * kmt
    ft_mag = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    mt_mag = math.sqrt(mtx * mtx + mty * mty + mtz * mtz)
    bend = 2.0 * mt_mag * rb / jpol
    if breakage:
        sigma = abs(-fn_mag / area + bend)
    else:
        sigma = -fn_signed / area + bend
    tau = ft_mag / area + mn_mag * rb / jpol
    if sigma >= sigc or tau >= tauc:
        _bond_clear(st, row, off)
        return True
    _bond_store(rotate, st, row, off, fn, mn, fnx, fny, fnz, ftx, fty, ftz, mnx, mny, mnz, mtx, mty, mtz)
    _bond_apply(kin, rotate, torques, i, j, ri, rj, nx, ny, nz, fnx, fny, fnz, ftx, fty, ftz, mnx, mny, mnz,
                mtx, mty, mtz)
    return False


@njit(cache=True)
def bond_forces(kin, body, prm, bonds, bond_state, broken, dt):
    """The bonds formed once at formation (``P_LIFECYCLE = 0``): :func:`_bond_update` for every
    intact bond of the list; bonds are never deleted, only marked ``broken``. Returns the number
    broken in this call. With contact-lifecycle bonds (``P_LIFECYCLE = 1``) the bonds live in the
    pair table instead (:func:`contact_forces`) and this does nothing."""
    if prm[P_LIFECYCLE] > 0.0:
        return 0
    newly = 0
    law = bond_law(prm, dt)
    for b in range(bonds.shape[0]):
        if broken[b]:
            continue
        if _bond_update(kin, body, law, bonds[b, 0], bonds[b, 1], bond_state, b, 0):
            broken[b] = True
            newly += 1
    return newly


@njit(cache=True)
def bond_energy(prm, bond_state, broken):
    """Elastic energy stored in the intact bonds (J): ``Fn^2/(2 Sn A) + |Ft|^2/(2 St A)
    + Mn^2/(2 St J) + |Mt|^2/(Sn J)``."""
    rb = prm[P_RB]
    area = math.pi * rb * rb
    jpol = 0.5 * math.pi * rb**4
    e = 0.0
    for b in range(bond_state.shape[0]):
        if broken[b]:
            continue
        s = bond_state[b]
        e += (s[0] ** 2 + s[1] ** 2 + s[2] ** 2) / (2.0 * prm[P_SN] * area)
        e += (s[3] ** 2 + s[4] ** 2 + s[5] ** 2) / (2.0 * prm[P_ST] * area)
        e += (s[6] ** 2 + s[7] ** 2 + s[8] ** 2) / (2.0 * prm[P_ST] * jpol)
        e += (s[9] ** 2 + s[10] ** 2 + s[11] ** 2) / (prm[P_SN] * jpol)
    return e
