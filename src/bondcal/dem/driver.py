"""The uniaxial compression test as one compiled call: formation (and, for a granule formed under
load, its release and settling), then loading between two platens, recording, crushing and stop.
:func:`compress_point` releases the GIL; :mod:`bondcal.dem.compression` (the Python glue) runs a
batch of design points on threads, one point per call. State layout: :mod:`bondcal.dem.state`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bond import PAIR_COLS, PAIR_STATUS, new_bond_state, new_bond_work
from .integration import compute_forces, copy_xyz, kinetic_energy, list_reach, make_body, step
from .materials import (
    P_CONTACT_N,
    P_DROP,
    P_DT,
    P_FORCE_SCALE,
    P_GAP,
    P_LIFECYCLE,
    P_MAX_TRAVEL,
    P_RECORD_EVERY,
    P_RHO,
    P_SETTLE_DAMPING,
    P_SETTLE_STEPS,
    P_SETTLE_VTOL,
    P_SPEED,
    P_STOP_AFTER,
)
from .neighbours import build_neighbours
from .state import N_META, PFB, PFT, PVZT, PZB, PZT, SKIN_FRACTION, F, V, W, X

#: Run status codes written by :func:`compress_point`.
ST_RUNNING, ST_CRUSHED, ST_NO_CRUSH, ST_NAN, ST_ENERGY, ST_ESCAPE, ST_FULL = 0, 1, 2, 3, 4, 5, 6
#: Columns of the recorded curve.
C_TRAVEL, C_FTOP, C_FBOT, C_KE, C_WORK, C_BROKEN = 0, 1, 2, 3, 4, 5
N_REC_COLS = 6
#: Integer outputs of a run.
(O_STATUS, O_STEPS, O_NREC, O_NBROKEN, O_NSNAP, O_REBUILDS, O_CONTACT_REC, O_PEAK_REC,
 O_BONDS_FORMED, O_BONDS_LATER, O_SETTLE_BROKEN) = range(11)
N_OUT = 11
#: Float outputs of a run: residual kinetic energy (J), largest speed (m/s) and steps of the
#: settle phase; the bottom platen and the top platen's start height (m).
F_SETTLE_KE, F_SETTLE_VMAX, F_SETTLE_STEPS, F_Z_BOTTOM, F_Z_TOP0 = range(5)
N_OUTF = 5


@njit(cache=True, error_model="numpy")
def _pair_row(nl, count, i, j, n):
    """Row of the pair ``(i, j)``, ``i < j``, in the sorted Verlet list (-1 when absent)."""
    key = i * n + j
    lo = 0
    hi = count - 1
    while lo <= hi:
        mid = (lo + hi) // 2
        k = nl[mid, 0] * n + nl[mid, 1]
        if k == key:
            return mid
        if k < key:
            lo = mid + 1
        else:
            hi = mid - 1
    return -1


@njit(cache=True, inline="always", error_model="numpy")
def _settle(kin, body, free, prm, bonds, bond_state, bond_work, broken, nl, hist, meta, pos_build, skin,
            plat, plat_hist, outf):
    """Release a granule formed under load (the mould gone, no platens) and let it settle:
    velocity-Verlet steps with every velocity and spin reduced by ``P_SETTLE_DAMPING`` per step,
    until no sphere moves faster than ``P_SETTLE_VTOL`` or ``P_SETTLE_STEPS`` are spent. Writes
    the residual kinetic energy (J), the largest sphere speed (m/s) and the steps used into
    ``outf``; returns ``(nl, hist, bonds broken while settling)``."""
    n = kin.shape[1]
    top, bottom = plat[PZT], plat[PZB]
    plat[PZT] = np.inf
    plat[PZB] = -np.inf
    vz = plat[PVZT]
    plat[PVZT] = 0.0
    keep = 1.0 - prm[P_SETTLE_DAMPING]
    vtol2 = prm[P_SETTLE_VTOL] ** 2
    nmax = int(prm[P_SETTLE_STEPS])
    nbroken = 0
    used = 0
    vmax2 = 0.0
    for s in range(nmax):
        nl, hist, newly = step(kin, body, free, prm, bonds, bond_state, bond_work, broken, nl, hist, meta,
                               pos_build, skin, plat, plat_hist)
        nbroken += newly
        used += 1
        vmax2 = 0.0
        for i in range(n):
            v2 = 0.0
            for d in range(3):
                kin[V, i, d] *= keep
                kin[W, i, d] *= keep
                v2 += kin[V, i, d] ** 2
            if v2 > vmax2:
                vmax2 = v2
        if s > 10 and vmax2 < vtol2:
            break
    outf[F_SETTLE_KE] = kinetic_energy(kin, body)
    outf[F_SETTLE_VMAX] = math.sqrt(vmax2)
    outf[F_SETTLE_STEPS] = used
    for i in range(n):
        for d in range(3):
            kin[V, i, d] = 0.0
            kin[W, i, d] = 0.0
    plat[PZT], plat[PZB], plat[PVZT] = top, bottom, vz
    return nl, hist, nbroken


@njit(cache=True, inline="always", error_model="numpy")
def _formed_state(pos0, rad, bonds, prm):
    """The state of a granule at formation, before any force: spheres at ``pos0`` (m) at rest,
    bonds intact with zero force, the Verlet list built, platens out of reach.

    Returns
    -------
    kin, body, free, bond_state, bond_work, broken, skin, nl, hist, meta, pos_build, plat, plat_hist
        The arrays :func:`bondcal.dem.integration.step` advances (:mod:`bondcal.dem.state`),
        ``skin`` the Verlet skin (m).
    """
    n = pos0.shape[0]
    nb = bonds.shape[0]
    kin = np.zeros((5, n, 3))
    copy_xyz(kin[X], pos0)
    body = make_body(rad, prm[P_RHO])
    free = np.ones(n, np.bool_)
    bond_state = new_bond_state(nb)
    bond_work = new_bond_work()
    broken = np.zeros(nb, np.bool_)
    rmin = np.min(rad)
    skin = SKIN_FRACTION * rmin
    ncol = PAIR_COLS if prm[P_LIFECYCLE] > 0.0 else 3
    nl, hist, cnt = build_neighbours(kin[X], rad, list_reach(rad, prm, skin), np.empty((0, 2), np.int64),
                                     np.empty((0, ncol)), 0)
    meta = np.zeros(N_META, np.int64)
    meta[0] = cnt
    pos_build = kin[X].copy()
    plat = np.zeros(8)
    plat[PZB] = -np.inf
    plat[PZT] = np.inf
    plat_hist = np.zeros((2, n, 3))
    return kin, body, free, bond_state, bond_work, broken, skin, nl, hist, meta, pos_build, plat, plat_hist


@njit(cache=True, inline="always", error_model="numpy")
def _place_platens(kin, rad, prm, plat, outf):
    """Put the bottom platen at the lowest sphere and the top one ``P_GAP`` above the highest,
    moving down at ``P_SPEED``; writes their heights (m) into ``outf``. Returns the lowest and
    highest sphere points and the top platen's start height (m)."""
    n = rad.shape[0]
    zmin = np.inf
    zmax = -np.inf
    for i in range(n):
        zmin = min(zmin, kin[X, i, 2] - rad[i])
        zmax = max(zmax, kin[X, i, 2] + rad[i])
    plat[PZB] = zmin
    plat[PZT] = zmax + prm[P_GAP]
    plat[PVZT] = -prm[P_SPEED]
    outf[F_Z_BOTTOM] = zmin
    outf[F_Z_TOP0] = plat[PZT]
    return zmin, zmax, plat[PZT]


