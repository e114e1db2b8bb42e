"""The vectorised bond table against one bond at a time.

:func:`bondcal.dem.bond.bond_forces` runs the bond law in blocks of columns (gather, the law over
a block, scatter in bond order), so that LLVM vectorises it. Its forces, torques, states and
broken flags must be the same bits as advancing each bond alone (:func:`bond_update`), for every
bond switch, over several blocks and with bonds breaking and already broken; so must the
contact-lifecycle bonds, run in blocks of pairs of the pair table.
"""

from __future__ import annotations

import numpy as np
import pytest

from bondcal.core.parameters import resolve
from bondcal.dem import bond as B
from bondcal.dem import kernels as K
from bondcal.dem import materials as mat

SWITCHES = {
    "bondcal": {},
    "edem-legacy": {"bond.rotate_stored": 0, "bond.apply_torques": 0, "bond.breakage": "edem-legacy"},
    "no-torques": {"bond.apply_torques": 0},
    "global-frame": {"bond.rotate_stored": 0},
    "break-beyond": {},
}


def _random_granule(rng, n, nb):
    r = rng.uniform(0.2e-3, 0.3e-3, n)
    kin = np.zeros((5, n, 3))
    kin[K.X] = rng.uniform(0.0, 4e-3, (n, 3))
    kin[K.V] = rng.normal(0.0, 0.05, (n, 3))
    kin[K.W] = rng.normal(0.0, 50.0, (n, 3))
    i = rng.integers(0, n - 1, nb)
    j = np.minimum(i + rng.integers(1, 20, nb), n - 1)
    bonds = np.unique(np.column_stack([i, j])[i < j], axis=0).astype(np.int64)
    # bonded spheres close to touching, so that the forces are of a bond's size
    for a, b in bonds[::3]:
        kin[K.X, b] = kin[K.X, a] + (r[a] + r[b]) * 1.01 * rng.normal(size=3) / np.linalg.norm(rng.normal(size=3))
    return kin, K.make_body(r, 1500.0), bonds


