"""Layout of the built-in engine's state arrays, shared by its kernels.

State of one granule (one design point)
---------------------------------------
kin : float64 (5, n, 3)
    ``kin[X]`` positions (m), ``kin[V]`` velocities (m/s), ``kin[W]`` angular velocities (rad/s),
    ``kin[F]`` forces (N), ``kin[T]`` torques (N m) of the current step.
body : float64 (5, n)
    ``body[R]`` radius (m), ``body[M]`` mass (kg), ``body[IM]`` 1/mass, ``body[II]``
    1/moment of inertia, ``body[ROLL]`` the summed rolling-resistance torque magnitude
    ``sum mu_r Fn R_c`` of the current step (N m).
free : bool (n,)
    False for a sphere whose velocity and angular velocity are prescribed (unit tests).
bonds : int64 (nb, 2) pairs ``i < j``; bond_state float64, the bond table (blocks of columns,
    :data:`bondcal.dem.bond.BOND_BLOCK`; ``bond_state_rows`` gives ``(nb, 12)``): ``Fn(3), Ft(3),
    Mn(3), Mt(3)`` acting on ``j`` (``-`` on ``i``); broken bool (nb,) — bonds are never deleted,
    only marked.
nl, hist, meta : the Verlet list of pairs within ``r_i + r_j + reach`` sorted by ``(i, j)``
    (:func:`list_reach`), the pair table (tangential spring (m); with contact-lifecycle bonds
    also the bond's status and state, :data:`PAIR_COLS` columns) and the counters
    ``meta = [n_pairs, n_rebuilds, bonds formed later, bonds broken in the table]``. A rebuild
    carries each pair's row over by key, so contact history survives it.
plat : float64 (8,)
    ``[z_top, z_bottom, vz_top, F_top, F_bottom, ...]``: the platen planes (m), the top platen's
    velocity (m/s) and this step's compressive platen forces (N). ``+-inf`` disables a platen.
plat_hist : float64 (2, n, 3)
    Tangential spring of each sphere on the top (0) and bottom (1) platen.

Sign conventions: the normal ``n`` of a pair points from ``i`` to ``j``; relative velocities are
those of ``j`` with respect to ``i`` at the contact point.
"""

#: Rows of ``kin``: positions, velocities, angular velocities, forces, torques.
X, V, W, F, T = 0, 1, 2, 3, 4
#: Rows of ``body``: radius, mass, 1/mass, 1/moment of inertia, summed rolling torque.
R, M, IM, II, ROLL = 0, 1, 2, 3, 4
#: Entries of ``plat``: top and bottom platen heights, top platen velocity, platen forces.
PZT, PZB, PVZT, PFT, PFB = 0, 1, 2, 3, 4
#: Counters of a run's neighbour list and bonds: ``[pairs, rebuilds, bonds formed after
#: formation, contact-lifecycle bonds broken]``.
N_META = 4
#: Verlet skin as a fraction of the smallest radius.
SKIN_FRACTION = 0.2
