"""``bondcal simulate``: one compression test of one granule with the built-in engine."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from ..core.errors import ConfigError, InputFileError
from ..core.io import flatten, jsonable
from ..core.model import Model
from . import check_out_path, out_path

#: Snapshots kept for --vtk/--gif when --snapshot-every is not given.
DEFAULT_SNAPSHOTS = 100
#: At most this many snapshots are kept (the first ones).
MAX_SNAPSHOTS = 400


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate one uniaxial compression test with the built-in DEM engine",
        description="Crush one bonded granule between two platens with the built-in engine and "
        "report the crushing displacement and load. Parameters are the defaults (the paper's "
        "coated fertilizer) updated by CONFIG.toml's [model] table and then by --set. Exit status "
        "0 for 'ok' and 'no-crush', 1 for 'unstable' or 'failed', 2 for bad input.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("config", nargs="?", metavar="CONFIG.toml",
                   help="TOML file whose [model] table holds parameter keys (dotted keys or nested tables)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter (SI units); repeatable")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", type=out_path, metavar="curve.png", help="write force against platen travel with the crushing point")
    p.add_argument("--curve", type=out_path, metavar="FILE.csv",
                   help="write the simulated curve, columns travel_m,force_top_N,force_bottom_N (SI, travel "
                        "from first contact), which `bondcal target FILE.csv` reads back; with "
                        "packing.ensemble > 1 it is the first packing's")
    p.add_argument("--vtk", type=out_path, metavar="DIR", help="write VTK (.vtp) snapshots of particles and bonds to DIR")
    p.add_argument("--gif", type=out_path, metavar="crush.gif", help="write an animation of the crushing")
    p.add_argument("--mp4", type=out_path, metavar="crush.mp4", help="write the animation as MP4 (needs ffmpeg on the PATH)")
    p.add_argument("--snapshot-every", type=int, metavar="K",
                   help=f"steps between snapshots for --vtk/--gif/--mp4 (default: about {DEFAULT_SNAPSHOTS} in all)")
    p.set_defaults(func=run)


def read_model_table(path: str) -> dict[str, Any]:
    """The ``[model]`` table of a TOML file as dotted keys (values not yet validated)."""
    from ..limits import read_toml

    p = Path(path)
    try:
        data = read_toml(p, "config", error=InputFileError)  # a regular file, size and nesting bounded
    except FileNotFoundError:
        raise InputFileError(f"{p}: config file not found.") from None
    if "model" not in data or not isinstance(data["model"], dict):
        raise InputFileError(f"{p}: no [model] table; put the parameter keys under [model].")
    return flatten(data["model"], where=f"{p} [model]")


def note_other_engine(path: str) -> None:
    """One note on stderr when a study's config (read already: it is valid TOML) names an engine
    other than the built-in one: ``simulate`` runs its ``[model]`` on the built-in engine, whose
    numbers are not the study's runs' (an analytic study's point gave 3.3 N against its runs' 55 N,
    unsaid)."""
    from ..limits import read_toml

    engine = read_toml(Path(path), "config", error=InputFileError).get("engine")
    name = engine.get("name") if isinstance(engine, dict) else None
    if isinstance(name, str) and name != "builtin":
        print(f"bondcal: note: {path} [engine] name = {name!r}; this command runs its [model] on the built-in "
              f"engine, so its numbers are not the {name!r} engine's runs of the study.", file=sys.stderr)


def model_from_args(args, command: str) -> Model:
    """The model of ``CONFIG.toml [model]`` overridden by ``--set KEY=VALUE`` options, validated once.

    A relative ``packing.file`` of the config is the config file's folder's (as a study's is the
    study folder's): it was the current folder's, so ``simulate study/bondcal.toml`` from another
    folder found no packing, or another ``packing.csv`` there (another granule, silently). One of
    ``--set`` stays the current folder's: a command-line path is the shell's.
    """
    from ..core.parameters import parse_set_option
    from ..study.config import packing_in_folder

    # a bad value in the file names the file; a bad --set names the option
    model = Model(packing_in_folder(read_model_table(args.config), Path(args.config).parent),
                  f"{args.config} [model]") if args.config else Model()
    sets = dict(parse_set_option(text) for text in args.sets)
    return model.with_point(sets, command) if sets else model


def model_inputs(args, model) -> tuple[str, ...]:
    """The files ``simulate`` and ``packing`` read: the config and the model's ``packing.file``
    (an output given as one of them overwrote it: ``--curve m.toml`` replaced the config)."""
    return tuple(str(p) for p in (args.config, model.get("packing.file")) if p)


def check_figure_suffix(path: str, flag: str) -> None:
    """Refuse, before any work, a figure name whose suffix matplotlib writes no figure for
    (``--plot curve.csv`` was a ValueError traceback after the whole simulation)."""
    from matplotlib.backend_bases import FigureCanvasBase

    kinds = FigureCanvasBase.get_supported_filetypes()
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in kinds:
        raise ConfigError(f"{flag} {path}: matplotlib writes no figure as "
                          f"{('.' + suffix) if suffix else 'a name without a suffix'}; give a name ending in .png, "
                          f".svg or .pdf ({', '.join(sorted(kinds))}).")


def run(args) -> int:
    from ..dem.compression import run_compression

    model = model_from_args(args, "simulate")
    if args.config:
        note_other_engine(args.config)
    from ..engines.base import check_model_keys
    from ..engines.builtin import BuiltinEngine

    check_model_keys("builtin", BuiltinEngine, model, where="the model")
    from ..study.granule import force_scale_warning

    scaled = force_scale_warning(model, "the model")
    if scaled:
        print(f"bondcal: warning: {scaled}", file=sys.stderr)
    if args.snapshot_every is not None and args.snapshot_every < 1:
        raise ConfigError(f"--snapshot-every must be a positive number of steps, got {args.snapshot_every}.")
    if args.mp4:
        import shutil

        if shutil.which("ffmpeg") is None:
            raise ConfigError("--mp4 needs ffmpeg on the PATH (Debian: apt-get install ffmpeg); use --gif instead.")
    for flag in ("plot", "curve", "vtk", "gif", "mp4"):
        if getattr(args, flag):
            check_out_path(getattr(args, flag), f"--{flag}", folder=flag == "vtk", inputs=model_inputs(args, model))
    if args.plot:
        check_figure_suffix(args.plot, "--plot")
    snap_every = preflight(model, bool(args.vtk or args.gif or args.mp4), args.snapshot_every)

    ensemble = int(model.get("packing.ensemble", 1))
    if ensemble > 1:
        if snap_every:
            raise ConfigError("--vtk, --gif and --mp4 show one packing: they need packing.ensemble = 1. "
                              f"Got packing.ensemble = {ensemble} instead.")
        from ..dem.compression import run_batch

        res, snapshots = run_batch(model, [{}], workers=None, progress=True, owner="--set")[0], []
        if res.status == "failed":
            raise ConfigError(res.message)
    else:
        res, snapshots = run_compression(model, snapshot_every=snap_every, progress=True,
                                         max_snapshots=MAX_SNAPSHOTS)
    d = res.diagnostics
    if d.get("warning"):
        print(f"warning: {d['warning']}", file=sys.stderr)
    summary = {
        "status": res.status,
        "message": res.message,
        "crushing_displacement_mm": res.crushing_displacement_m * 1e3,
        "crushing_load_N": res.crushing_load_N,
        "n_particles": d["n_particles"],
        "n_bonds_formed": d["n_bonds_formed"],
        "n_bonds_formed_later": d.get("n_bonds_formed_later", 0),
        "n_bonds_broken": d["n_bonds_broken"],
        "formation": d.get("formation", "relaxed"),
        "formation_kinetic_energy_J": d.get("formation_kinetic_energy_J", 0.0),
        "force_scale": d.get("force_scale", 1.0),
        "ensemble_size": d.get("ensemble_size", 1),
        "ensemble_sd_displacement_mm": d.get("ensemble_sd_displacement_m", math.nan) * 1e3,
        "ensemble_sd_load_N": d.get("ensemble_sd_load_N", math.nan),
        "warning": d.get("warning", ""),
        "dt_s": d["dt_s"],
        "dt_limited_by": d["dt_limited_by"],
        "steps": d["steps"],
        "simulated_time_s": d["simulated_time_s"],
        "kinetic_to_work_ratio": d["kinetic_to_work_ratio"],
        "force_mismatch": d["force_mismatch"],
        "wall_s": d["wall_s"],
        "engine": d["engine"],
        "engine_version": d["engine_version"],
        "packing_hash": d["packing_hash"],
    }
    if args.plot:
        _plot(res, args.plot)
    if args.curve:
        from ..atomic import atomic_write_text
        from . import write_error

        try:
            atomic_write_text(args.curve, res.curve_csv())
        except OSError as exc:
            raise write_error(args.curve, exc, "the curve") from None
    if args.vtk:
        from ..dem.export import write_vtp_series

        write_vtp_series(snapshots, args.vtk)
    if args.gif:
        from ..dem.animation import render_gif

        render_gif(snapshots, args.gif)
    if args.mp4:
        from ..dem.animation import render_mp4

        render_mp4(snapshots, args.mp4)
    if args.json:
        print(json.dumps(jsonable(summary), indent=2))
    else:
        _print_summary(summary)
    return 0 if res.status in ("ok", "no-crush") else 1


def preflight(model: dict[str, Any], snapshots: bool, snapshot_every: int | None) -> int | None:
    """Size the run before it starts; return the steps between snapshots (None: no snapshots).

    Raises
    ------
    ConfigError
        The packing, the time steps, the record or the snapshots break a limit of
        :mod:`bondcal.limits` (one line naming the key, its value and the limit).
    """
    import numpy as np

    from ..dem import budget
    from ..dem.compression import check_bond_radius, granule_for

    g = granule_for(model)  # the sphere count is checked before the packing is generated
    rb, _ = check_bond_radius(model, g, "simulate")
    too_big = budget.check_granule_run(model, g, rb)
    if too_big:
        raise ConfigError(too_big)
    if not snapshots:
        return None
    z = g.positions[:, 2]
    height = float(np.max(z + g.radii) - np.min(z - g.radii))
    size = budget.run_size(model, g.radii, height, rb, g.max_bonds_per_sphere, int(g.bonds.shape[0]))
    # about DEFAULT_SNAPSHOTS over the expected travel (gap + max travel)
    expected = size.steps * (model["loading.initial_gap"] + model["loading.max_travel"]) / (
        model["loading.initial_gap"] + height + model["loading.max_travel"])
    every = snapshot_every or max(1, int(expected / DEFAULT_SNAPSHOTS))
    n_snap = int(min(MAX_SNAPSHOTS, size.steps // every + 1))
    too_big = budget.check_granule_run(model, g, rb, snapshots=n_snap)
    if too_big:
        raise ConfigError(too_big)
    return every


def _print_summary(s: dict[str, Any]) -> None:
    out = sys.stdout
    print(f"status                 {s['status']}" + (f"  ({s['message']})" if s["message"] else ""), file=out)
    if s["status"] == "ok":
        spread = s["ensemble_size"] > 1
        sd1 = f" (s.d. {s['ensemble_sd_displacement_mm']:.4f} over {s['ensemble_size']} packings)" if spread else ""
        sd2 = f" (s.d. {s['ensemble_sd_load_N']:.4f})" if spread else ""
        print(f"crushing displacement  {s['crushing_displacement_mm']:.4f} mm{sd1}", file=out)
        print(f"crushing load          {s['crushing_load_N']:.4f} N{sd2}", file=out)
    later = f", {s['n_bonds_formed_later']} formed later" if s["n_bonds_formed_later"] else ""
    print(f"particles / bonds      {s['n_particles']} / {s['n_bonds_formed']} "
          f"({s['n_bonds_broken']} broken{later})", file=out)
    if s["formation"] != "relaxed":
        print(f"formation              {s['formation']}, residual kinetic energy "
              f"{s['formation_kinetic_energy_J']:.3g} J before loading", file=out)
    if s["force_scale"] != 1.0:
        print(f"force scale            {s['force_scale']:g} (granule.force_scale)", file=out)
    print(f"time step              {s['dt_s']:.4g} s ({s['dt_limited_by']}), {s['steps']} steps, "
          f"{s['simulated_time_s']:.4g} s simulated", file=out)
    print(f"kinetic/work ratio     {s['kinetic_to_work_ratio']:.3g}; top/bottom force mismatch "
          f"{s['force_mismatch']:.3g}", file=out)
    print(f"wall time              {s['wall_s']:.2f} s", file=out)


def _plot(res, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    ax.plot(res.travel_m * 1e3, res.force_top_N, label="top platen")
    ax.plot(res.travel_m * 1e3, res.force_bottom_N, label="bottom platen", alpha=0.6, lw=0.8)
    if res.ok:
        ax.plot([res.crushing_displacement_m * 1e3], [res.crushing_load_N], "o", color="C3",
                label=f"crushing {res.crushing_displacement_m * 1e3:.3f} mm, {res.crushing_load_N:.3g} N")
    ax.set_xlabel("platen travel from first contact (mm)")
    ax.set_ylabel("force (N)")
    ax.set_xlim(left=0)
    ax.set_title(f"bondcal simulate: {res.status}")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    try:
        fig.savefig(path)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot write the plot ({exc}).") from None
    finally:
        plt.close(fig)
