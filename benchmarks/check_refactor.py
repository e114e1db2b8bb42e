"""Bit-identity check of a refactoring of the built-in DEM engine (issue 19, parts 7-8).

Run it once with ``PYTHONPATH`` pointing at each tree, writing the arrays of a few
representative cases to an NPZ, then compare the two files::

    PYTHONPATH=/path/old/src python benchmarks/check_refactor.py run old.npz
    PYTHONPATH=/path/new/src python benchmarks/check_refactor.py run new.npz
    python benchmarks/check_refactor.py compare old.npz new.npz

Cases: generated packings (sphere and ellipsoid, FIRE), a compacted packing (the Hertz mould
FIRE), and compressions of a small granule with bonds breaking in both bond formulations and
lifecycles (bondcal's formation bond; EDEM's legacy contact bond, global frame, no torques,
|sigma| breakage), plus a compacted formation (release and settle). Every recorded curve,
snapshot (positions, velocities, forces, bond states) and integer output is compared with
``np.array_equal``.
"""

from __future__ import annotations

import sys

import numpy as np

FAST = {"granule.diameter": 2.4e-3, "loading.platen_speed": 0.2, "loading.record_every": 20}
LEGACY = {"bond.lifecycle": "contact", "bond.rotate_stored": 0, "bond.apply_torques": 0,
          "bond.breakage": "edem-legacy"}
CASES = {
    "bondcal": {},
    "legacy": LEGACY,
    "legacy_rotated_torques": {**LEGACY, "bond.rotate_stored": 1, "bond.apply_torques": 1},
    "compacted": {"packing.formation": "compacted", "packing.compacted_fraction": 0.6},
}


def run(path: str) -> None:
    from bondcal.dem.compression import run_compression
    from bondcal.dem.packing import compact_packing, generate_packing

    arrays: dict[str, np.ndarray] = {}
    small = generate_packing(diameter=2.4e-3, seed=7)
    ell = generate_packing(shape="ellipsoid", axes=(2.6e-3, 2.4e-3, 2.2e-3), seed=3)
    comp = compact_packing(small, 0.6)
    for name, p in (("pack_sphere", small), ("pack_ellipsoid", ell), ("pack_compacted", comp)):
        arrays[f"{name}.positions"] = p.positions
        arrays[f"{name}.radii"] = p.radii
    for name, over in CASES.items():
        res, snaps = run_compression({**FAST, **over}, snapshot_every=400, packing=small, max_snapshots=60)
        d = res.diagnostics
        arrays[f"{name}.travel"] = res.travel_m
        arrays[f"{name}.ftop"] = res.force_top_N
        arrays[f"{name}.fbot"] = res.force_bottom_N
        arrays[f"{name}.crush"] = np.array([res.crushing_displacement_m, res.crushing_load_N])
        arrays[f"{name}.ints"] = np.array([d["steps"], d["n_bonds_broken"], d["n_bonds_formed"],
                                           len(snaps)])
        arrays[f"{name}.status"] = np.array(res.status)
        for key in ("positions", "velocities", "forces", "bond_broken"):
            arrays[f"{name}.snap_{key}"] = np.array([getattr(s, key) for s in snaps])
        print(name, res.status, res.crushing_displacement_m, res.crushing_load_N, d["steps"],
              d["n_bonds_broken"], len(snaps), flush=True)
    np.savez(path, **arrays)


def compare(a: str, b: str) -> int:
    x, y = np.load(a), np.load(b)
    bad = sorted(set(x.files) ^ set(y.files))
    for k in sorted(set(x.files) & set(y.files)):
        if not np.array_equal(x[k], y[k]):
            bad.append(k)
    print(f"{len(x.files)} arrays compared; {'all bit-identical' if not bad else 'DIFFER: ' + ', '.join(bad)}")
    return 1 if bad else 0


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("run", help="write the cases' arrays (of the tree on PYTHONPATH)").add_argument("npz")
    cmp = sub.add_parser("compare", help="compare two NPZ files written by run")
    cmp.add_argument("old")
    cmp.add_argument("new")
    args = ap.parse_args()
    if args.command == "run":
        run(args.npz)
    else:
        sys.exit(compare(args.old, args.new))
