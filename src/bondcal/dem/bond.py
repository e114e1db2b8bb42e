"""The parallel bond (paper eq. 1-3) of the built-in engine: one bond's update, the bonds formed
once at formation, and their stored energy.

Written by hand (numba) because no maintained library has EDEM's bonded-particle model in a
compiled, batched form. The switches between bondcal's bond and EDEM's legacy bond are described
at :func:`_bond_lane` and in docs/engine.md. State layout: :mod:`bondcal.dem.state`.
"""

from __future__ import annotations

import math

import numpy as np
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


@njit(cache=True, inline="always", error_model="numpy")
def _project_keep(vx, vy, vz, nx, ny, nz):
    """Re-project v onto the plane normal to the current n (its normal component removed).

    The magnitude is not restored: what a step's rotation ``dtheta`` removes is ``dtheta^2 / 2``
    of it (about 1e-9 per step in a compression test), and skipping the rescale saves a square
    root and a division per bond vector, a third of the bond loop's cost.
    """
    dn = vx * nx + vy * ny + vz * nz
    return vx - dn * nx, vy - dn * ny, vz - dn * nz


#: Columns of one bond's stored state (rows of the bond table, columns of the pair table; with
#: ``P_ROTATE_STORED = 1`` the normal force and twisting moment are scalars along ``n`` in 0 and 6):
#: ``Fn(3), Ft(3), Mn(3), Mt(3)`` acting on ``j`` (``-`` on ``i``).
N_BOND_STATE = 12
#: Columns of the pair table with contact-lifecycle bonds: tangential spring (3), bond status
#: (0 none, 1 intact, 2 broken, until the contact spheres part), bond state (N_BOND_STATE).
PAIR_STATUS = 3
PAIR_BOND = 4
PAIR_COLS = PAIR_BOND + N_BOND_STATE
#: The bond table: ``bond_state`` is ``(n_blocks, N_BOND_STATE, BOND_STRIDE)``, bond ``b``'s state
#: in column ``b % BOND_BLOCK`` of block ``b // BOND_BLOCK`` (:func:`new_bond_state`,
#: :func:`bond_state_rows`). Blocks small enough to stay in the core's cache however many bonds
#: the granule has (``bench_engine.py --part scaling``); rows padded past a power of two, so that
#: the rows' addresses do not alias in the 4 KiB the CPU's load-store check compares (without the
#: pad a step's bond loop ran twice as long).
BOND_BLOCK = 1024
BOND_STRIDE = BOND_BLOCK + 8
#: Rows of a bond work block (``(N_WORK_ROWS, BOND_STRIDE)``, one column per bond of the block):
#: each step's gathered motion of the two spheres (``x_j - x_i`` m, ``v_j - v_i`` m/s, ``w_i``,
#: ``w_j`` rad/s, ``r_i``, ``r_j`` m, 1.0 if intact before the step) and the bond's result (force
#: on ``j`` N, torques on ``j`` and ``i`` N m, 1.0 while intact). Columns, indexed by the loop's own
#: counter, so that the bond law runs as one loop over contiguous rows, which LLVM vectorises
#: (see :func:`bond_forces`).
G_DX, G_DV, G_WI, G_WJ, G_RI, G_RJ, G_WAS = 0, 3, 6, 9, 12, 13, 14
O_F, O_TJ, O_TI, O_INTACT = 15, 18, 21, 24
N_WORK_ROWS = 25