@njit(cache=True, inline="always", error_model="numpy")
def _snapshot(kin, bonds, broken, nl, hist, meta, lifecycle, time_s, nsnap, snap_pos, snap_vel,
              snap_frc, snap_broken, snap_time):
    """Copy positions (m), velocities (m/s), forces (N), the bonds' broken flags and the time (s)
    into snapshot ``nsnap``; with contact-lifecycle bonds a bond counts as broken unless its
    pair is in the list with an intact bond."""
    n = kin.shape[1]
    copy_xyz(snap_pos[nsnap], kin[X])
    copy_xyz(snap_vel[nsnap], kin[V])
    copy_xyz(snap_frc[nsnap], kin[F])
    if lifecycle:
        for b in range(bonds.shape[0]):
            k = _pair_row(nl, meta[0], bonds[b, 0], bonds[b, 1], n)
            snap_broken[nsnap, b] = k < 0 or hist[k, PAIR_STATUS] != 1.0
    else:
        for b in range(broken.shape[0]):  # a loop: see copy_xyz
            snap_broken[nsnap, b] = broken[b]
    snap_time[nsnap] = time_s


@njit(cache=True, inline="always", error_model="numpy")
def _instability(kin, plat, ftop, fbot, ke, work):
    """``ST_NAN`` for a force or kinetic energy that is not finite, ``ST_ESCAPE`` for a sphere
    centre beyond a platen, ``ST_ENERGY`` for a kinetic energy (J) above twice the platen work
    (J, energy created); ``ST_RUNNING`` when none holds."""
    if not (math.isfinite(ftop) and math.isfinite(fbot) and math.isfinite(ke)):
        return ST_NAN
    for i in range(kin.shape[1]):
        z = kin[X, i, 2]
        if not (z > plat[PZB] and z < plat[PZT]):
            return ST_ESCAPE
    if ke > 2.0 * work + 1e-9:
        return ST_ENERGY
    return ST_RUNNING


