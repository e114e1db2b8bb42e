"""Section 2: the materials (paper Table 1), every model parameter, and the granule's picture."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ...core.parameters import PARAMETERS
from .. import figures as F
from ..context import ReportContext, call_plot
from ..html import Section
from ..tables import Table

_PROPERTIES = [("poisson_ratio", "Poisson's ratio"), ("density", "density (kg/m^3)"),
               ("shear_modulus", "shear modulus (Pa)"), ("restitution", "coefficient of restitution"),
               ("static_friction", "static friction coefficient"),
               ("rolling_friction", "rolling friction coefficient")]


def section(ctx: ReportContext) -> Section:
    sec = Section("model", "Materials and model parameters",
                  "The material and interaction properties used by every run, in the layout of the paper's "
                  "Table 1 (its values where study.toml sets none), and the DEM model of the granule (fraction "
                  "spheres and their bonds).")
    setup = ctx.results.setup
    model = setup.model
    own = [f"{k} = {model[k]:g}" for k in setup.model_overrides if k.split(".")[0] in ("particle", "platen")]
    t1 = pd.DataFrame({"parameter": [lab for _, lab in _PROPERTIES],
                       "granule (fraction spheres)": [float(model[f"particle.{k}"]) for k, _ in _PROPERTIES],
                       "platen / granule-platen": [float(model[f"platen.{k}"]) for k, _ in _PROPERTIES]})
    pic = ctx.figure("granule", lambda model, _file: granule_figure(model),
                     "Granule model: fraction spheres and bonds at formation.", narrow=True,
                     inputs=(model, packing_file(model)))
    tab1 = ctx.table(Table("table1_materials", "Table 1 — material parameters", t1,
                           notes=["Restitution and friction of the platen column are granule-platen interaction values."]
                           + ([f"Set in study.toml, not the paper's Table 1: {', '.join(own)}."] if own else [])))
    sec.add(f'<div class="grid2"><div>{tab1}</div><div>{pic}</div></div>')
    rows = []
    for key, p in PARAMETERS.items():
        if key.split(".")[0] in ("particle", "platen"):
            continue
        v = model[key]
        rows.append({"key": key, "symbol": p.symbol, "value": v if isinstance(v, str) else float(v),
                     "unit": p.unit if p.unit not in ("", "-") else "",
                     "set by": "study.toml" if key in setup.model_overrides else "default",
                     "description": p.description})
    sec.add(ctx.table(Table("model_parameters", "Model parameters (SI) — granule, packing, bonds at the centre of the "
                            "screening ranges unless a stage varies them, loading", pd.DataFrame(rows))))
    ctx.missing(sec, ("study",))
    return sec


def packing_file(model: dict) -> bytes | None:
    """The bytes of the model's packing file (``packing.file``), which the granule is read from;
    None without one (the packing is generated from the model's parameters) or when it cannot be
    read (the figure then says why)."""
    try:
        return Path(model["packing.file"]).read_bytes() if model.get("packing.file") else None
    except OSError:
        return None


def granule_figure(model: dict):
    """The packing of the study's model with the bonds the built-in engine forms on it."""
    from ...dem.compression import granule_for
    from ...dem.pictures import plot_granule

    granule = granule_for(model)  # the built-in engine's packing and bonds at formation
    with F.style():
        return call_plot(plot_granule, granule.packing, granule.bonds)
