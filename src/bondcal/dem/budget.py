"""The size of a compression test, computed from its parameters before anything is allocated.

Pure functions: they take the parameters (and, once it exists, the packing's radii and height)
and return counts, so that a point that would need 1e16 time steps or a petabyte of records is
refused with one line instead of an allocation. The limits are :mod:`bondcal.limits`
(documented there and in docs/limits.md; environment variables override them).

* time steps: ``(initial_gap + granule height + max_travel) / (platen_speed * dt)``, the bound
  the kernel sizes its record buffer for (``dt`` from :func:`bondcal.dem.materials.time_step`);
* record rows: ``steps / record_every + 8``, 48 bytes each (6 float64 columns);
* memory of one simulation: records, snapshots (positions, velocities, forces: 72 bytes a sphere,
  1 byte a bond, per snapshot) and the kernel's state (:data:`STATE_BYTES_PER_SPHERE`,
  :data:`STATE_BYTES_PER_BOND`);
* fraction spheres of a generated packing: ``0.64 V / (4/3 pi r^3 (1 + p^2))`` (the bulk random
  close packing bounds the generator's target fraction).

A message names the key most responsible: the one whose reset to its default shrinks the count
most (the bond stiffness for a bond-limited step, the platen speed for a slow platen...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.errors import ConfigError
from ..limits import Limits, limits

#: Bytes of kernel state per sphere (kinematics, body, platen history, neighbour pairs), an
#: estimate from :func:`bondcal.dem.kernels.compress_point`'s arrays.
STATE_BYTES_PER_SPHERE = 512
#: Bytes of kernel state per bond (8 float64 of bond state, the broken flag, the pair).
STATE_BYTES_PER_BOND = 96
#: Bytes per record row (travel, two forces, kinetic energy, work, bonds broken).
RECORD_ROW_BYTES = 48
#: Bytes per sphere and per bond of one snapshot.
SNAPSHOT_BYTES_PER_SPHERE = 72
SNAPSHOT_BYTES_PER_BOND = 1
#: Solid fraction used to bound the sphere count of a generated packing.
BULK_FRACTION = 0.64


@dataclass(frozen=True)
class RunSize:
    """What one simulation needs.

    Attributes
    ----------
    dt_s : float
        Time step (s).
    limited_by : {"rayleigh", "bond"}
    steps : float
        Upper bound of the time steps (may be inf): the travel over ``platen_speed x dt``, plus
        the kernel's ``2 x loading.record_every`` (it checks its stops only on record steps).
    record_rows : float
        Rows of the force record.
    memory_bytes : float
        Estimated bytes of the simulation's arrays.
    """

    dt_s: float
    limited_by: str
    steps: float
    record_rows: float
    memory_bytes: float


def run_size(model: dict[str, Any], radii: np.ndarray, height_m: float, bond_radius_m: float,
             max_bonds_per_sphere: int = 12, n_bonds: int = 0, snapshots: int = 0) -> RunSize:
    """Size of the compression test of ``model`` on spheres of ``radii`` (m).

    Parameters
    ----------
    model : dict
        Validated parameters (SI).
    radii : ndarray
        Sphere radii of the packing (m).
    height_m : float
        Height of the packing along z (m).
    bond_radius_m : float
        Bonded disk radius used (m).
    max_bonds_per_sphere : int
        Largest number of bonds on one sphere.
    n_bonds : int
        Bonds of the packing.
    snapshots : int
        Snapshots kept (``simulate --vtk/--gif``).
    """
    from . import materials as mat

    ts = mat.time_step(model, radii, bond_radius_m, max_bonds_per_sphere)
    travel = float(model["loading.initial_gap"]) + float(height_m) + float(model["loading.max_travel"])
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        steps = float(np.float64(travel) / np.float64(model["loading.platen_speed"]) / np.float64(ts.dt_s))
    if not math.isfinite(steps) or steps < 0:
        steps = math.inf
    # the kernel checks its stops only on record steps, so its hard cap adds 2 records of steps
    steps += 2.0 * max(int(model["loading.record_every"]), 1)
    rows = steps / max(int(model["loading.record_every"]), 1) + 8
    n = int(np.asarray(radii).size)
    mem = (rows * RECORD_ROW_BYTES + n * STATE_BYTES_PER_SPHERE + n_bonds * STATE_BYTES_PER_BOND
           + snapshots * (n * SNAPSHOT_BYTES_PER_SPHERE + n_bonds * SNAPSHOT_BYTES_PER_BOND))
    return RunSize(ts.dt_s, ts.limited_by, steps, rows, mem)


def _float_keys(model: dict[str, Any]) -> list[str]:
    from ..core.parameters import PARAMETERS

    return [k for k, p in PARAMETERS.items() if p.kind == "float" and k in model and model[k] != p.default]


def _blame(model: dict[str, Any], measure) -> str | None:
    """The changed key whose reset to its default lowers ``measure(model)`` most, or None."""
    from ..core.parameters import PARAMETERS

    base = measure(model)
    best, best_ratio = None, 1.0 + 1e-9
    for k in _float_keys(model):
        try:
            other = measure({**model, k: PARAMETERS[k].default})
        except (ArithmeticError, ValueError):
            continue
        ratio = base / other if other > 0 else math.inf
        if ratio > best_ratio:
            best, best_ratio = k, ratio
    return best


def _advice(model: dict[str, Any], key: str | None, fallback: str) -> tuple[str, str]:
    """``("KEY = VALUE UNIT: ", "lower KEY")`` for the blamed key."""
    from ..core.parameters import PARAMETERS

    if key is None:
        return "", fallback
    p = PARAMETERS[key]
    v = model[key]
    way = "lower" if v > p.default else "raise"
    what = "the bond stiffness" if key.startswith("bond.") and key.endswith("stiffness_per_area") else key
    return f"{key} = {v:g}{' ' + p.unit if p.unit and p.unit not in ('-', '') else ''}: ", f"{way} {what}"


def check_run(model: dict[str, Any], radii: np.ndarray, height_m: float, bond_radius_m: float,
              max_bonds_per_sphere: int = 12, n_bonds: int = 0, snapshots: int = 0) -> str:
    """One line saying which limit the test of ``model`` breaks, or ``""`` when it fits.

    Arguments as :func:`run_size`.
    """
    lim = limits()
    size = run_size(model, radii, height_m, bond_radius_m, max_bonds_per_sphere, n_bonds, snapshots)

    def measure(what):
        def f(m):
            return getattr(run_size(m, radii, height_m, bond_radius_m, max_bonds_per_sphere, n_bonds, snapshots), what)
        return f

    tail = 2.0 * max(int(model["loading.record_every"]), 1)
    if not size.steps <= lim.max_steps and tail > 0.5 * lim.max_steps:
        return (f"loading.record_every = {model['loading.record_every']}: the run checks its stop once a record, "
                f"so it may take {size.steps:.3g} steps, above the limit of {lim.max_steps:.3g} "
                f"({Limits.variable('max_steps')}); lower loading.record_every")
    if not size.steps <= lim.max_steps:
        head, advice = _advice(model, _blame(model, measure("steps")),
                               f"the smallest sphere (r = {float(np.min(radii)):.3g} m) sets the step")
        return (f"{head}dt {size.dt_s:.3g} s needs {size.steps:.3g} steps, above the limit of {lim.max_steps:.3g} "
                f"({Limits.variable('max_steps')}); {advice}")
    if not size.record_rows <= lim.max_record_rows:
        return (f"loading.record_every = {model['loading.record_every']}: {size.steps:.3g} steps record "
                f"{size.record_rows:.3g} rows, above the limit of {lim.max_record_rows:.3g} "
                f"({Limits.variable('max_record_rows')}); raise loading.record_every")
    if not size.memory_bytes <= lim.max_memory:
        what = f"{snapshots} snapshots of {np.asarray(radii).size} spheres" if snapshots else \
            f"{np.asarray(radii).size} spheres and {size.record_rows:.3g} record rows"
        return (f"{what} need about {size.memory_bytes / 2**20:.4g} MiB, above the limit of "
                f"{lim.max_memory / 2**20:.4g} MiB ({Limits.variable('max_memory')})"
                + ("; use a larger --snapshot-every" if snapshots else "; use larger spheres"))
    return ""


def check_granule_run(model: dict[str, Any], granule, bond_radius_m: float, snapshots: int = 0) -> str:
    """:func:`check_run` for a :class:`bondcal.dem.compression.Granule`."""
    z, r = granule.positions[:, 2], granule.radii
    height = float(np.max(z + r) - np.min(z - r)) if granule.packing.n else 0.0
    return check_run(model, r, height, bond_radius_m, granule.max_bonds_per_sphere,
                     int(granule.bonds.shape[0]), snapshots)


def sphere_count(axes_m, sphere_radius_m: float, polydispersity: float) -> float:
    """Upper estimate of the spheres a generated packing holds (axes: full lengths, m)."""
    a, b, c = (float(x) for x in axes_m)
    volume = math.pi / 6.0 * a * b * c
    with np.errstate(over="ignore", divide="ignore"):
        n = float(np.float64(BULK_FRACTION * volume)
                  / np.float64(4.0 / 3.0 * math.pi * float(sphere_radius_m) ** 3 * (1.0 + polydispersity**2)))
    return n if math.isfinite(n) else math.inf


def check_granule_geometry(model: dict[str, Any], owner: str) -> None:
    """Refuse a generated granule smaller than its largest fraction sphere (a size in mm given as
    metres, say), naming the granule's key and value, before anything is drawn.

    Parameters
    ----------
    model : dict
        Validated parameters; nothing is checked when ``packing.file`` is set.
    owner : str
        Where the values come from, for the message (``"study.toml [model]"``).

    Raises
    ------
    ConfigError
        The granule's smallest half-axis (m) is not larger than ``packing.sphere_radius x (1 +
        packing.polydispersity)``.
    """
    r = largest_sphere(model)
    if r is None:
        return
    keys = ["granule.diameter"] if model["granule.shape"] == "sphere" else ["granule.axis_x", "granule.axis_y",
                                                                            "granule.axis_z"]
    key = min(keys, key=lambda k: float(model[k]))
    if r >= 0.5 * float(model[key]):
        raise ConfigError(
            f"{owner}: {key} = {float(model[key]):g} m is not larger than the granule's largest sphere "
            f"(diameter {2 * r:g} m = 2 x packing.sphere_radius x (1 + packing.polydispersity)); is it in "
            f"metres (3.98 mm = 0.00398)?")


def largest_sphere(model: dict) -> float | None:
    """The radius of the largest fraction sphere a generated packing of ``model`` can hold (m):
    ``packing.sphere_radius x (1 + packing.polydispersity)``; None with a ``packing.file``."""
    if model.get("packing.file"):
        return None
    return float(model["packing.sphere_radius"]) * (1.0 + float(model["packing.polydispersity"]))


def check_sphere_count(shape: str, axes_m, sphere_radius_m: float, polydispersity: float, owner: str) -> None:
    """Raise :class:`ConfigError` when a generated packing would exceed the sphere limit.

    Called before the generator draws anything. ``axes_m`` are the full lengths (m) along x, y, z.
    """
    from ..core.parameters import PARAMETERS

    lim = limits().max_spheres
    n = sphere_count(axes_m, sphere_radius_m, polydispersity)
    if n <= lim:
        return
    keys = ["packing.sphere_radius"] + (["granule.diameter"] if shape == "sphere" else
                                        ["granule.axis_x", "granule.axis_y", "granule.axis_z"])
    values = [sphere_radius_m] + ([axes_m[0]] if shape == "sphere" else list(axes_m))
    model = dict(zip(keys, values))

    def measure(m):
        if shape == "sphere":
            ax = (m["granule.diameter"],) * 3
        else:
            ax = (m["granule.axis_x"], m["granule.axis_y"], m["granule.axis_z"])
        return sphere_count(ax, m["packing.sphere_radius"], polydispersity)

    blamed = None
    best = 1.0
    for k in keys:
        ratio = n / max(measure({**model, k: PARAMETERS[k].default}), 1e-300)
        if ratio > best:
            blamed, best = k, ratio
    blamed = blamed or "packing.sphere_radius"
    v = model[blamed]
    way = "raise" if blamed == "packing.sphere_radius" else "lower"
    raise ConfigError(f"The '{blamed}' parameter of {owner} = {v:g} m makes about {n:.3g} fraction spheres, "
                      f"above the limit of {lim:.6g} ({Limits.variable('max_spheres')}); {way} {blamed}.")