@njit(cache=True, inline="always", error_model="numpy")
def _watch_crushing(prm, status, ftop, travel, nrec, contact_rec, contact_travel, peak, peak_rec,
                    peak_travel, crushed):
    """Follow a new record row (top force ``ftop`` in N at top travel ``travel`` in m): first
    contact at ``P_CONTACT_N``, the running peak since contact, crushing below ``(1 - P_DROP)``
    times the peak, and the stop ``P_STOP_AFTER`` past the peak (``ST_CRUSHED``) or
    ``P_MAX_TRAVEL`` after contact without crushing (``ST_NO_CRUSH``).

    Returns
    -------
    status, contact_rec, contact_travel, peak, peak_rec, peak_travel, crushed
        The updated watch (rows, travels in m, peak force in N).
    """
    if contact_rec < 0:
        if ftop >= prm[P_CONTACT_N]:
            contact_rec = nrec - 1
            contact_travel = travel
    if contact_rec >= 0 and not crushed:
        if ftop > peak:
            peak = ftop
            peak_rec = nrec - 1
            peak_travel = travel
        elif ftop < (1.0 - prm[P_DROP]) * peak:
            crushed = True
    if crushed:
        if travel >= peak_travel + prm[P_STOP_AFTER]:
            status = ST_CRUSHED
    elif contact_rec >= 0:
        if travel - contact_travel >= prm[P_MAX_TRAVEL]:
            status = ST_NO_CRUSH
    return status, contact_rec, contact_travel, peak, peak_rec, peak_travel, crushed


