"""The vectorised bond table against one bond at a time.

:func:`bondcal.dem.bond.bond_forces` runs the bond law in blocks of columns (gather, the law over
a block, scatter in bond order), so that LLVM vectorises it. Its forces, torques, states and
broken flags must be the same bits as advancing each bond alone (:func:`bond_update`, the path
the contact-lifecycle bonds take), for every bond switch, over several blocks and with bonds
breaking and already broken.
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
