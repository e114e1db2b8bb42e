"""The paper's settings on a user's own granule: warnings before a study simulates.

The ``bondcal init`` profiles are written for the paper's granule (a 3.98 mm sphere of 0.25 mm
fraction spheres). Three of their settings belong to that granule, and are wrong in silence on
another one (docs/study.md, "Your own granule"):

* ``granule.force_scale = 21`` was fitted to EDEM's loads on the paper's granule
  (docs/engine.md, "Fidelity to EDEM"); for another size or resolution it is not known to hold;
* the curves are read from ``[target] contact_threshold_N = 0.05`` N and the engine counts from
  0.05 N x the force scale (1.05 N): fitted so on the paper's granule, a wrong target on another;
* the screening box of ``bond.radius`` (0.16-0.24 mm) is absolute: with smaller fraction spheres
  it lies above the largest sphere, where every bonded disk overlaps its neighbours' (the engine
  allows it, as EDEM does, and noted it in each run's diagnostics only).

Each is one warning line on stderr and in ``log.jsonl`` when the study's first campaign starts,
never an error: a user may mean any of them. So is a ``[model]`` value of a key that is also in
``[factors]`` (:func:`factor_in_model_warning`): every run takes the design's value of a factor.
"""

from __future__ import annotations

import math
import sys
from typing import TYPE_CHECKING, Any

from ..core.parameters import PARAMETERS
from ..dem.budget import largest_sphere

if TYPE_CHECKING:
    from .config import StudyConfig
    from .events import EventLog

#: The model keys that make a granule (its outer shape and its fraction spheres): at their
#: defaults they are the paper's granule, the one ``granule.force_scale = 21`` was fitted on.
GRANULE_KEYS = ("granule.shape", "granule.diameter", "granule.axis_x", "granule.axis_y", "granule.axis_z",
                "packing.sphere_radius", "packing.polydispersity", "packing.file")


def _mm(value_m: float) -> str:
    return f"{value_m * 1e3:.4g} mm"


def _shown(key: str, value: Any) -> str:
    if isinstance(value, str):
        return repr(value) if value else "unset"
    return _mm(float(value)) if PARAMETERS[key].unit == "m" else f"{value:g}"


def other_granule(model: dict[str, Any]) -> list[str]:
    """How ``model``'s granule differs from the paper's: ``"key = value, not the paper's value"``
    for each key of :data:`GRANULE_KEYS` it reads (the diameter of a sphere, the axes of an
    ellipsoid) that is not at its default (relative 1e-9); empty for the paper's granule."""
    skip = ("granule.axis_x", "granule.axis_y", "granule.axis_z") if model["granule.shape"] == "sphere" \
        else ("granule.diameter",)
    out = []
    for key in GRANULE_KEYS:
        value, paper = model[key], PARAMETERS[key].default
        if key in skip or value == paper:
            continue
        if isinstance(value, str) or isinstance(paper, str) or not math.isclose(float(value), float(paper), rel_tol=1e-9):
            out.append(f"{key} = {_shown(key, value)}, not {_shown(key, paper)}")
    return out


def force_scale_warning(model: dict[str, Any], owner: str) -> str:
    """The warning ("" if none) for a force scale other than 1 on a granule that is not the
    paper's: the factor was fitted there only."""
    scale = float(model["granule.force_scale"])
    other = other_granule(model)
    if scale == 1.0 or not other:
        return ""
    return (f"{owner}: granule.force_scale = {scale:g} was fitted to EDEM's loads on the paper's granule "
            f"(docs/engine.md, 'Fidelity to EDEM'), and this granule is another ({'; '.join(other)}): the "
            f"factor is not known to hold for it: check what this model calibrates with a few runs of your EDEM "
            f"(the external engine) before carrying it there, or set granule.force_scale = 1 for bondcal's own "
            f"physics (docs/study.md, 'Your own granule').")


def disk_above_spheres(model: dict[str, Any], radius_m: float) -> bool:
    """Whether ``bond.radius = radius_m`` gives bonded disks wider than the largest sphere of the
    packing (:func:`largest_sphere`; ``packing.bond_radius_reference`` applied)."""
    from ..dem.compression import bond_radius_of

    r_max = largest_sphere(model)
    return r_max is not None and bond_radius_of({**model, "bond.radius": float(radius_m)}) > r_max * (1.0 + 1e-12)


def bond_radius_box_warning(model: dict[str, Any], factors: dict[str, tuple[float, float]], owner: str) -> str:
    """The warning ("" if none) for a ``bond.radius`` screening range whose high end lies above the
    largest sphere a generated packing can hold (``packing.sphere_radius x (1 +
    packing.polydispersity)``), with the same range scaled to the packing's spheres."""
    if "bond.radius" not in factors or not disk_above_spheres(model, factors["bond.radius"][1]):
        return ""
    from ..dem.compression import bond_radius_of

    lo, hi = factors["bond.radius"]
    r, r_max = float(model["packing.sphere_radius"]), largest_sphere(model)
    disk = bond_radius_of({**model, "bond.radius": hi})
    scaled = "" if disk == hi else f" (a disk of {_mm(disk)} by packing.bond_radius_reference)"
    line = (f"{owner} [factors.\"bond.radius\"]: high = {_mm(hi)}{scaled} is above the packing's largest sphere "
            f"({_mm(r_max)} = packing.sphere_radius {_mm(r)} x (1 + packing.polydispersity)): there the bonded "
            f"disks are wider than the spheres they join and overlap their neighbours' (allowed, as in EDEM).")
    if scaled:  # the range is relative to the spheres already
        return line
    paper = PARAMETERS["packing.sphere_radius"].default
    return (f"{line} The range {_mm(lo)} to {_mm(hi)} is {lo / paper:.3g} to {hi / paper:.3g} of the paper's "
            f"{_mm(paper)} spheres; on these spheres the same fractions are {_mm(lo * r / paper)} to "
            f"{_mm(hi * r / paper)} (docs/study.md, 'Your own granule').")


