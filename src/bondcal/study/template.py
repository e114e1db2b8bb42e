"""The commented ``study.toml`` that ``bondcal init`` writes, from :data:`config.SCHEMA`.

Every key of the schema is written with its description, unit and default, so a user sees all
there is to set; keys whose default is "decided automatically" are written commented out, with an
example. The profiles of the paper's coated fertilizer study (:data:`PROFILE_HELP`):

* ``paper``: the paper's method, 12 (Plackett-Burman) + 5 (ascent) + 256 (4 factors x 4 levels)
  + 5 (verification) runs, full-size PSO-BP training. The ascent is derived from the study's own
  screening and target (``[ascent] method = "target"``), so it works for the user's target;
* ``paper-replay``: the same, with the paper's Table 4 steps written into ``[ascent.step]`` (a
  replay of the paper's path, which points toward the paper's own target);
* ``quick``: the paper's method with fewer runs (3 levels: 81 factorial runs, 3 candidates) and
  a smaller swarm, for a first look in minutes;
* ``fast``: the same targets, box and granule, calibrated by the sequential method (stops
  at the first run within the tolerance, at most :data:`FAST_MAX_RUNS` runs; docs/calibration.md).
* ``series``: the sequential method on three size classes of the same granule at once
  (``[[target.series]]``, :data:`SERIES`), on SYNTHETIC curves made by the engine at known
  parameters (``bondcal/data/series-example``, its ``truth.json``; docs/targets.md, "The series
  example").
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

from ..core.errors import ConfigError
from ..core.parameters import PARAMETERS
from .config import SCHEMA

#: The paper's screening ranges (Table 2), SI.
PAPER_FACTORS = {
    "bond.normal_stiffness_per_area": (6.4e9, 9.6e9),
    "bond.shear_stiffness_per_area": (1.28e10, 1.92e10),
    "bond.critical_normal_stress": (4.0e5, 6.0e5),
    "bond.critical_shear_stress": (8.0e5, 1.2e6),
    "bond.radius": (0.16e-3, 0.24e-3),
}

#: The EDEM-equivalent granule (docs/engine.md, "Fidelity to EDEM"): bonds kept in their contacts
#: as EDEM's API does, EDEM's breakage expression and global-frame stored vectors, contact radius
#: 106 %, the mean of 3 packings, and the force scale fitted to the paper's Table 2 (EDEM's loads
#: are 21 times what the same equations give on bondcal's 282-sphere granule).
EDEM_MODEL: dict[str, Any] = {
    "bond.lifecycle": "contact",
    "bond.breakage": "edem-legacy",
    "bond.rotate_stored": 0,
    "packing.contact_radius_ratio": 1.06,
    "packing.ensemble": 3,
    "granule.force_scale": 21.0,
}

#: The paper's path of steepest ascent (Table 4): step 1 at X5 = 0.18 mm and the other factors at
#: their centre, then these natural steps. Only the ``paper-replay`` profile writes it (with the
#: factorial's range exactly the bracketing steps' values): the steps point toward the
#: paper's target (more load), away from a target that needs less.
PAPER_ASCENT = {"method": "steepest", "base": {"bond.radius": 0.18e-3},
                "step": {"bond.normal_stiffness_per_area": 0.8e9, "bond.shear_stiffness_per_area": -0.16e10,
                         "bond.critical_shear_stress": 0.1e6, "bond.radius": 0.01e-3}}

#: The ascent of every other profile, derived from the study's screening and target: from the
#: centre of the box straight toward where the screening's power-law models meet the target,
#: grown while its last step is the best (docs/study.md, "The ascent").
DERIVED_ASCENT: dict[str, Any] = {"method": "target"}

#: The sequential method's budget in the fast profile (runs).
FAST_MAX_RUNS = 40

_COMMON: dict[str, dict[str, Any]] = {
    "study": {"name": "coated-fertilizer", "seed": 2021},
    "target": {"curves": ["tests/Specimen_RawData_*.csv"]},
    "model": EDEM_MODEL,
    "ascent": DERIVED_ASCENT,
}

#: bondcal's own granule (no force scale, bonds formed once): the paper's target lies outside the
#: paper's box on it, so its profile walks toward the target ('target' ascent) instead.
_OWN_PHYSICS = {
    "model": {},
    # 'target' walks straight toward where the screening models meet the targets, and may not give
    # the bonded disk a radius above the packing's largest sphere (0.275 mm)
    "ascent": {"method": "target", "base": {"bond.radius": 0.18e-3}, "step_fraction": 0.25,
               "limits": {"bond.radius": (0.05e-3, 0.27e-3)}},
}

#: Screening ranges (SI) around where the built-in model meets the paper's target: +-20 % about
#: Sn 8e11, St 1.6e12 N/m^3, sigma_c 8e6, tau_c 1.6e7 Pa, RB 0.23-0.27 mm (probes in docs/engine.md).
#: On the built-in model the paper's own ranges give loads 7x too small (README).
BUILTIN_MODEL_FACTORS = {
    "bond.normal_stiffness_per_area": (6.4e11, 9.6e11),
    "bond.shear_stiffness_per_area": (1.28e12, 1.92e12),
    "bond.critical_normal_stress": (6.4e6, 9.6e6),
    "bond.critical_shear_stress": (1.28e7, 1.92e7),
    "bond.radius": (0.23e-3, 0.27e-3),
}

#: Verification in rounds (docs/study.md, "The ascent"): the surrogate's candidates, then, while
#: no DEM-verified point is within the tolerance, as many points again from a local search about
#: the best DEM-verified point (docs/calibration.md, "Verification by a local search"). Near the
#: target the packing scatter moves a run's displacement by a few %, which neither a surrogate of
#: the factorial nor a GP of the box resolves.
_ROUNDS = {"verification": {"rounds": 3, "search": "local"}}

_QUICK_TRAINING = {
    "surrogate": {"particles": 20, "iterations": 30, "epochs": 300, "folds": 3},
    "inverse": {"candidates": 3, "starts": 10},
    "verification": {"rounds": 4, "search": "local"},
}

#: The series profile's size classes (examples/series/make_series_curves.py): name, curves (relative
#: to the study folder) and the model override of each; the paper's 3.98 mm and the ISO 565 R40/3
#: sieve openings on either side of 4.00 mm. ``d4.75`` is the held-out class of the data's
#: truth.json (calibrate on the other two, predict it).
SERIES: list[dict[str, Any]] = [
    {"name": name, "curves": [f"tests/{name}/Specimen_RawData_*.csv"], "weight": 1.0,
     "model": {"granule.diameter": d}}
    for name, d in (("d3.35", 3.35e-3), ("d3.98", 3.98e-3), ("d4.75", 4.75e-3))
]

#: The engine's contact threshold on the EDEM-equivalent granule (N): 0.05 N x its force scale
#: (docs/features.md). The series example's curves come from that engine, so their targets use it.
EDEM_CONTACT_THRESHOLD_N = 0.05 * EDEM_MODEL["granule.force_scale"]

#: The packaged data folder (under bondcal/data) each profile's ``bondcal init`` copies.
PROFILE_DATA = {"series": "series-example"}
_DEFAULT_DATA = "coated-fertilizer"

PROFILES: dict[str, dict[str, dict[str, Any]]] = {
    # the paper's workflow and run counts on the EDEM-equivalent granule, the ascent derived
    "paper": _ROUNDS,
    # the paper's own Table 4 steps (a replay of its path) and its 5 verified candidates
    "paper-replay": {"ascent": {**PAPER_ASCENT, "min_span": 0.0}},
    # the same model under its own name
    "edem": _ROUNDS,
    # the paper's workflow with 3 factorial levels and a smaller swarm: the demo
    "quick": {"factorial": {"levels": 3}, **_QUICK_TRAINING},
    # bondcal's own granule, screened where it can meet the paper's target; 5 levels so that two
    # significant factors still give the surrogate 25 runs
    "reach": {**_OWN_PHYSICS, "factors": BUILTIN_MODEL_FACTORS, "ascent": {**_OWN_PHYSICS["ascent"], "base": {}, "step": {}},
              "factorial": {"levels": 5}, **_QUICK_TRAINING},
    # the paper's box and granule, calibrated by the sequential method (docs/calibration.md): it
    # stops at the first run within the tolerance or at FAST_MAX_RUNS runs, without the stall
    # rule, which the packing scatter of the paper's target trips early
    "fast": {"calibration": {"method": "sequential"}, "sequential": {"max_runs": FAST_MAX_RUNS, "stall_runs": 0}},
    # three size classes in one sequential calibration, on the SYNTHETIC engine-made series data
    "series": {"study": {"name": "coated-fertilizer-series"},
               "target": {"curves": None, "contact_threshold_N": EDEM_CONTACT_THRESHOLD_N, "series": SERIES},
               "calibration": {"method": "sequential"}, "sequential": {"max_runs": FAST_MAX_RUNS, "stall_runs": 0}},
}

#: One line per profile for ``bondcal init --help``.
PROFILE_HELP = {
    "paper": "the paper's method and run counts (12 + 5 + 256 + 5), the ascent derived from your target (default)",
    "paper-replay": "the paper's method with the paper's own Table 4 ascent steps (a replay of its path)",
    "edem": "the same as paper, under the name of the EDEM-equivalent granule",
    "quick": "the paper's method with fewer runs (3 factorial levels, a smaller swarm): the demo",
    "reach": "the quick workflow on bondcal's own granule, screened where it can meet the paper's target",
    "fast": f"sequential calibration in the paper's box (at most {FAST_MAX_RUNS} runs) with 95 %% intervals",
    "series": "sequential calibration on three size classes (3.35, 3.98, 4.75 mm) of SYNTHETIC engine-made curves",
}

#: Examples shown (commented out) for keys decided automatically.
_EXAMPLES = {
    ("target", "crushing_displacement_m"): 0.450e-3,
    ("target", "crushing_load_N"): 58.668,
    ("screening", "significant_factors"): ["bond.normal_stiffness_per_area", "bond.shear_stiffness_per_area",
                                           "bond.critical_shear_stress", "bond.radius"],
    ("surrogate", "model"): "pso-bp",
    ("surrogate", "hidden"): 8,
    ("verification", "candidates"): 3,
    ("verification", "best"): 1,
    ("executor", "workers"): 2,
    ("executor", "chunk_size"): 4,
}


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        return f"{v:.6g}" if ("e" in f"{v:.6g}" or "." in f"{v:.6g}") else f"{v:.6g}.0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    raise TypeError(v)


def _unit(key) -> str:
    return f" [{key.unit}]" if key.unit else ""


def _series_tables(series: list[dict[str, Any]]) -> list[str]:
    """The ``[[target.series]]`` tables (lines) of ``series``; none for a single-target study."""
    if not series:
        return []
    out = ["# [[target.series]]: one measured series each (its name, its curves and its weight in the",
           "# error), [target.series.model]: what differs from [model] for it; [target] has no curves then.",
           ""]
    for sr in series:
        out += ["[[target.series]]", f"name = {_toml(sr['name'])}", f"curves = {_toml(sr['curves'])}",
                f"weight = {_toml(sr.get('weight', 1.0))}", "[target.series.model]"]
        for k, v in sr.get("model", {}).items():
            out.append(f"{json.dumps(k)} = {_toml(v)}  # {PARAMETERS[k].unit}")
        out.append("")
    return out


def render(profile: str = "paper") -> str:
    """The commented study.toml of ``profile`` (a key of :data:`PROFILES`)."""
    if profile not in PROFILES:
        from ..core.errors import unknown_key

        raise unknown_key(profile, PROFILES, "--profile")
    values: dict[str, dict[str, Any]] = {s: dict(v) for s, v in _COMMON.items()}
    for s, kv in PROFILES[profile].items():
        if s == "model":
            values["model"] = dict(kv)
        else:
            values.setdefault(s, {}).update(kv)
    values["study"]["profile"] = profile
    out = [
        f"# bondcal study: the paper's coated fertilizer (Du et al. 2021), profile '{profile}'.",
        "# Written by `bondcal init`; edit freely. All values are SI (m, N, Pa, N/m^3, kg/m^3, s).",
        "# Every key is listed with its unit and default; a commented key is decided automatically",
        "# (the decision is logged in log.jsonl and shown in the report) until you set it.",
        "# Run:   bondcal run study.toml        Status: bondcal status .       Docs: docs/study.md",
        "",
    ]
    if values["target"].get("series"):
        out[0] = f"# bondcal study: the paper's coated fertilizer in three size classes, profile '{profile}'."
        out[-1:] = ["# The curves in tests/d*/ are SYNTHETIC: made by the built-in engine at the known parameters",
                    "# of truth.json (examples/series/make_series_curves.py; docs/targets.md, 'The series example').",
                    "# Held-out check: calibrate on d3.35 and d3.98 only, then predict d4.75.", ""]
    for section, keys in SCHEMA.items():
        out.append(f"[{section}]")
        if section == "engine":
            out.append("# builtin: the DEM of bondcal; analytic: a closed-form TEST engine (not physics);")
            out.append("# external / command / yade: see docs/engines.md. Other keys here are the engine's options.")
        for name, key in keys.items():
            if section == "ascent" and name in ("base", "factorial_range", "step", "limits"):
                continue  # written as sub-tables below
            if key.kind == "table" or (section, name) == ("target", "series"):
                continue  # sub-tables are written after the section's keys
            v = values.get(section, {}).get(name, key.default)
            doc = f"# {key.doc}{_unit(key)}"
            if key.choices:
                doc += f"; one of {', '.join(key.choices)}"
            if key.default is not None and v != key.default:
                doc += f" (default {_toml(key.default)})"
            out.append(doc)
            if v is None:
                ex = _EXAMPLES.get((section, name))
                out.append(f"# {name} = {_toml(ex)}" if ex is not None else f"# {name} =")
            else:
                out.append(f"{name} = {_toml(v)}")
        if section == "target":
            out += ["", "# options of the curve reader (docs/targets.md), e.g. displacement_unit = \"mm\"",
                    "[target.reader]", ""]
            out += _series_tables(values["target"].get("series") or [])
            continue
        if section == "surrogate":
            out += ["", "# further surrogate options (docs/surrogate.md), e.g. trainer = \"gd\"", "# [surrogate.options]"]
        if section == "ascent":
            base = values["ascent"].get("base") or {}
            out += ["", "# step 1 of the path for the moving factors [SI] (default: the centre of the screening range)",
                    "[ascent.base]"]
            out += [f"{json.dumps(k)} = {_toml(v)}  # {PARAMETERS[k].unit}" for k, v in base.items()]
            step = values["ascent"].get("step") or {}
            out += ["", "# override: the natural step of each moving factor, SI, signed (default: from the ANOVA",
                    "# effects, step_fraction for the largest); the paper's Table 4 steps:"]
            if step:
                out += ["[ascent.step]"] + [f"{json.dumps(k)} = {_toml(v)}  # {PARAMETERS[k].unit}"
                                            for k, v in step.items()]
            else:
                out += ["# [ascent.step]", "# \"bond.normal_stiffness_per_area\" = 0.8e9",
                        "# \"bond.shear_stiffness_per_area\" = -0.16e10", "# \"bond.critical_shear_stress\" = 0.1e6",
                        "# \"bond.radius\" = 0.01e-3"]
            limits = values["ascent"].get("limits") or {}
            out += ["", "# method = 'target': natural bounds the path may not leave, factor -> [low, high] SI"]
            if limits:
                out += ["[ascent.limits]"] + [f"{json.dumps(k)} = {_toml(list(v))}  # {PARAMETERS[k].unit}"
                                              for k, v in limits.items()]
            else:
                out += ["# [ascent.limits]", "# \"bond.radius\" = [0.05e-3, 0.27e-3]"]
            out += ["", "# override: the factorial's range, factor -> [low, high] SI (default: chosen from the steps)",
                    "# [ascent.factorial_range]",
                    "# \"bond.radius\" = [0.18e-3, 0.21e-3]"]
        if section == "study":
            model = values.get("model") or {}
            out += ["", "# [model]: fixed values of any model parameter (defaults: the paper's Table 1 and",
                    "# bondcal's own granule; `bondcal simulate --help` lists every key)"]
            if model == EDEM_MODEL:
                out += ["# The EDEM-equivalent granule (docs/engine.md, 'Fidelity to EDEM'): bonds kept in their",
                        "# contacts as EDEM does, EDEM's breakage and stored vectors, contact radius 106 %, the mean",
                        "# of 3 packings, and the force scale fitted to the paper's EDEM runs (Table 2)."]
            out.append("[model]")
            for k, v in model.items():
                p = PARAMETERS[k]
                out.append(f"{json.dumps(k)} = {_toml(v)}" + (f"  # {p.unit}" if p.unit not in ("", "-") else ""))
            for k in ("granule.diameter", "particle.shear_modulus", "loading.platen_speed", "packing.sphere_radius"):
                p = PARAMETERS[k]
                out.append(f"# {json.dumps(k)} = {_toml(p.default)}  # {p.unit}: {p.description}")
            factors = values.get("factors", PAPER_FACTORS)
            out += ["", "# [factors.KEY]: the screening range (low, high) of each factor, SI "
                    + ("(paper Table 2)" if factors is PAPER_FACTORS else
                       "(around where the built-in model meets the paper's target; the paper's Table 2 "
                       "ranges give loads 7x too small on it, see README)")]
            for k, (lo, hi) in factors.items():
                p = PARAMETERS[k]
                out += [f"[factors.{json.dumps(k)}]  # {p.description}", f"low = {_toml(lo)}  # {p.unit}",
                        f"high = {_toml(hi)}  # {p.unit}"]
        out.append("")
    return "\n".join(out)


def example_curves(profile: str = "paper") -> list[Path]:
    """The packaged example tester curves of ``profile`` (SYNTHETIC; see examples/coated-fertilizer
    and examples/series), in the order of their specimen numbers within each folder."""
    root = resources.files("bondcal") / "data" / PROFILE_DATA.get(profile, _DEFAULT_DATA)
    try:
        curves = [Path(str(p)) for p in _walk(root / "tests") if p.name.endswith(".csv")]
    except FileNotFoundError:
        return []
    return sorted(curves, key=lambda p: (str(p.parent), int("".join(c for c in p.stem if c.isdigit()) or 0)))


def mixed_examples(paths, label=str) -> str:
    """One warning ("" if none) when some, not all, of the tester files ``paths`` are copies of
    ``bondcal init``'s SYNTHETIC example curves (the same bytes as a packaged one, of any profile):
    a glob widened to a user's own files beside them (``tests/*.csv``) averaged the paper's
    granule into the user's target. ``label(path)`` names a file in the line."""
    import hashlib

    def digest(path) -> str:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()

    examples = [q for profile in ("paper", "series") for q in example_curves(profile)]
    sizes = {q.stat().st_size for q in examples}
    known = {digest(q) for q in examples}
    try:
        hits = [p for p in paths if Path(p).stat().st_size in sizes and digest(p) in known]
    except OSError:
        return ""  # the reader names an unreadable file itself
    if not hits or len(hits) == len(paths):
        return ""
    shown = ", ".join(label(p) for p in hits[:3]) + (", ..." if len(hits) > 3 else "")
    return (f"{len(hits)} of the {len(paths)} files are bondcal init's SYNTHETIC example curves of the paper's "
            f"granule ({shown}), read beside {len(paths) - len(hits)} others into one target: delete them or "
            f"narrow the pattern to your own files (docs/study.md, 'Your own granule').")


