"""``bondcal packing``: make (or load) the granule's packing, describe it, export it.

For a person who wants to see the granule before simulating it, or to hand the same fraction
spheres to another DEM program (the external engine): ``-o packing.csv`` writes ``x,y,z,r`` in
metres, which ``--set packing.file=...`` and other programs read back.
"""

from __future__ import annotations

import json
import sys
import time

from . import out_path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "packing",
        help="generate or load the granule's fraction spheres; picture, CSV and VTK export",
        description="Build the packing the model describes (the granule.* and packing.* keys: "
        "generated from the seed, or packing.file), print its size, solid fraction, height and "
        "bonds at formation, and optionally write it as CSV (x,y,z,r in m), a picture or VTK.",
    )
    p.add_argument("config", nargs="?", metavar="CONFIG.toml",
                   help="TOML file whose [model] table holds parameter keys")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter (SI units); repeatable")
    p.add_argument("-o", "--output", type=out_path, metavar="packing.csv", help="write the packing as CSV x,y,z,r (m)")
    p.add_argument("--picture", type=out_path, metavar="granule.png", help="write the granule picture (.png or .svg)")
    p.add_argument("--vtk", type=out_path, metavar="DIR", help="write the packing and its bonds as VTK (.vtp) for ParaView")
    p.add_argument("--json", action="store_true", help="print the description as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..core.errors import InputFileError
    from ..dem.neighbours import pairs_within
    from ..dem.packing import packing_from_model, save_packing_csv, solid_fraction, z_extent
    from . import check_out_path
    from .simulate import model_from_args, model_inputs

    model = model_from_args(args, "packing")
    for flag, path in (("--output", args.output), ("--picture", args.picture)):
        if path:
            check_out_path(path, flag, inputs=model_inputs(args, model))
    if args.vtk:
        check_out_path(args.vtk, "--vtk", folder=True)

    t0 = time.perf_counter()
    packing = packing_from_model(model)
    wall = time.perf_counter() - t0
    ratio = float(model["packing.contact_radius_ratio"])
    bonds = pairs_within(packing.positions, packing.radii, ratio)
    lo, hi = z_extent(packing)
    info = {
        "source": packing.source,
        "n_particles": packing.n,
        "mean_radius_m": packing.mean_radius,
        "solid_fraction": solid_fraction(packing),
        "height_m": hi - lo,
        "z_min_m": lo,
        "z_max_m": hi,
        "contact_radius_ratio": ratio,
        "n_bonds": int(len(bonds)),
        "bonds_per_particle": 2 * len(bonds) / max(packing.n, 1),
        "sha256": packing.sha256,
        "wall_s": wall,
    }
    if args.output:
        try:
            save_packing_csv(packing, args.output)
        except OSError as exc:
            raise InputFileError(f"{args.output}: cannot write the packing ({exc.strerror or exc}).") from None
        info["csv"] = args.output
    if args.picture:
        from ..dem.pictures import save_granule_picture

        info["picture"] = [str(p) for p in save_granule_picture(packing, args.picture, bonds)]
    if args.vtk:
        import numpy as np

        from ..dem.export import Snapshot, write_vtp_series

        zeros = np.zeros((packing.n, 3))
        snap = Snapshot(time_s=0.0, positions=packing.positions, radii=packing.radii, velocities=zeros,
                        forces=zeros, bond_pairs=bonds, bond_broken=np.zeros(len(bonds), bool))
        info["vtk"] = str(write_vtp_series([snap], args.vtk, prefix="packing", platens=False))
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        out = sys.stdout
        print(f"packing        {info['source']}", file=out)
        print(f"spheres        {info['n_particles']} (mean radius {info['mean_radius_m'] * 1e3:.4g} mm), "
              f"solid fraction {info['solid_fraction']:.4f}", file=out)
        print(f"height (z)     {info['height_m'] * 1e3:.4f} mm, from {lo * 1e3:.4f} to {hi * 1e3:.4f} mm", file=out)
        print(f"bonds          {info['n_bonds']} at contact radius ratio {ratio:g} "
              f"({info['bonds_per_particle']:.2f} per sphere)", file=out)
        print(f"sha256         {info['sha256']}", file=out)
        for key in ("csv", "picture", "vtk"):
            if key in info:
                print(f"wrote          {info[key] if key != 'picture' else ', '.join(info[key])}", file=out)
    return 0
