"""Hertz-Mindlin (no slip) contacts of the built-in engine: sphere-sphere (where the pair table
also keeps contact-lifecycle bonds, as EDEM keeps a bond in its contact) and sphere-platen.
State layout: :mod:`bondcal.dem.state`.
"""

from __future__ import annotations

import math

from numba import njit

from .bond import (
    BOND_BLOCK,
    G_WAS,
    N_BOND_STATE,
    N_WORK_ROWS,
    O_INTACT,
    PAIR_BOND,
    PAIR_COLS,
    PAIR_STATUS,
    _bond_gather,
    _bond_scatter,
    _project_keep,
    _split_normal,
    bond_block,
    bond_law,
    contact_point_velocity,
)
from .materials import (
    P_CONTACT_RATIO,
    P_DAMP_PP,
    P_DAMP_PW,
    P_ESTAR_PP,
    P_ESTAR_PW,
    P_GSTAR_PP,
    P_GSTAR_PW,
    P_LIFECYCLE,
    P_MU_PP,
    P_MU_PW,
    P_MUR_PP,
    P_MUR_PW,
)
from .state import PFB, PFT, PVZT, PZB, PZT, ROLL, F, M, R, T, V, W, X


@njit(cache=True, inline="always", error_model="numpy")
def _hertz_mindlin(d, rstar, mstar, estar, gstar, damp, mu, vn, vtx, vty, vtz,
                   hx, hy, hz, nx, ny, nz, dt):
    """Hertz-Mindlin (no slip) on overlap ``d``: returns ``(Fn, Ftx, Fty, Ftz, hx, hy, hz)``.

    ``Fn = 4/3 E* sqrt(R* d) d - c_n vn`` (repulsive positive, never attractive), with
    ``c = 2 sqrt(5/6) |beta| sqrt(S m*)``, ``Sn = 2 E* sqrt(R* d)``; the tangential spring
    ``h`` (re-projected, then ``h += vt dt``) gives ``Ft = St h + c_t vt`` with
    ``St = 8 G* sqrt(R* d)``, limited to ``mu Fn`` (Coulomb; the spring is then reset to the
    limit and the damping dropped). ``Ft`` is the force on ``i`` (``vt`` is j relative to i).
    """
    sq = math.sqrt(rstar * d)
    kn = 2.0 * estar * sq
    fn = 4.0 / 3.0 * estar * sq * d - damp * math.sqrt(kn * mstar) * vn
    if fn < 0.0:
        fn = 0.0
    kt = 8.0 * gstar * sq
    hx, hy, hz = _project_keep(hx, hy, hz, nx, ny, nz)
    hx += vtx * dt
    hy += vty * dt
    hz += vtz * dt
    ct = damp * math.sqrt(kt * mstar)
    ftx = kt * hx + ct * vtx
    fty = kt * hy + ct * vty
    ftz = kt * hz + ct * vtz
    ft = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    lim = mu * fn
    if ft > lim:
        if ft > 0.0:
            s = lim / ft
            ftx *= s
            fty *= s
            ftz *= s
            hx = ftx / kt
            hy = fty / kt
            hz = ftz / kt
    return fn, ftx, fty, ftz, hx, hy, hz


@njit(cache=True, inline="always", error_model="numpy")
def _pair_geometry(kin, body, nl, k):
    """Row ``k`` of the pair list: ``(i, j, dx, dy, dz, rsum)``, the centre offset from ``i`` to
    ``j`` (m) and the sum of their radii (m)."""
    i = nl[k, 0]
    j = nl[k, 1]
    return (i, j, kin[X, j, 0] - kin[X, i, 0], kin[X, j, 1] - kin[X, i, 1], kin[X, j, 2] - kin[X, i, 2],
            body[R, i] + body[R, j])