def _walk(folder) -> list:
    """Every file under ``folder`` (a resources traversable), depth first."""
    out = []
    for p in folder.iterdir():
        out += _walk(p) if p.is_dir() else [p]
    return out


def _example_files(profile: str) -> list[tuple[Path, Path]]:
    """(source, path relative to the study folder) of each file ``bondcal init`` copies for ``profile``:
    the curves under ``tests/`` and, where the data has one, its ``truth.json``."""
    root = Path(str(resources.files("bondcal") / "data" / PROFILE_DATA.get(profile, _DEFAULT_DATA)))
    files = [(p, p.relative_to(root)) for p in example_curves(profile)]
    truth = root / "truth.json"
    return files + ([(truth, Path("truth.json"))] if files and truth.is_file() else [])


def _refuse_link(path: Path, top: Path) -> None:
    """Raise :class:`ConfigError` when ``path`` or a folder between it and ``top`` is a symbolic link."""
    for q in (path, *path.parents):
        if q == top:
            return
        if q.is_symlink():
            raise ConfigError(f"{q}: is a symbolic link inside the study folder; bondcal init does not write "
                              f"through it. Remove it, or choose another folder.")


def _refuse_foreign(path: Path) -> None:
    """Raise :class:`ConfigError` when ``path`` exists and is not one of bondcal's example files
    (they say SYNTHETIC near their top): a lab's own export may carry the same name (Bluehill
    writes ``Specimen_RawData_1.csv``), and ``init`` must never replace a measurement, not even
    with ``--force`` (which is about ``study.toml``)."""
    if not path.exists():
        return
    if not path.is_file():
        raise ConfigError(f"{path}: exists and is not a file; bondcal init would write an example curve there. "
                          "Move it, or choose another folder.")
    try:
        with path.open("rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read it to check that it is an example file ({exc.strerror or exc}).") from None
    if b"SYNTHETIC" not in head:
        raise ConfigError(f"{path}: exists and is not one of bondcal's example curves (no SYNTHETIC mark); "
                          "bondcal init would overwrite it, so nothing is written. Move your file, or "
                          "choose another folder (point [target] curves at your own files).")