@njit(cache=True, error_model="numpy")
def new_bond_state(nb):
    """A zero bond table for ``nb`` bonds (``(n_blocks, N_BOND_STATE, BOND_STRIDE)``)."""
    return np.zeros(((nb + BOND_BLOCK - 1) // BOND_BLOCK, N_BOND_STATE, BOND_STRIDE))


@njit(cache=True, error_model="numpy")
def new_bond_work():
    """The bonds' scratch block (``(N_WORK_ROWS + N_BOND_STATE, BOND_STRIDE)``: the work rows, then
    room for the states of the pair table's bonds), allocated once per run: a block allocated
    every step is big enough for the C library to map and unmap it each time."""
    return np.zeros((N_WORK_ROWS + N_BOND_STATE, BOND_STRIDE))


def bond_state_rows(bond_state, nb: int):
    """The states of bonds ``0 .. nb-1`` as an ``(nb, N_BOND_STATE)`` array (a copy): ``Fn(3),
    Ft(3), Mn(3), Mt(3)`` acting on ``j`` (N, N m)."""
    rows = np.transpose(bond_state, (0, 2, 1))[:, :BOND_BLOCK, :].reshape(-1, N_BOND_STATE)
    return rows[:nb].copy()


@njit(cache=True, inline="always", error_model="numpy")
def contact_point_velocity(dvx, dvy, dvz, wix, wiy, wiz, wjx, wjy, wjz, nx, ny, nz, ri, rj):
    """Velocity (m/s) of sphere ``j`` relative to sphere ``i`` at their contact point:
    ``v_j + w_j x (-rj n) - v_i - w_i x (ri n)``. Shared by the bond (:func:`_bond_lane`) and the
    Hertz contacts (:func:`bondcal.dem.contact.contact_forces`), which place the point differently
    (``ri``, ``rj``).

    Parameters
    ----------
    dvx, dvy, dvz : float
        ``v_j - v_i`` (m/s).
    wix, wiy, wiz, wjx, wjy, wjz : float
        Spins of ``i`` and ``j`` (rad/s).
    nx, ny, nz : float
        Unit vector from ``i`` to ``j``.
    ri, rj : float
        Distances (m) from the centres of ``i`` and ``j`` to the contact point.
    """
    vx = dvx - rj * (wjy * nz - wjz * ny) - ri * (wiy * nz - wiz * ny)
    vy = dvy - rj * (wjz * nx - wjx * nz) - ri * (wiz * nx - wix * nz)
    vz = dvz - rj * (wjx * ny - wjy * nx) - ri * (wix * ny - wiy * nx)
    return vx, vy, vz


@njit(cache=True, inline="always", error_model="numpy")
def _split_normal(x, y, z, nx, ny, nz):
    """Component of ``(x, y, z)`` along the unit vector ``n`` and the part normal to it
    (same units as the vector): ``(a_n, a_x - a_n n_x, a_y - a_n n_y, a_z - a_n n_z)``."""
    an = x * nx + y * ny + z * nz
    return an, x - an * nx, y - an * ny, z - an * nz


@njit(cache=True, inline="always", error_model="numpy")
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


@njit(cache=True, inline="always", error_model="numpy")
def _bond_gather(kin, body, i, j, w, wb):
    """Copy the motion of the bond's spheres ``i``, ``j`` into column ``wb`` of ``w``
    (rows ``G_*``)."""
    for d in range(3):
        w[G_DX + d, wb] = kin[X, j, d] - kin[X, i, d]
        w[G_DV + d, wb] = kin[V, j, d] - kin[V, i, d]
        w[G_WI + d, wb] = kin[W, i, d]
        w[G_WJ + d, wb] = kin[W, j, d]
    w[G_RI, wb] = body[R, i]
    w[G_RJ, wb] = body[R, j]


@njit(cache=True, inline="always", error_model="numpy")
def _bond_scatter(kin, i, j, w, wb):
    """Add the bond's force (N, ``+`` on ``j``, ``-`` on ``i``) and torques (N m) from column
    ``wb`` of ``w`` (rows ``O_*``) to the spheres."""
    for d in range(3):
        kin[F, j, d] += w[O_F + d, wb]
        kin[F, i, d] -= w[O_F + d, wb]
        kin[T, j, d] += w[O_TJ + d, wb]
        kin[T, i, d] += w[O_TI + d, wb]


@njit(cache=True, inline="always", error_model="numpy")
def _bond_lane(law, rotate, st, off, sb, w, wb, was_intact):
    """Advance one parallel bond: its state is ``st[off:off+12, sb]``, its gathered motion and its
    result column ``wb`` of ``w`` (rows ``G_*`` in, ``O_*`` out). Returns True while the bond is
    intact (``was_intact`` and not broken this step); a broken bond's state and result are zero.

    Paper eq. 1-3, incremental: ``dFn = -vn Sn A dt``, ``dFt = -vt St A dt``,
    ``dMn = -wn St J dt``, ``dMt = -wt Sn J/2 dt``, ``A = pi RB^2``, ``J = pi RB^4 / 2``, with
    ``v``, ``w`` the velocity and spin of ``j`` relative to ``i`` at the contact point (which
    splits the centre distance in the ratio of the radii). Three switches (EDEM's legacy bond as
    its API example writes it against bondcal's):

    * ``rotate`` (``P_ROTATE_STORED`` 1): each step the stored shear force and bending moment are
      projected onto the plane normal to the current ``n`` and the normal parts kept as scalars
      along it; 0: every stored vector stays in the global frame and only the increments follow
      ``n``. Passed as its own argument so that a caller can pass a constant (one loop per case);
    * ``P_APPLY_TORQUES`` 1: the bond moments act on the spheres; 0: they are kept for the
      breakage check only (the shear force still acts at the contact point);
    * ``P_BREAKAGE`` 0: ``sigma = -Fn/A + 2 |Mt| RB / J`` with ``Fn < 0`` in tension (a compressed
      bond fails only by bending or shear); 1: ``sigma = | -|Fn|/A + 2 |Mt| RB / J |`` (compression
      counts, tension and bending partly cancel). Both: ``tau = |Ft|/A + |Mn| RB / J``; the bond
      breaks when ``sigma >= sigma_c`` or ``tau >= tau_c``, and with ``P_BREAK_RATIO > 0`` when the
      centres part beyond that ratio times ``r_i + r_j``.

    Bonds carry no damping, as in EDEM.

    The law is one piece with no early exit (a broken bond is computed and its result zeroed), so
    that the loop over the bond table's columns compiles to vector instructions; the same
    function advances the contact-lifecycle bonds of the pair table one at a time.
    """
    rb, area, jpol, kn, kt, kmn, kmt, brk, _, torques, breakage, sigc, tauc = law
    dx = w[G_DX, wb]
    dy = w[G_DX + 1, wb]
    dz = w[G_DX + 2, wb]
    rad_i = w[G_RI, wb]
    rad_j = w[G_RJ, wb]
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    parted = ((brk > 0.0) & (dist > brk * (rad_i + rad_j))) | (not dist > 0.0)
    nx = dx / dist
    ny = dy / dist
    nz = dz / dist
    ri = dist * rad_i / (rad_i + rad_j)
    rj = dist - ri
    wix, wiy, wiz = w[G_WI, wb], w[G_WI + 1, wb], w[G_WI + 2, wb]
    wjx, wjy, wjz = w[G_WJ, wb], w[G_WJ + 1, wb], w[G_WJ + 2, wb]
    vx, vy, vz = contact_point_velocity(w[G_DV, wb], w[G_DV + 1, wb], w[G_DV + 2, wb],
                                        wix, wiy, wiz, wjx, wjy, wjz, nx, ny, nz, ri, rj)
    vn, vtx, vty, vtz = _split_normal(vx, vy, vz, nx, ny, nz)
    on, otx, oty, otz = _split_normal(wjx - wix, wjy - wiy, wjz - wiz, nx, ny, nz)
    if rotate:
        ftx, fty, ftz = _project_keep(st[off + 3, sb], st[off + 4, sb], st[off + 5, sb], nx, ny, nz)
        mtx, mty, mtz = _project_keep(st[off + 9, sb], st[off + 10, sb], st[off + 11, sb], nx, ny, nz)
        fn = st[off, sb] - vn * kn
        mn = st[off + 6, sb] - on * kmn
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
        fnx = st[off, sb] - vn * kn * nx
        fny = st[off + 1, sb] - vn * kn * ny
        fnz = st[off + 2, sb] - vn * kn * nz
        ftx, fty, ftz = st[off + 3, sb], st[off + 4, sb], st[off + 5, sb]
        mnx = st[off + 6, sb] - on * kmn * nx
        mny = st[off + 7, sb] - on * kmn * ny
        mnz = st[off + 8, sb] - on * kmn * nz
        mtx, mty, mtz = st[off + 9, sb], st[off + 10, sb], st[off + 11, sb]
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
    sigma = abs(-fn_mag / area + bend) if breakage else -fn_signed / area + bend
    tau = ft_mag / area + mn_mag * rb / jpol
    intact = was_intact & (not parted) & (not (sigma >= sigc)) & (not (tau >= tauc))
    # the new state, or zero for a broken bond
    if rotate:
        st[off, sb] = fn if intact else 0.0
        st[off + 6, sb] = mn if intact else 0.0
    else:
        st[off, sb] = fnx if intact else 0.0
        st[off + 1, sb] = fny if intact else 0.0
        st[off + 2, sb] = fnz if intact else 0.0
        st[off + 6, sb] = mnx if intact else 0.0
        st[off + 7, sb] = mny if intact else 0.0
        st[off + 8, sb] = mnz if intact else 0.0
    st[off + 3, sb] = ftx if intact else 0.0
    st[off + 4, sb] = fty if intact else 0.0
    st[off + 5, sb] = ftz if intact else 0.0
    st[off + 9, sb] = mtx if intact else 0.0
    st[off + 10, sb] = mty if intact else 0.0
    st[off + 11, sb] = mtz if intact else 0.0
    # the force acts at the contact point: torque on j (-rj n) x F, on i (ri n) x (-F); with the
    # stored normal force along n only the shear force turns the spheres
    fx = fnx + ftx
    fy = fny + fty
    fz = fnz + ftz
    if rotate:
        cx = ny * ftz - nz * fty
        cy = nz * ftx - nx * ftz
        cz = nx * fty - ny * ftx
    else:
        cx = ny * fz - nz * fy
        cy = nz * fx - nx * fz
        cz = nx * fy - ny * fx
    mx = mnx + mtx if torques else 0.0
    my = mny + mty if torques else 0.0
    mz = mnz + mtz if torques else 0.0
    w[O_F, wb] = fx
    w[O_F + 1, wb] = fy
    w[O_F + 2, wb] = fz
    w[O_TJ, wb] = -rj * cx + mx
    w[O_TJ + 1, wb] = -rj * cy + my
    w[O_TJ + 2, wb] = -rj * cz + mz
    w[O_TI, wb] = -ri * cx - mx
    w[O_TI + 1, wb] = -ri * cy - my
    w[O_TI + 2, wb] = -ri * cz - mz
    w[O_INTACT, wb] = 1.0 if intact else 0.0
    return intact


@njit(cache=True, inline="always", error_model="numpy")
def _bond_block_law(law, rotate, block_state, off, work, m):
    """:func:`_bond_lane` for the ``m`` bonds of one block: states in rows ``off..off+11`` of
    ``block_state``, motion and results in ``work`` (``rotate`` a constant per call site, so each
    case is one branch-free loop)."""
    for k in range(m):
        _bond_lane(law, rotate, block_state, off, k, work, k, work[G_WAS, k] > 0.0)


@njit(cache=True, error_model="numpy")
def bond_block(law, block_state, off, work, m):
    """The bond law over the ``m`` columns of a block (:func:`_bond_block_law`), one loop for
    each value of the ``rotate`` switch (``law[8]``). Called by the formation bonds' blocks
    (:func:`bond_forces`) and the pair table's (:func:`bondcal.dem.contact.contact_forces`). Not
    inlined: its two vectorised loops are compiled once, in their own module, rather than again
    in every caller's (which lengthened the first compilation by about half)."""
    if law[8]:
        _bond_block_law(law, True, block_state, off, work, m)
    else:
        _bond_block_law(law, False, block_state, off, work, m)


@njit(cache=True, inline="always", error_model="numpy")
def bond_update(kin, body, law, i, j, st, off, sb, work):
    """Advance one bond between ``i`` and ``j`` whose state is ``st[off:off+12, sb]``, alone, and
    add its forces and moments to the spheres; column 0 of ``work`` is its scratch. Returns True
    when the bond breaks this step. The reference of the block paths: both :func:`bond_forces`
    and the pair table's blocks (:func:`bondcal.dem.contact.contact_forces`) are tested bit for
    bit against it (tests/test_dem_bond_table.py); the engine itself runs blocks."""
    _bond_gather(kin, body, i, j, work, 0)
    if _bond_lane(law, law[8], st, off, sb, work, 0, True):
        _bond_scatter(kin, i, j, work, 0)
        return False
    return True


@njit(cache=True, error_model="numpy")
def bond_forces(kin, body, prm, bonds, bond_state, bond_work, broken, dt):
    """The bonds formed once at formation (``P_LIFECYCLE = 0``): the bond law
    (:func:`_bond_lane`) for every intact bond, whose state is a column of the bond table
    ``bond_state`` (:data:`BOND_BLOCK`); bonds are never deleted, only marked ``broken``. Returns the number
    broken in this call. With contact-lifecycle bonds (``P_LIFECYCLE = 1``) the bonds live in the
    pair table instead (:func:`contact_forces`) and this does nothing.

    Per block of ``BOND_BLOCK`` bonds, three passes: gather each bond's sphere motion into its
    column of the work block, the law over the block's columns (one loop over contiguous rows,
    which LLVM turns into vector instructions; :mod:`bondcal.dem.vectorise` lets it), then add
    the results to the spheres in bond order. The arithmetic of each bond and the order of the
    additions are those of one bond at a time, so the numbers are the same bits as a scalar
    loop's.
    """
    if prm[P_LIFECYCLE] > 0.0:
        return 0
    law = bond_law(prm, dt)
    nb = bonds.shape[0]
    work = bond_work
    newly = 0
    for blk in range(bond_state.shape[0]):
        b0 = blk * BOND_BLOCK
        m = min(BOND_BLOCK, nb - b0)
        for k in range(m):  # broken bonds too: the law then reads defined numbers
            _bond_gather(kin, body, bonds[b0 + k, 0], bonds[b0 + k, 1], work, k)
            work[G_WAS, k] = 0.0 if broken[b0 + k] else 1.0
        bond_block(law, bond_state[blk], 0, work, m)
        for k in range(m):
            b = b0 + k
            if broken[b]:
                continue
            if work[O_INTACT, k] == 0.0:
                broken[b] = True
                newly += 1
            else:
                _bond_scatter(kin, bonds[b, 0], bonds[b, 1], work, k)
    return newly


@njit(cache=True, error_model="numpy")
def bond_energy(prm, bond_state, broken):
    """Elastic energy stored in the intact bonds (J): ``Fn^2/(2 Sn A) + |Ft|^2/(2 St A)
    + Mn^2/(2 St J) + |Mt|^2/(Sn J)``."""
    rb = prm[P_RB]
    area = math.pi * rb * rb
    jpol = 0.5 * math.pi * rb**4
    e = 0.0
    for b in range(broken.shape[0]):
        if broken[b]:
            continue
        s = bond_state[b // BOND_BLOCK, :, b % BOND_BLOCK]
        e += (s[0] ** 2 + s[1] ** 2 + s[2] ** 2) / (2.0 * prm[P_SN] * area)
        e += (s[3] ** 2 + s[4] ** 2 + s[5] ** 2) / (2.0 * prm[P_ST] * area)
        e += (s[6] ** 2 + s[7] ** 2 + s[8] ** 2) / (2.0 * prm[P_ST] * jpol)
        e += (s[9] ** 2 + s[10] ** 2 + s[11] ** 2) / (prm[P_SN] * jpol)
    return e


from .cache import tolerate_unwritable_cache  # noqa: E402 (after the kernels it wraps)

tolerate_unwritable_cache(globals())