def contact_threshold_warning(config: "StudyConfig") -> str:
    """The warning ("" if none) for measured curves read from another first-contact force than the
    engine's runs, on a granule that is not the paper's.

    The built-in engine counts travel from 0.05 N x ``granule.force_scale`` (1.05 N in the
    profiles), the curves from ``[target] contact_threshold_N`` (0.05 N in the profiles): on the
    paper's granule that pairing is the one the force scale and the contact radius were fitted
    with; on another, the measured displacement holds the toe between the two forces and the
    model's does not (a 2.5 mm prill at 17 N: 0.215 mm against 0.184 mm from 1.05 N, 17 %)."""
    from .run_features import detector

    t = config["target"]
    if config.target_values() is not None or t["toe_compensation"] or not other_granule(config.model):
        return ""
    engine = detector(config.engine_name, config.engine_options, config.model)["contact_threshold_N"]
    if math.isclose(float(t["contact_threshold_N"]), engine, rel_tol=1e-9):
        return ""
    return (f"{config.path} [target] contact_threshold_N = {t['contact_threshold_N']:g} N: the measured curves' "
            f"travel counts from {t['contact_threshold_N']:g} N and the {config.engine_name} engine's runs' from "
            f"{engine:g} N (0.05 N x granule.force_scale for the built-in engine), so on this granule, which is "
            f"not the paper's, the target displacement holds the travel between the two forces and the model's "
            f"does not; set contact_threshold_N = {engine:g} to count both from the same force (docs/study.md, "
            f"'Your own granule').")


def reach_caveat(model: dict[str, Any], diagnosis: Any) -> str:
    """A sentence for the out-of-reach line ("" if none) when it suggests a ``bond.radius`` above
    the packing's largest sphere: the fitted power law knows no spheres, and on the paper's box a
    load 6 times the box's asked for disks twice the spheres' radius.

    Parameters
    ----------
    model : dict
        The study's base model (empty when its config is unusable: no sentence).
    diagnosis : dict or None
        ``uncertainty.json``'s ``diagnosis`` (:meth:`bondcal.inference.reach.ReachDiagnosis.to_dict`).
    """
    if not (model and isinstance(diagnosis, dict) and diagnosis.get("factor") == "bond.radius"
            and diagnosis.get("direction") == "raise"):
        return ""
    value = diagnosis.get("suggested_value")
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0 \
            or not disk_above_spheres(model, value):
        return ""
    return (f" That bond radius is above the packing's largest sphere ({_mm(largest_sphere(model))}), where the bonded disks "
            f"overlap their neighbours' (allowed, as in EDEM): to keep the disks within the spheres, widen the "
            f"other factors' bounds or use larger fraction spheres (packing.sphere_radius; docs/study.md, "
            f"'Your own granule').")


def ascent_sentence(model: dict[str, Any], meeting: dict[str, float], limits: dict[str, Any]) -> str:
    """A sentence for the ascent's outside-the-box line ("" if none) when the screening models meet
    the targets at a ``bond.radius`` above the packing's largest sphere and ``[ascent.limits]``
    does not bound it: the path walks there."""
    value = (meeting or {}).get("bond.radius")
    if value is None or "bond.radius" in (limits or {}) or not disk_above_spheres(model, value):
        return ""
    return (f" Its bond.radius there is above the packing's largest sphere ({_mm(largest_sphere(model))}), "
            f"where the bonded disks overlap their neighbours'; to keep the path below it, set [ascent.limits] "
            f"\"bond.radius\" = [low, {largest_sphere(model):.4g}] (docs/study.md, 'Your own granule').")


def factor_in_model_warning(config: "StudyConfig") -> str:
    """The warning ("" if none) for ``[model]`` values of keys that are also factors: the design
    (or the ascent's held value) sets a factor in every run, so the ``[model]`` value is used by
    none; it was ignored without a word (``"bond.radius" = 3e-4`` read as the granule's radius)."""
    both = [k for k in config.model_overrides if k in config.factors]
    if not both:
        return ""
    said = ", ".join(f'"{k}" = {config.model_overrides[k]!r} ([factors."{k}"] {config.factors[k][0]:.4g} to '
                     f'{config.factors[k][1]:.4g})' for k in both)
    return (f"{config.path} [model] {said}: {'a factor' if len(both) == 1 else 'factors'}, whose value in every "
            f"run is the design's; the [model] value is not used. Remove it from [model], or the factor from [factors].")


def granule_warnings(config: "StudyConfig") -> list[str]:
    """The warning lines of the study's ``[model]`` granule and ``[factors]`` box (empty if none).

    A test series' own granule is not checked: a size ladder at one force scale is what a series
    study asks the calibration to test (docs/series.md)."""
    owner = str(config.path)
    lines = [force_scale_warning(config.model, f"{owner} [model]"),
             bond_radius_box_warning(config.model, config.factors, owner), contact_threshold_warning(config),
             factor_in_model_warning(config)]
    return [line for line in lines if line]


def warn_granule(config: "StudyConfig", events: "EventLog") -> None:
    """Write each of :func:`granule_warnings` on stderr (``bondcal: warning: ...``) and in
    ``log.jsonl``."""
    for line in granule_warnings(config):
        events.write("warning", text=line)
        print(f"bondcal: warning: {line}", file=sys.stderr, flush=True)