@pytest.mark.parametrize("switch", list(SWITCHES))
def test_bond_table_is_bit_identical_to_one_bond_at_a_time(switch):
    rng = np.random.default_rng(7)
    model = resolve({**SWITCHES[switch], "bond.critical_normal_stress": 2e5, "bond.critical_shear_stress": 3e5})
    n, nb_draw = 600, 2 * B.BOND_BLOCK + 300  # three blocks, the last one partly filled
    kin, body, bonds = _random_granule(rng, n, nb_draw)
    nb = len(bonds)
    assert nb > 2 * B.BOND_BLOCK
    dt = 2e-7
    brk = 1.2 if switch == "break-beyond" else 0.0
    prm = mat.parameter_vector(model, dt, model["bond.radius"], brk)
    rb = model["bond.radius"]
    area, jpol = np.pi * rb**2, 0.5 * np.pi * rb**4
    force, moment = 0.4 * 2e5 * area, 0.4 * 2e5 * jpol / (2 * rb)  # N, N m: some bonds near failure
    states = rng.normal(0.0, 1.0, (nb, K.N_BOND_STATE)) * np.repeat([force, force, moment, moment], 3)
    if model["bond.rotate_stored"]:
        states[:, [1, 2, 7, 8]] = 0.0  # normal force and twisting moment are scalars along n
    broken = rng.random(nb) < 0.1
    states[broken] = 0.0

    table = K.new_bond_state(nb)
    for b in range(nb):
        table[b // B.BOND_BLOCK, :, b % B.BOND_BLOCK] = states[b]
    kin_a, broken_a = kin.copy(), broken.copy()
    newly_a = K.bond_forces(kin_a, body, prm, bonds, table, K.new_bond_work(), broken_a, dt)

    kin_b, broken_b = kin.copy(), broken.copy()
    columns = np.ascontiguousarray(states.T)
    work = K.new_bond_work()
    law = B.bond_law(prm, dt)
    newly_b = 0
    for b in range(nb):
        if broken_b[b]:
            continue
        if B.bond_update(kin_b, body, law, bonds[b, 0], bonds[b, 1], columns, 0, b, work):
            broken_b[b] = True
            newly_b += 1

    assert 0 < newly_a < nb - broken.sum()  # some bonds broke, most did not
    assert newly_a == newly_b
    np.testing.assert_array_equal(broken_a, broken_b)
    np.testing.assert_array_equal(kin_a[K.F], kin_b[K.F])
    np.testing.assert_array_equal(kin_a[K.T], kin_b[K.T])
    np.testing.assert_array_equal(K.bond_state_rows(table, nb), columns.T)


@pytest.mark.parametrize("switch", ["bondcal", "edem-legacy"])
def test_pair_table_bonds_are_bit_identical_to_one_bond_at_a_time(switch):
    """Contact-lifecycle bonds (in the pair table) run in blocks of pairs ahead of the contact
    loop (:func:`bondcal.dem.contact._pair_bonds_ahead`). Spheres on a jittered lattice whose
    contact spheres overlap but whose spheres do not touch: the pair loop adds bond forces only,
    which one bond at a time (:func:`bond_update` in pair order) must reproduce bit for bit, with
    new, intact, broken and parted pairs over three blocks."""
    rng = np.random.default_rng(11)
    model = resolve({**SWITCHES[switch], "bond.lifecycle": "contact", "packing.contact_radius_ratio": 1.2,
                     "bond.critical_normal_stress": 2e5, "bond.critical_shear_stress": 3e5})
    side, spacing = 9, 0.52e-3  # m; radii 0.24-0.25 mm: neighbours 1.04-1.08 radii sums apart, and
    # the list (reach 0.26 mm) holds the face diagonals, beyond the contact spheres (parted pairs)
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), axis=-1).reshape(-1, 3) * spacing
    n = len(grid)
    r = rng.uniform(0.24e-3, 0.25e-3, n)
    kin = np.zeros((5, n, 3))
    kin[K.X] = grid + rng.uniform(-5e-6, 5e-6, (n, 3))
    kin[K.V] = rng.normal(0.0, 0.05, (n, 3))
    kin[K.W] = rng.normal(0.0, 50.0, (n, 3))
    body = K.make_body(r, 1500.0)
    nl, hist, count = K.build_neighbours(kin[K.X], body[K.R], 0.26e-3, np.zeros((0, 2), np.int64),
                                         np.zeros((0, K.PAIR_COLS)), 0)
    assert count > 2 * B.BOND_BLOCK
    d = np.linalg.norm(kin[K.X, nl[:count, 1]] - kin[K.X, nl[:count, 0]], axis=1)
    rsum = r[nl[:count, 0]] + r[nl[:count, 1]]
    assert (d >= rsum).all()  # no Hertz contact: bond forces only
    within = d < 1.2 * rsum
    assert within.sum() > B.BOND_BLOCK and (~within).any()  # bonded pairs, and pairs beyond reach
    dt = 2e-7
    prm = mat.parameter_vector(model, dt, model["bond.radius"], 0.0)
    rb = model["bond.radius"]
    force, moment = 0.4 * 2e5 * np.pi * rb**2, 0.4 * 2e5 * 0.5 * np.pi * rb**4 / (2 * rb)
    status = rng.choice([0.0, 1.0, 1.0, 1.0, 2.0], count)
    hist[:count, K.PAIR_STATUS] = status
    states = rng.normal(0.0, 1.0, (count, K.N_BOND_STATE)) * np.repeat([force, force, moment, moment], 3)
    if model["bond.rotate_stored"]:
        states[:, [1, 2, 7, 8]] = 0.0
    states[status != 1.0] = 0.0  # new and broken records carry no bond state
    hist[:count, K.PAIR_BOND:] = states
    meta = np.zeros(K.N_META, np.int64)
    meta[0] = count

    kin_a, hist_a, meta_a = kin.copy(), hist.copy(), meta.copy()
    newly_a = K.contact_forces(kin_a, body, prm, nl, hist_a, meta_a, K.new_bond_work(), dt)

    kin_b, meta_b = kin.copy(), meta.copy()
    cols = np.ascontiguousarray(hist.T)  # bond_update reads a column of state rows
    law, work = B.bond_law(prm, dt), K.new_bond_work()
    newly_b = 0
    for k in range(count):
        if not within[k]:
            cols[:, k] = 0.0  # parted: the record ends
            continue
        if cols[K.PAIR_STATUS, k] == 0.0:
            cols[K.PAIR_STATUS, k] = 1.0
            meta_b[2] += 1
        if cols[K.PAIR_STATUS, k] == 1.0 and B.bond_update(kin_b, body, law, nl[k, 0], nl[k, 1], cols, K.PAIR_BOND, k,
                                                          work):
            cols[K.PAIR_STATUS, k] = 2.0
            meta_b[3] += 1
            newly_b += 1

    assert 0 < newly_a < (status[within] != 2.0).sum()  # some bonds broke, most did not
    assert newly_a == newly_b
    np.testing.assert_array_equal(meta_a, meta_b)
    np.testing.assert_array_equal(kin_a[K.F], kin_b[K.F])
    np.testing.assert_array_equal(kin_a[K.T], kin_b[K.T])
    np.testing.assert_array_equal(hist_a[:count], cols.T[:count])