@njit(cache=True, inline="always", error_model="numpy")
def _pair_bonds_ahead(kin, body, law, nl, hist, k0, k1, ratio, work):
    """Advance the bonds of pairs ``k0 .. k1-1`` of the pair table ahead of the pair loop: each
    pair within its contact spheres' reach whose bond is new or intact (status 0 or 1) gets the
    next column of ``work`` (its motion, its state in rows ``N_WORK_ROWS..``), and the bond law
    runs over the columns as one vectorised loop (:func:`bondcal.dem.bond.bond_block`). A bond's
    result depends only on positions, velocities and spins, so :func:`contact_forces` adds it at its
    place in the pair order: the same additions, in the same order, as one bond at a time."""
    m = 0
    for k in range(k0, k1):
        i, j, dx, dy, dz, rsum = _pair_geometry(kin, body, nl, k)
        reach = ratio * rsum
        if dx * dx + dy * dy + dz * dz >= reach * reach or hist[k, PAIR_STATUS] == 2.0:
            continue
        _bond_gather(kin, body, i, j, work, m)
        work[G_WAS, m] = 1.0
        for c in range(N_BOND_STATE):
            work[N_WORK_ROWS + c, m] = hist[k, PAIR_BOND + c]
        m += 1
    bond_block(law, work, N_WORK_ROWS, work, m)


@njit(cache=True, error_model="numpy")
def contact_forces(kin, body, prm, nl, hist, meta, bond_work, dt):
    """Particle-particle Hertz-Mindlin contacts of the Verlet-list pairs, with EDEM type A rolling
    friction accumulated as ``body[ROLL] += mu_r Fn R_c`` (applied by the integrator).

    With contact-lifecycle bonds (``P_LIFECYCLE = 1``) the pair table ``hist`` (``PAIR_COLS``
    columns) also holds each pair's bond, as EDEM keeps a bond in its contact: a pair whose
    contact spheres (``P_CONTACT_RATIO`` x radius) overlap and that has no bond record gets an
    intact bond with zero force; an intact bond is advanced by the bond law (in blocks of pairs ahead
    of the pair loop, :func:`_pair_bonds_ahead`) and, when it
    breaks, stays broken (no new bond) until the contact spheres part; parting ends the bond and
    its record. ``meta[2]`` counts the bonds formed this way, ``meta[3]`` those broken.
    ``bond_work`` is the bonds' scratch block (:func:`bondcal.dem.bond.new_bond_work`).
    Returns the number of bonds broken in this call.
    """
    estar = prm[P_ESTAR_PP]
    gstar = prm[P_GSTAR_PP]
    damp = prm[P_DAMP_PP]
    mu = prm[P_MU_PP]
    mur = prm[P_MUR_PP]
    lifecycle = prm[P_LIFECYCLE] > 0.0
    ratio = prm[P_CONTACT_RATIO]
    law = bond_law(prm, dt)
    newly = 0
    npairs = meta[0]
    for k0 in range(0, npairs, BOND_BLOCK):
        k1 = min(k0 + BOND_BLOCK, npairs)
        if lifecycle:  # the bonds of this block of pairs, ahead
            _pair_bonds_ahead(kin, body, law, nl, hist, k0, k1, ratio, bond_work)
        col = 0
        for k in range(k0, k1):
            i, j, dx, dy, dz, rsum = _pair_geometry(kin, body, nl, k)
            d2 = dx * dx + dy * dy + dz * dz
            if lifecycle:
                reach = ratio * rsum
                if d2 >= reach * reach:
                    for c in range(PAIR_COLS):
                        hist[k, c] = 0.0
                    continue
                if hist[k, PAIR_STATUS] == 0.0:
                    hist[k, PAIR_STATUS] = 1.0
                    meta[2] += 1
                if hist[k, PAIR_STATUS] == 1.0:  # its result, added at its place in the pair order
                    for c in range(N_BOND_STATE):
                        hist[k, PAIR_BOND + c] = bond_work[N_WORK_ROWS + c, col]
                    if bond_work[O_INTACT, col] == 0.0:
                        hist[k, PAIR_STATUS] = 2.0
                        meta[3] += 1
                        newly += 1
                    else:
                        _bond_scatter(kin, i, j, bond_work, col)
                    col += 1
            if d2 >= rsum * rsum:
                hist[k, 0] = 0.0
                hist[k, 1] = 0.0
                hist[k, 2] = 0.0
                continue
            dist = math.sqrt(d2)
            nx = dx / dist
            ny = dy / dist
            nz = dz / dist
            d = rsum - dist
            ri = body[R, i] - 0.5 * d
            rj = body[R, j] - 0.5 * d
            vx, vy, vz = contact_point_velocity(kin[V, j, 0] - kin[V, i, 0], kin[V, j, 1] - kin[V, i, 1],
                                                kin[V, j, 2] - kin[V, i, 2], kin[W, i, 0], kin[W, i, 1],
                                                kin[W, i, 2], kin[W, j, 0], kin[W, j, 1], kin[W, j, 2],
                                                nx, ny, nz, ri, rj)
            vn, vtx, vty, vtz = _split_normal(vx, vy, vz, nx, ny, nz)
            rstar = body[R, i] * body[R, j] / rsum
            mstar = body[M, i] * body[M, j] / (body[M, i] + body[M, j])
            fn, ftx, fty, ftz, hx, hy, hz = _hertz_mindlin(
                d, rstar, mstar, estar, gstar, damp, mu, vn, vtx, vty, vtz,
                hist[k, 0], hist[k, 1], hist[k, 2], nx, ny, nz, dt)
            hist[k, 0] = hx
            hist[k, 1] = hy
            hist[k, 2] = hz
            fx = -fn * nx + ftx
            fy = -fn * ny + fty
            fz = -fn * nz + ftz
            kin[F, i, 0] += fx
            kin[F, i, 1] += fy
            kin[F, i, 2] += fz
            kin[F, j, 0] -= fx
            kin[F, j, 1] -= fy
            kin[F, j, 2] -= fz
            cx = ny * ftz - nz * fty
            cy = nz * ftx - nx * ftz
            cz = nx * fty - ny * ftx
            kin[T, i, 0] += ri * cx
            kin[T, i, 1] += ri * cy
            kin[T, i, 2] += ri * cz
            kin[T, j, 0] += rj * cx
            kin[T, j, 1] += rj * cy
            kin[T, j, 2] += rj * cz
            body[ROLL, i] += mur * fn * ri
            body[ROLL, j] += mur * fn * rj
    return newly