def write_study(directory: str | Path, profile: str = "paper", force: bool = False) -> Path:
    """Write ``study.toml`` and the profile's example curves (``tests/``) into ``directory``.

    Returns the config path.

    Raises
    ------
    ConfigError
        The folder already holds a study.toml or a store and ``force`` is False, holds a file
        where an example curve goes that is not one (whatever ``force``), cannot be written, or holds a symbolic link where a file is written (``study.toml``, ``tests/`` or a
        curve in it): writing through it would create or overwrite a file outside the folder (a
        study folder from someone else), so nothing is written.
    """
    d = Path(directory)
    text = render(profile)
    cfg = d / "study.toml"
    for_links = [cfg] + [d / rel for _, rel in _example_files(profile)]
    for target in for_links:
        _refuse_link(target, d)
    if not force:
        for existing in (cfg, d / "store.sqlite"):
            if existing.exists():
                raise ConfigError(f"{existing} already exists; use --force to overwrite the config "
                                  f"(stored runs are kept), or choose another folder.")
    files = _example_files(profile)
    if not files:
        data = PROFILE_DATA.get(profile, _DEFAULT_DATA)
        raise ConfigError(f"the packaged example curves are missing (bondcal/data/{data}/tests); reinstall bondcal.")
    for _, rel in files:
        _refuse_foreign(d / rel)
    try:
        for src, rel in files:
            (d / rel).parent.mkdir(parents=True, exist_ok=True)
            (d / rel).write_bytes(src.read_bytes())
        cfg.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{d}: cannot write the study ({exc.strerror or exc}).") from None
    return cfg