@njit(cache=True, nogil=True, error_model="numpy")
def compress_point(pos0, rad, bonds, prm, rec, out, outf, progress, snap_every, snap_pos, snap_vel,
                   snap_frc, snap_broken, snap_time):
    """Uniaxial compression of one granule between two platens.

    Formation: the bonds form at the start, between the pairs whose contact spheres overlap
    (``bonds``; with contact-lifecycle bonds they are created in the pair table instead). With
    ``P_SETTLE_STEPS > 0`` (a granule formed under load) it is first released and settled
    (:func:`_settle`). Loading: the bottom platen touches the lowest sphere and stays fixed; the
    top one starts ``P_GAP`` above the highest sphere and moves down at ``P_SPEED``. Every ``K``
    steps one row of ``rec`` is written: top travel (m), top and bottom compressive force averaged
    over the K steps and multiplied by ``P_FORCE_SCALE`` (N), kinetic energy (J), platen work (J,
    unscaled), bonds broken. First contact is the first row whose top force reaches
    ``P_CONTACT_N``; crushing is the first row below ``(1 - drop)`` times the running peak since
    contact (the rule of :func:`bondcal.core.crushing.detect_crushing` on a noise-free curve); the run
    stops ``P_STOP_AFTER`` of travel past the peak, or ``P_MAX_TRAVEL`` after first contact
    (no-crush). Unstable: NaN, kinetic energy above twice the platen work (energy created), or
    a sphere centre beyond a platen. ``out`` receives the integer results (``O_*``), ``outf``
    the float ones (``F_*``).

    The loop and its state stay in one compiled frame (numba neither allocates nor calls across
    it): the phases are inlined helpers (no call cost) in the order the docstring gives:
    formation (:func:`_formed_state`), settling, the platens (:func:`_place_platens`), then per
    step the snapshots (:func:`_snapshot`) and per record row the checks
    (:func:`_instability`) and the crushing watch (:func:`_watch_crushing`).

    It releases the GIL: a batch is one call per point, on threads
    (:func:`bondcal.dem.compression.run_batch`). No ``prange`` over the batch: numba's parallel
    wrapper re-optimised the whole engine once more, about 20 s of every first compilation.
    """
    nb = bonds.shape[0]
    dt = prm[P_DT]
    speed = prm[P_SPEED]
    scale = prm[P_FORCE_SCALE]
    lifecycle = prm[P_LIFECYCLE] > 0.0
    k_rec = max(int(prm[P_RECORD_EVERY]), 1)
    kin, body, free, bond_state, bond_work, broken, skin, nl, hist, meta, pos_build, plat, plat_hist = _formed_state(
        pos0, rad, bonds, prm)
    # formation: the forces of the formed state (contact-lifecycle bonds are created here)
    compute_forces(kin, body, prm, bonds, bond_state, bond_work, broken, nl, hist, meta, plat, plat_hist, 0.0)
    out[O_BONDS_FORMED] = meta[2] if lifecycle else nb
    meta[2] = 0
    settle_broken = 0
    if prm[P_SETTLE_STEPS] > 0:
        nl, hist, settle_broken = _settle(kin, body, free, prm, bonds, bond_state, bond_work, broken, nl, hist,
                                          meta, pos_build, skin, plat, plat_hist, outf)
    out[O_SETTLE_BROKEN] = settle_broken
    zmin, zmax, zt0 = _place_platens(kin, rad, prm, plat, outf)
    compute_forces(kin, body, prm, bonds, bond_state, bond_work, broken, nl, hist, meta, plat, plat_hist, 0.0)

    n_cap = rec.shape[0]
    status = ST_RUNNING
    steps = 0
    nrec = 0
    nbroken = 0
    nsnap = 0
    work = 0.0
    acc_top = 0.0
    acc_bot = 0.0
    contact_rec = -1
    contact_travel = 0.0
    peak = -1.0
    peak_rec = -1
    crushed = False
    peak_travel = 0.0
    # hard cap on steps: the whole granule height plus the travel limits
    max_steps = int((prm[P_GAP] + (zmax - zmin) + prm[P_MAX_TRAVEL]) / (speed * dt)) + 2 * k_rec
    while status == ST_RUNNING:
        nl, hist, newly = step(kin, body, free, prm, bonds, bond_state, bond_work, broken, nl, hist, meta,
                               pos_build, skin, plat, plat_hist)
        steps += 1
        nbroken += newly
        acc_top += plat[PFT]
        acc_bot += plat[PFB]
        work += plat[PFT] * speed * dt
        if snap_every > 0 and steps % snap_every == 0 and nsnap < snap_pos.shape[0]:
            _snapshot(kin, bonds, broken, nl, hist, meta, lifecycle, steps * dt, nsnap, snap_pos,
                      snap_vel, snap_frc, snap_broken, snap_time)
            nsnap += 1
        if steps % k_rec != 0:
            continue
        travel = zt0 - plat[PZT]
        ftop = scale * acc_top / k_rec
        fbot = scale * acc_bot / k_rec
        acc_top = 0.0
        acc_bot = 0.0
        ke = kinetic_energy(kin, body)
        if nrec < n_cap:
            rec[nrec, C_TRAVEL] = travel
            rec[nrec, C_FTOP] = ftop
            rec[nrec, C_FBOT] = fbot
            rec[nrec, C_KE] = ke
            rec[nrec, C_WORK] = work
            rec[nrec, C_BROKEN] = nbroken
            nrec += 1
        else:
            status = ST_FULL
        progress[0] = steps
        unstable = _instability(kin, plat, ftop, fbot, ke, work)
        if unstable != ST_RUNNING:
            status = unstable
            break
        status, contact_rec, contact_travel, peak, peak_rec, peak_travel, crushed = _watch_crushing(
            prm, status, ftop, travel, nrec, contact_rec, contact_travel, peak, peak_rec, peak_travel,
            crushed)
        if status == ST_RUNNING and steps >= max_steps:
            status = ST_NO_CRUSH
    out[O_STATUS] = status
    out[O_STEPS] = steps
    out[O_NREC] = nrec
    out[O_NBROKEN] = nbroken
    out[O_NSNAP] = nsnap
    out[O_REBUILDS] = meta[1]
    out[O_CONTACT_REC] = contact_rec
    out[O_PEAK_REC] = peak_rec
    out[O_BONDS_LATER] = meta[2]
    progress[0] = steps


from .cache import tolerate_unwritable_cache  # noqa: E402 (after the kernels it wraps)

tolerate_unwritable_cache(globals())