@njit(cache=True, error_model="numpy")
def platen_forces(kin, body, prm, plat, plat_hist, dt):
    """Hertz-Mindlin contacts of every sphere with the two platens (rigid planes normal to z,
    Table 1's ABS through the particle-platen interaction values); sums the compressive platen
    forces into ``plat[PFT]`` and ``plat[PFB]``."""
    estar = prm[P_ESTAR_PW]
    gstar = prm[P_GSTAR_PW]
    damp = prm[P_DAMP_PW]
    mu = prm[P_MU_PW]
    mur = prm[P_MUR_PW]
    ftop = 0.0
    fbot = 0.0
    n = kin.shape[1]
    for i in range(n):
        r = body[R, i]
        z = kin[X, i, 2]
        for side in range(2):
            if side == 0:
                d = z + r - plat[PZT]
                nz = 1.0  # from the sphere towards the platen
                vpz = plat[PVZT]
            else:
                d = plat[PZB] - (z - r)
                nz = -1.0
                vpz = 0.0
            if not d > 0.0:
                plat_hist[side, i, 0] = 0.0
                plat_hist[side, i, 1] = 0.0
                plat_hist[side, i, 2] = 0.0
                continue
            ri = r - d
            wx, wy = kin[W, i, 0], kin[W, i, 1]
            # velocity of the platen relative to the sphere's contact point (ri n, n = (0,0,nz))
            vx = -kin[V, i, 0] - ri * (wy * nz)
            vy = -kin[V, i, 1] + ri * (wx * nz)
            vz = vpz - kin[V, i, 2]
            vn = vz * nz
            fn, ftx, fty, ftz, hx, hy, hz = _hertz_mindlin(
                d, r, body[M, i], estar, gstar, damp, mu, vn, vx, vy, 0.0,
                plat_hist[side, i, 0], plat_hist[side, i, 1], plat_hist[side, i, 2], 0.0, 0.0, nz, dt)
            plat_hist[side, i, 0] = hx
            plat_hist[side, i, 1] = hy
            plat_hist[side, i, 2] = hz
            kin[F, i, 0] += ftx
            kin[F, i, 1] += fty
            kin[F, i, 2] += -fn * nz
            # torque (ri n) x Ft with n = (0, 0, nz)
            kin[T, i, 0] += -ri * nz * fty
            kin[T, i, 1] += ri * nz * ftx
            body[ROLL, i] += mur * fn * ri
            if side == 0:
                ftop += fn
            else:
                fbot += fn
    plat[PFT] = ftop
    plat[PFB] = fbot


from .cache import tolerate_unwritable_cache  # noqa: E402 (after the kernels it wraps)

tolerate_unwritable_cache(globals())
