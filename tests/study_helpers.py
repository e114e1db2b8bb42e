"""Shared helpers of the study tests: a small study on the analytic (closed-form) engine."""

from __future__ import annotations

from pathlib import Path

TEMPLATE = """
[study]
name = "test"
seed = 3
[target]
crushing_displacement_m = 0.45e-3
crushing_load_N = 58.668
[factors."bond.normal_stiffness_per_area"]
low = 6.4e9
high = 9.6e9
[factors."bond.shear_stiffness_per_area"]
low = 1.28e10
high = 1.92e10
[factors."bond.critical_normal_stress"]
low = 4e5
high = 6e5
[factors."bond.critical_shear_stress"]
low = 8e5
high = 1.2e6
[factors."bond.radius"]
low = 0.16e-3
high = 0.24e-3
[ascent]
steps = 5
step_fraction = 0.25
[ascent.base]
"bond.radius" = 0.18e-3
[factorial]
levels = {levels}
[surrogate]
baselines = ["rsm"]
particles = 8
iterations = 8
epochs = 60
hidden = 5
folds = 3
[inverse]
candidates = 3
starts = 20
[engine]
name = "analytic"
{engine}
[executor]
name = "local"
chunk_size = {chunk}
{extra}
"""


def write_study(d: Path, *, levels: int = 3, chunk: int = 4, engine: str = "", extra: str = "") -> Path:
    d.mkdir(parents=True, exist_ok=True)
    p = d / "study.toml"
    p.write_text(TEMPLATE.format(levels=levels, chunk=chunk, engine=engine, extra=extra))
    return p
