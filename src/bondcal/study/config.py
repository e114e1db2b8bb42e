"""The study config: a TOML file, its schema, and its validation.

Every key of the schema is declared once in :data:`SCHEMA` with its type, default, unit and a
one-line description; validation and the commented ``study.toml`` that ``bondcal init`` writes
both come from that table, so they cannot drift apart. Validation happens up front, before any
simulation: an unknown key (with the nearest valid name), a wrong type, a value out of range or a
factor range with ``low >= high`` raises one :class:`~bondcal.core.errors.ConfigError` naming the file,
the key and the value.

Sections (all values SI):

``[study]``          name, seed, profile
``[target]``         either the measured values, or tester curve files + reader options
``[model]``          any parameter key of :mod:`bondcal.core.parameters` (the fixed values)
``[factors.KEY]``    ``low``/``high`` screening range of each factor (``[factors."bond.radius"]``
                     or the nested form ``[factors.bond.radius]``)
``[screening]``      Plackett-Burman runs, significance level, override ``significant_factors``
``[ascent]``         number of steps, step size, override ``factorial_range``
``[factorial]``      levels per factor
``[surrogate]``      network and PSO settings, baselines, override ``model``
``[inverse]``        weights, number of candidates, starts
``[verification]``   how many candidates to simulate
``[calibration]``    method (``paper`` or ``sequential``), tolerance, target spread of the posterior
``[sequential]``     budget, start design, batch size of the sequential method
``[engine]``         ``name`` + the engine's own options (their names checked here, their values by the engine)
``[executor]``       ``name`` (local, dask, dask://HOST:PORT), workers, chunk size
``[advise]``         ``bondcal advise``'s candidate tests (``[[advise.candidate]]``: ``name`` and a
                     ``model`` table of overrides) and its coded ``step``; read by no stage
"""

from __future__ import annotations

import math
import re
import unicodedata
from collections.abc import Collection
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..core.errors import ConfigError, check_number, unknown_key
from ..core.io import flatten
from ..core.model import Model
from ..core.parameters import PARAMETERS, RESPONSES
from ..core.results import implausible_crushing
from ..doe.designs import MAX_FACTOR_MAGNITUDE, Factor
from ..doe.objective import normalise_weights
from ..doe.registry import DESIGNS
from ..engines import ENGINES, engine_class
from ..engines.base import check_model_keys, check_options
from ..engines.process import relative_path
from ..surrogate.registry import SURROGATES
from .series import NAME, NAME_RULE, clash_line, name_clash


@dataclass(frozen=True)
class Key:
    """One config key: kind, default, unit, description and range.

    ``kind``: "int", "float", "str", "bool", "list[str]", "list[float]", "table" (free-form,
    validated by the component that uses it) or "range-table" (factor -> [low, high]).
    ``default`` None means "not set" (optional, or decided automatically). ``limit``: the limit of
    :mod:`bondcal.limits` an int key is a count under (every int is one: runs, steps, epochs...;
    None for the seed, which has its range). ``choices``: the allowed values of a "str" key, a tuple
    or a registry (:class:`bondcal.core.registry.Registry`: its names when the file is read, so a
    kind registered later is allowed). ``hash_default`` False: a key added after study folders
    existed; while it holds its default it is left out of the stages' inputs hashes
    (:meth:`StudyConfig.select`), so those folders stay done.
    """

    kind: str
    default: Any
    doc: str
    unit: str = ""
    lo: float = -math.inf
    hi: float = math.inf
    lo_closed: bool = True
    hi_closed: bool = False
    choices: Collection[str] = ()
    limit: str | None = "max_runs"
    hash_default: bool = True


def _positive_int(default, doc, unit="", lo=1, limit="max_runs"):
    return Key("int", default, doc, unit, lo=lo, limit=limit)


SCHEMA: dict[str, dict[str, Key]] = {
    "study": {
        "name": Key("str", "study", "name shown in the report"),
        "seed": Key("int", 1, "seed of every random choice (designs, data split, PSO, inverse starts)", lo=0,
                    hi=2**32 - 1, hi_closed=True, limit=None),
        "profile": Key("str", "paper", "profile the file was written from (informative)", choices=("quick", "paper", "paper-replay", "edem", "reach", "fast", "series", "custom")),
    },
    "target": {
        "crushing_displacement_m": Key("float", None, "measured crushing displacement (give the values, or curves)", "m", lo=0, lo_closed=False),
        "crushing_load_N": Key("float", None, "measured crushing load (give the values, or curves)", "N", lo=0, lo_closed=False),
        "curves": Key("curve-list", None, "tester curve files (paths relative to the study folder; globs allowed; or { files = ..., reader options })"),
        "drop_fraction": Key("float", 0.3, "crushing = peak before the force drops by this fraction", "", lo=0, hi=1, lo_closed=False, hi_closed=False),
        "contact_threshold_N": Key("float", 0.05, "force that marks first contact", "N", lo=0, lo_closed=False, hi=1e7, hi_closed=True),
        "noise_floor_N": Key("float", None, "override: the load cell's noise floor (default: estimated from each curve)", "N", lo=0, hi=1e7, hi_closed=True),
        "noise_factor": Key("float", 5.0, "a rise or drop counts when it exceeds this many noise floors", "", lo=0, lo_closed=False, hi=1e3, hi_closed=True),
        "sustain_samples": _positive_int(3, "samples a rise or drop must hold to count"),
        "toe_compensation": Key("bool", False, "measure travel from where the straight part of the loading curve meets zero force (ASTM D695), not from first contact"),
        "tare": Key("bool", False, "subtract each curve's force before it rises, as a tester's tare does (an untared load cell; off: a preload may be deliberate; an offset is warned of either way)", hash_default=False),
        "reader": Key("table", {}, "options of the curve reader (columns, units, delimiter...): see docs/targets.md"),
        "features": Key("list[str]", list(RESPONSES), "curve features the calibration fits (docs/features.md); beyond the crushing point they need curves", hash_default=False),
    },
    "screening": {
        "design": Key("str", "pb", "design of the screening: 'pb' (Plackett-Burman, the paper's) or another kind of `bondcal design` (lhs, sobol: 'runs' points, drawn with seed 0; factorial: 4 levels; ccd, bbd: their own runs); the ANOVA fits its first-order model to any of them", choices=DESIGNS, hash_default=False),
        "runs": _positive_int(12, "Plackett-Burman runs (a multiple of 4 greater than the number of factors)", lo=4),
        "alpha": Key("float", 0.05, "significance level of the ANOVA", "", lo=0, hi=1, lo_closed=False, hi_closed=False),
        "significant_factors": Key("list[str]", None, "override: the factors carried on (default: chosen by the ANOVA)"),
    },
    "ascent": {
        "steps": _positive_int(5, "steps along the path of steepest ascent", lo=2),
        "method": Key("str", "steepest", "path: 'steepest' (the paper's steepest ascent of the eq. 7 error) or 'target' (straight toward where the screening models meet the targets, for targets far outside the screening box)", choices=("steepest", "target")),
        "scale": Key("str", "log", "method = 'target': fit the screening models to ln Y in geometrically coded factors (power laws, 'log') or to Y ('linear')", choices=("log", "linear")),
        "max_steps": _positive_int(13, "method = 'target': the path grows while its last step is the best, up to this many steps", lo=2),
        "reach": Key("float", 1.25, "method = 'target': the last step lies this many times as far as the predicted target point", "", lo=0, lo_closed=False, hi=100, hi_closed=True),
        "limits": Key("range-table", None, "method = 'target': factor -> [low, high] SI the path may not leave"),
        "base": Key("point-table", None, "factor -> value (SI) of step 1 for the moving factors (default: the centre of the screening range)"),
        "step": Key("step-table", None, "override: natural step per moving factor, SI, signed (the paper's Table 4: X1 +0.8e9, X2 -0.16e10, X4 +0.1e6, X5 +0.01e-3)"),
        "step_fraction": Key("float", 0.25, "step as a fraction of each factor's half-range (coded units) for the factor with the largest effect", "", lo=0, lo_closed=False, hi=100, hi_closed=True),
        "factorial_range": Key("range-table", None, "override: factor -> [low, high] of the full factorial (default: the steps bracketing the target)"),
        "min_span": Key("float", 0.5, "least width of the factorial's range of each moving factor, as a fraction of its screening range (HIGH - LOW): narrower bracketing steps are widened to it about the best step, since a range narrower than the packing scatter leaves the surrogate fitting noise (0: the steps as they are)", "", lo=0, hi=10, hi_closed=True),
    },
    "factorial": {
        "levels": _positive_int(4, "levels of each factor in the full factorial", lo=2),
    },
    "surrogate": {
        "model": Key("str", None, "override: surrogate used for the inverse (default: the best in cross-validation)", choices=SURROGATES),
        "baselines": Key("list[str]", ["bp", "gp", "rsm"], "surrogates compared with PSO-BP (bp: network without PSO, gp: Kriging, rsm: quadratic response surface)"),
        "folds": _positive_int(5, "folds of the cross-validation that compares the surrogates", lo=2),
        "split": Key("list[float]", [0.70, 0.15, 0.15], "training / validation / test fractions"),
        "hidden": Key("int", None, "hidden neurons of PSO-BP (default: chosen from j = sqrt(i + k) + z, z in 1..10, by validation error)", lo=1, limit="max_hidden"),
        "particles": _positive_int(30, "PSO swarm size"),
        "iterations": _positive_int(100, "PSO iterations"),
        "epochs": _positive_int(1000, "back-propagation epochs (early stopping after 6 validation failures)"),
        "options": Key("table", {}, "further options of the surrogate (see docs/surrogate.md)"),
    },
    "inverse": {
        "weights": Key("list[float]", [0.5, 0.5], "weights of the relative errors of displacement and load (paper eq. 7)"),
        "candidates": _positive_int(5, "distinct parameter sets returned"),
        "starts": _positive_int(20, "starts of the local search on the surrogate"),
    },
    "verification": {
        "candidates": Key("int", None, "candidates simulated (default: all of [inverse] candidates); also the points of each later round", lo=1),
        "rounds": _positive_int(1, "rounds of verification: while no DEM-verified point is within [calibration] tolerance, [verification] search proposes as many points again, up to this many rounds in all (1: the paper's candidates only)"),
        "best": Key("int", None, "override: the candidate (1-based) taken as the calibrated set", lo=1),
        "search": Key("str", "gp", "rounds 2 and later: 'gp', points of expected improvement of a GP of every run in the factorial's box; 'local', a trust region about the best DEM-verified point (a local linear model of ln Y through it, slopes from its nearest runs; the minimum-norm step to the targets and points along the model's null space; docs/calibration.md)", choices=("gp", "local"), hash_default=False),
        "radius": Key("float", 0.08, "search = 'local': start trust radius, a fraction of the factorial box's side in coded (log-scaled) units; x1.5 after a round that improves, x0.5 after one that does not", "", lo=0, hi=1, lo_closed=False, hi_closed=True, hash_default=False),
    },
    "calibration": {
        "method": Key("str", "paper", "'paper': the paper's workflow (screening, ascent, factorial, surrogate, inverse, verification); 'sequential': a Gaussian process proposes batches of runs in the [factors] box until one is within the tolerance (docs/calibration.md)", choices=("paper", "sequential")),
        "tolerance": Key("float", 0.01, "eq. 7 error (fraction: 0.01 is 1 %) a verified run must reach: the sequential method stops there, and above it `bondcal run` says the target is out of reach (exit status 4)", "", lo=0, hi=1, lo_closed=False, hi_closed=False),
        "spread": Key("str", "sem", "spread of the measured targets in the posterior: 'sem' (standard error of the mean of the repeats) or 'sd' (their s.d.: which parameters one granule could have)", choices=("sem", "sd")),
    },
    "sequential": {
        "max_runs": _positive_int(25, "method = 'sequential': budget of runs, the start design included", limit="max_gp_runs"),
        "n_init": Key("int", None, "method = 'sequential': runs of the space-filling start (default: 2 x the number of factors)", lo=2, limit="max_gp_runs"),
        "batch_size": Key("int", None, "method = 'sequential': runs proposed at a time (default: [executor] workers, else the machine's cores; set it so that another machine proposes the same points)", lo=1, limit="max_batch"),
        "stall_runs": Key("int", None, "method = 'sequential': stop when this many runs improved the best error by less than 1 % of it (default: max(10, 2 x factors); 0: never)", lo=0),
    },
    "engine": {
        "name": Key("str", "builtin", "simulation engine", choices=tuple(ENGINES)),
    },
    "executor": {
        "name": Key("str", "local", "local, dask (a LocalCluster on 127.0.0.1) or dask://HOST:PORT"),
        "workers": Key("int", None, "cores (local) or Dask workers (default: all cores / 2 workers)", lo=1, limit="max_workers"),
        "chunk_size": Key("int", None, "points per stored chunk: an interruption loses at most one chunk (default: 2 x workers)", lo=1),
    },
}

#: Sections whose keys are not in SCHEMA: [model] (parameter keys), [factors] (ranges), [advise]
#: (the advisor's candidate tests: :func:`_advise`); [engine] passes its other keys to the engine.
FREE_SECTIONS = ("model", "factors", "advise")

#: Keys of [advise] and of each [[advise.candidate]].
ADVISE_KEYS = ("candidate", "step")
CANDIDATE_KEYS = ("name", "model")

_DASK_URL = re.compile(r"(dask|tcp)://[^\s:/]+:(\d+)\Z")  # \Z, not $: "...:1\n" is no address


def executor_name_problem(value: Any) -> str | None:
    """Why ``value`` is no executor name (``None`` when it is one): not 'local', 'dask' or
    ``dask://HOST:PORT``, or a port outside 1..65535, which no scheduler listens on (it was
    refused only after the 10 s connect timeout, as a scheduler that cannot be reached)."""
    if value in ("local", "dask"):
        return None
    m = _DASK_URL.match(value) if isinstance(value, str) else None
    if m is None:
        return "must be 'local', 'dask' or 'dask://HOST:PORT'"
    if not 1 <= int(m.group(2)) <= 65535:
        return f"names the port {int(m.group(2))}, outside the ports 1 to 65535"
    return None


@dataclass
class StudyConfig:
    """A validated study config.

    Attributes
    ----------
    path : Path
        The TOML file.
    dir : Path
        The study folder (the file's folder).
    sections : dict
        Section -> key -> value, defaults filled in (see :data:`SCHEMA`).
    model : dict
        The complete, validated base model (defaults + ``[model]``), SI.
    model_overrides : dict
        The ``[model]`` table as written.
    factors : dict
        Factor key -> (low, high), SI, in config order.
    engine_options : dict
        ``[engine]`` keys besides ``name``.
    given : frozenset of str
        The ``section.key`` names written in the file (the others hold their defaults).
    advise : dict
        ``[advise]``: ``candidates`` (list of ``{"name", "model"}``, the model overrides flattened and
        validated with :meth:`with_model`) and ``step`` (coded, or None); no stage reads it.
    series : tuple of Series
        The ``[[target.series]]`` (:class:`bondcal.study.series.Series`); empty without series.
    series_name : str or None
        In a series' own config (:attr:`Series.config`): its name.
    """

    path: Path
    dir: Path
    sections: dict[str, dict[str, Any]]
    model: dict[str, Any]
    model_overrides: dict[str, Any]
    factors: dict[str, tuple[float, float]]
    engine_options: dict[str, Any] = field(default_factory=dict)
    given: frozenset[str] = frozenset()
    advise: dict[str, Any] = field(default_factory=dict)
    series: tuple = ()
    series_name: str | None = None

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.sections[section]

    @property
    def seed(self) -> int:
        return int(self.sections["study"]["seed"])

    @property
    def engine_name(self) -> str:
        return self.sections["engine"]["name"]

    def select(self, part: str) -> Any:
        """One part of the config, as a stage declares it reads it (:mod:`bondcal.study.stage`).

        ``"model"`` (the complete base model), ``"factors"`` (key -> [low, high]), ``"engine"``
        (name and options), ``"series"`` (each test series' name, curves, reader, weight and
        model table; hashed only when the study has series), a section (``"screening"``), one key (``"inverse.weights"``), or ``"*"``
        (everything but ``[executor]``, which never changes a number).
        """
        if part == "model":
            return self.keyed_model
        if part == "factors":
            return {k: [lo, hi] for k, (lo, hi) in self.factors.items()}
        if part == "engine":
            return {"name": self.engine_name, "options": dict(self.engine_options)}
        if part == "series":
            return [s.describe() for s in self.series]
        if part == "*":
            whole = {s: self.select(s) for s in self.sections if s not in ("executor", "engine")}
            series = {"series": self.select("series")} if self.series else {}  # (absent: hashes as before)
            return whole | {p: self.select(p) for p in ("model", "factors", "engine")} | {
                "model_overrides": dict(self.model_overrides)} | series
        section, _, key = part.partition(".")
        if section not in self.sections or (key and key not in self.sections[section]):
            raise KeyError(f"no config part {part!r}")
        if key:
            return self.sections[section][key]
        keys = SCHEMA.get(section, {})  # keys added later are left out at their default (Key.hash_default)
        return {k: v for k, v in self.sections[section].items()
                if k not in keys or keys[k].hash_default or v != keys[k].default}

    def hashed(self, part: str) -> bool:
        """Whether the part a stage declares is in its inputs hash: all but one key added after study
        folders existed, while it holds its default (:attr:`Key.hash_default`)."""
        if part == "series":
            return bool(self.series)  # a study without series hashes as before
        section, _, key = part.partition(".")
        k = SCHEMA.get(section, {}).get(key) if key else None
        return k is None or k.hash_default or self.sections[section][key] != k.default

    def with_model(self, overrides: dict[str, Any], owner: str) -> "StudyConfig":
        """This config with its model overridden (a test series, an advisor's candidate test).

        Parameters
        ----------
        overrides : dict
            Dotted parameter key -> SI value (nested tables are flattened), validated against
            :data:`bondcal.core.parameters.PARAMETERS`; an unknown key or a bad value raises
            :class:`~bondcal.core.errors.ConfigError` naming ``owner``.
        owner : str
            Where the overrides come from, for messages (``"study.toml [target.series] small"``).

        Returns
        -------
        StudyConfig
            Everything but ``model`` and ``model_overrides`` shared with this one; the engine's
            keys are checked on the new model as on the study's.
        """
        flat = flatten(dict(overrides), where=owner)
        merged = {**self.model_overrides, **flat}
        model = Model(packing_in_folder(merged, self.dir), owner=owner)
        from ..dem.budget import check_granule_geometry

        check_granule_geometry(model, owner)
        check_model_keys(self.engine_name, engine_class(self.engine_name), model, self.factors, where=owner)
        return replace(self, model=model, model_overrides=merged)

    @property
    def keyed_model(self) -> dict[str, Any]:
        """:attr:`model` with ``packing.file`` as written (:func:`packing_in_folder` made a relative
        one the study folder's): what the stages' inputs and the run keys hash, which must not
        change when a study moves."""
        written = self.model_overrides.get("packing.file")
        return {**self.model, "packing.file": written} if relative_path(written) else dict(self.model)

    def engine_run_options(self) -> dict[str, Any]:
        """The ``[engine]`` options the engine is made with: its relative paths (``work_root``, a
        command's program) taken from the study folder by the engine class's ``in_folder``, as
        ``[target] curves`` are (they were taken from the folder bondcal was started in).
        :attr:`engine_options` stays as written: it is hashed into the stages' inputs, which must
        not change when a study moves."""
        in_folder = getattr(engine_class(self.engine_name), "in_folder", None)
        return in_folder(self.engine_options, self.dir) if in_folder else dict(self.engine_options)

    def target_values(self) -> tuple[float, float] | None:
        """``(displacement_m, load_N)`` when given as values, else None (curves)."""
        t = self.sections["target"]
        if t["crushing_displacement_m"] is None:
            return None
        return float(t["crushing_displacement_m"]), float(t["crushing_load_N"])

    @property
    def features(self) -> tuple[str, ...]:
        """``[target] features``: the curve features the calibration fits, in the file's order."""
        return tuple(self.sections["target"]["features"])

    def curve_paths(self) -> list[Path]:
        """The tester files, globs expanded, relative to the study folder."""
        return [p for paths, _ in self.curve_groups() for p in paths]

    def curve_groups(self) -> list[tuple[list[Path], dict[str, Any]]]:
        """``(files, reader options)`` per ``[target] curves`` entry, in order: a glob with the
        ``[target.reader]`` options, a table with its own over them."""
        from .series import curve_groups

        what = f"[target.series] {self.series_name} curves" if self.series_name else "[target] curves"
        return curve_groups(self, what)

    def series_names(self) -> list[str]:
        """The test series' names, in file order (empty without series)."""
        return [s.name for s in self.series]


def _check_value(value: Any, key: Key, name: str, owner: str) -> Any:
    """Validate one value against its :class:`Key`; ``name`` is ``section.key``."""
    k = key.kind
    if k in ("int", "float"):
        v = check_number(value, name, owner, lo=key.lo, hi=key.hi, lo_closed=key.lo_closed,
                         hi_closed=key.hi_closed, unit=key.unit, integer=k == "int")
        if k == "int" and key.limit:  # every int is a count: sized here, before anything is allocated
            from ..limits import check_count

            check_count(v, f"({name})", owner, key.limit, advice=f"lower {name}")
        return v
    if k == "str":
        if not isinstance(value, str) or (key.choices and value not in key.choices):
            allowed = f"one of {', '.join(map(repr, key.choices))}" if key.choices else "a string"
            raise ConfigError(f"The '{name}' parameter of {owner} must be {allowed}. Got {value!r} instead.")
        if any(unicodedata.category(c) == "Cc" for c in value):  # a NUL, a line break, a terminal's escape
            raise ConfigError(f"The '{name}' parameter of {owner} holds a control character (shown on the terminal "
                              f"and in the report as it is). Got {value!r} instead.")
        return value
    if k == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"The '{name}' parameter of {owner} must be true or false. Got {value!r} instead.")
        return value
    if k == "list[str]":
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or not value:
            raise ConfigError(f"The '{name}' parameter of {owner} must be a non-empty list of strings. Got {value!r} instead.")
        return list(value)
    if k == "curve-list":  # [target] curves: globs, or tables of files and their reader options
        value = [value] if isinstance(value, (str, dict)) else value
        if not isinstance(value, list) or not value or not all(isinstance(v, (str, dict)) for v in value):
            raise ConfigError(f"The '{name}' parameter of {owner} must be a non-empty list of tester files (globs, or "
                              f"tables {{ files = ..., reader options }}). Got {value!r} instead.")
        return list(value)
    if k == "list[float]":
        if not isinstance(value, list) or not value:
            raise ConfigError(f"The '{name}' parameter of {owner} must be a non-empty list of numbers. Got {value!r} instead.")
        return [check_number(v, f"{name}[{i}]", owner, lo=0, lo_closed=True) for i, v in enumerate(value)]
    if k == "table":
        if not isinstance(value, dict):
            raise ConfigError(f"The '{name}' parameter of {owner} must be a table. Got {value!r} instead.")
        return dict(value)
    if k == "point-table":
        flat = flatten(value, where=f"{owner} [{name}]") if isinstance(value, dict) else None
        if flat is None:
            raise ConfigError(f"The '{name}' parameter of {owner} must be a table of factor values. Got {value!r} instead.")
        out = {}
        for f, v in flat.items():
            if f not in PARAMETERS:
                raise unknown_key(f, PARAMETERS, f"{owner} [{name}]")
            out[f] = float(_factor_value(PARAMETERS[f], v, f"{owner} [{name}]"))
        return out
    if k == "step-table":
        if value == {}:
            return None  # an empty table: no override
        flat = flatten(value, where=f"{owner} [{name}]") if isinstance(value, dict) else None
        if not flat:
            raise ConfigError(f"The '{name}' parameter of {owner} must be a table of factor steps. Got {value!r} instead.")
        out = {}
        for f, v in flat.items():
            if f not in PARAMETERS:
                raise unknown_key(f, PARAMETERS, f"{owner} [{name}]")
            v = check_number(v, f"{name}.{f}", owner, lo=-MAX_FACTOR_MAGNITUDE, hi=MAX_FACTOR_MAGNITUDE,
                             lo_closed=True, hi_closed=True, unit=PARAMETERS[f].unit)
            if v == 0:
                raise ConfigError(f"The '{name}.{f}' step of {owner} must be non-zero. Got 0 instead.")
            out[f] = float(v)
        return out
    if k == "range-table":
        if value == {}:
            return None  # an empty table (a header whose lines were deleted): no ranges
        return _ranges(_flatten_ranges(value, name, owner), name, owner)
    raise AssertionError(k)


def _flatten_ranges(table: Any, where: str, owner: str) -> dict[str, Any]:
    """``{"bond": {"radius": {...}}}`` or ``{"bond.radius": {...}}`` -> ``{"bond.radius": {...}}``.

    A leaf is a ``{low, high}`` table or a ``[low, high]`` list.
    """
    if not isinstance(table, dict):
        raise ConfigError(f"The '{where}' parameter of {owner} must be a table of factor ranges. Got {table!r} instead.")
    out: dict[str, Any] = {}

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, list) or (isinstance(node, dict) and ({"low", "high"} & set(node))):
            out[prefix] = node
        elif isinstance(node, dict) and node:
            for k, v in node.items():
                walk(f"{prefix}.{k}" if prefix else k, v)
        else:
            raise ConfigError(f"The '{where}.{prefix}' range of {owner} must be [low, high] or a table with low and high. Got {node!r} instead.")

    walk("", table)
    return out


def _factor_value(p, value: Any, owner: str) -> float:
    """A value of factor ``p`` (:class:`~bondcal.core.parameters.Parameter`) in a range, a limit or the
    ascent's base: the parameter's own range, and at most :data:`~bondcal.doe.designs.MAX_FACTOR_MAGNITUDE`
    in size (the designs refused more only at the screening or the ascent stage, in a line that named no
    file; a base or step of 1e308 made NaN factor values with a numpy warning)."""
    v = p.validate(value, owner)
    if abs(v) > MAX_FACTOR_MAGNITUDE:
        raise ConfigError(f"The '{p.key}' value of {owner} must lie within +-{MAX_FACTOR_MAGNITUDE:g} "
                          f"{p.unit} (a design's levels are computed from it). Got {value!r} instead.")
    return v


def _ranges(flat: dict[str, Any], where: str, owner: str) -> dict[str, tuple[float, float]]:
    """Validate factor ranges: known numeric parameter, low < high, both in the parameter's range."""
    out: dict[str, tuple[float, float]] = {}
    for key, spec in flat.items():
        if key not in PARAMETERS:
            raise unknown_key(key, PARAMETERS, f"{owner} [{where}]")
        p = PARAMETERS[key]
        if p.kind != "float":
            raise ConfigError(f"{owner} [{where}]: '{key}' is a {p.kind} parameter; only float parameters can be factors.")
        if isinstance(spec, list):
            if len(spec) != 2:
                raise ConfigError(f"The '{where}.{key}' range of {owner} must be [low, high]. Got {spec!r} instead.")
            lo, hi = spec
        else:
            extra = set(spec) - {"low", "high"}
            if extra:
                raise unknown_key(sorted(extra)[0], ["low", "high"], f"{owner} [{where}.{key}]")
            if "low" not in spec or "high" not in spec:
                raise ConfigError(f"{owner} [{where}.{key}] needs both 'low' and 'high' (SI, {p.unit}).")
            lo, hi = spec["low"], spec["high"]
        lo = _factor_value(p, lo, f"{owner} [{where}.{key}] low")
        hi = _factor_value(p, hi, f"{owner} [{where}.{key}] high")
        if not lo < hi:
            raise ConfigError(f"{owner} [{where}.{key}]: low must be < high. Got low={lo!r}, high={hi!r} {p.unit}.")
        try:  # as the design will take it (a range too narrow for its levels was refused only at its stage)
            Factor(key, lo, hi)
        except ConfigError as exc:
            raise ConfigError(f"{owner} [{where}.{key}]: {exc}") from None
        out[key] = (float(lo), float(hi))
    return out


def validate(raw: dict[str, Any], path: Path | str = "study.toml") -> StudyConfig:
    """Validate a parsed TOML document and return the :class:`StudyConfig`.

    Raises
    ------
    ConfigError
        At the first problem, naming the file, the key and the value.
    """
    path = Path(path)
    owner = str(path)
    valid_sections = list(SCHEMA) + list(FREE_SECTIONS)
    for section in raw:
        if section not in valid_sections:
            raise unknown_key(section, valid_sections, f"{owner} (sections)")
    sections: dict[str, dict[str, Any]] = {}
    engine_options: dict[str, Any] = {}
    written: set[str] = set()
    raw_target = raw.get("target", {})
    for section, keys in SCHEMA.items():
        given = raw.get(section, {})
        if not isinstance(given, dict):
            raise ConfigError(f"{owner}: [{section}] must be a table. Got {given!r} instead.")
        if section == "target" and "series" in given:  # [[target.series]]: read by bondcal.study.series
            given = {k: v for k, v in given.items() if k != "series"}
        values = {}
        for name, value in given.items():
            if name not in keys:
                if section == "engine":
                    engine_options[name] = value  # validated by the engine itself
                    continue
                raise unknown_key(name, keys, f"{owner} [{section}]")
            values[name] = _check_value(value, keys[name], f"{section}.{name}", owner)
        sections[section] = {n: values.get(n, k.default) for n, k in keys.items()}
        written |= {f"{section}.{n}" for n in values}

    # [model]: parameter keys
    model_overrides = raw.get("model", {})
    if not isinstance(model_overrides, dict):
        raise ConfigError(f"{owner}: [model] must be a table of parameter keys. Got {model_overrides!r} instead.")
    model_overrides = flatten(model_overrides, where=f"{owner} [model]")
    model = Model(packing_in_folder(model_overrides, path.parent), owner=f"{owner} [model]")
    from ..dem.budget import check_granule_geometry  # here: the dem package is heavier to import

    check_granule_geometry(model, f"{owner} [model]")

    # [factors]
    if "factors" not in raw or not raw["factors"]:
        raise ConfigError(f"{owner}: no [factors.KEY] table; give the screening range (low, high, SI) of at least two factors.")
    factors = _ranges(_flatten_ranges(raw["factors"], "factors", owner), "factors", owner)
    if len(factors) < 2:
        raise ConfigError(f"{owner}: [factors] needs at least two factors to screen. Got {list(factors)}.")

    has_series = isinstance(raw_target, dict) and "series" in raw_target
    _check_target(sections["target"], owner, has_series)
    _check_features(sections, owner, has_series)
    _check_weights(sections, owner, "inverse.weights" in written)
    t = sections["target"]
    if t["crushing_displacement_m"] is not None:
        why = implausible_crushing(t["crushing_displacement_m"], t["crushing_load_N"], model)
        if why:
            raise ConfigError(f"{owner} [target]: {why}")
    _check_cross(sections, factors, owner)
    engine = sections["engine"]["name"]  # the same study means the same on every engine
    check_model_keys(engine, engine_class(engine), model, factors, where=owner)
    # an option's name at load (a typo passed `status` and the targets stage); its value is the engine's to check
    check_options(engine, tuple(engine_class(engine).OPTIONS), engine_options, f"{owner} [engine]")
    config = StudyConfig(path=path, dir=path.parent, sections=sections, model=model,
                         model_overrides=model_overrides, factors=factors, engine_options=engine_options,
                         given=frozenset(written))
    from .series import check_box

    check_box(config, owner)
    config = _with_series(config, raw_target, owner) if has_series else config
    return replace(config, advise=_advise(raw.get("advise"), config)) if "advise" in raw else config


def _advise(table: Any, config: StudyConfig) -> dict[str, Any]:
    """``[advise]``: its candidate tests, each model validated as the study's is (:meth:`StudyConfig.with_model`)."""
    owner = str(config.path)
    if not isinstance(table, dict):
        raise ConfigError(f"{owner}: [advise] must be a table. Got {table!r} instead.")
    for key in table:
        if key not in ADVISE_KEYS:
            raise unknown_key(key, ADVISE_KEYS, f"{owner} [advise]")
    step = table.get("step")
    if step is not None:
        step = float(check_number(step, "advise.step", owner, lo=0, hi=0.5, lo_closed=False, hi_closed=True))
    given = table.get("candidate", [])
    if not isinstance(given, list) or not all(isinstance(c, dict) for c in given):
        raise ConfigError(f"{owner}: [[advise.candidate]] must be tables (name, model). Got {given!r} instead.")
    out: list[dict[str, Any]] = []
    for i, cand in enumerate(given, start=1):
        for key in cand:
            if key not in CANDIDATE_KEYS:
                raise unknown_key(key, CANDIDATE_KEYS, f"{owner} [[advise.candidate]] number {i}")
        name = cand.get("name")
        if not isinstance(name, str) or not NAME.match(name):
            raise ConfigError(f"{owner} [[advise.candidate]] number {i}: 'name' must be {NAME_RULE}. "
                              f"Got {name!r} instead.")
        other = name_clash(name, [c["name"] for c in out])
        if other is not None:
            raise ConfigError(f"{owner} [[advise.candidate]]: two candidates' {clash_line(name, other)}")
        model = cand.get("model", {})
        if not isinstance(model, dict):
            raise ConfigError(f"{owner} [[advise.candidate]] {name!r}: 'model' must be a table of parameter keys. "
                              f"Got {model!r} instead.")
        flat = flatten(model, where=f"{owner} [[advise.candidate]] {name!r} model")
        cfg = config.with_model(flat, f"{owner} [[advise.candidate]] {name!r} model")
        if cfg.engine_name == "builtin":  # as a series: refused before any run, not at its first
            from .series import check_budget

            check_budget(cfg, f"{owner} [[advise.candidate]] {name!r}")
        out.append({"name": name, "model": flat})
    return {"candidates": out, "step": step}


def _with_series(config: StudyConfig, raw_target: dict[str, Any], owner: str) -> StudyConfig:
    """``config`` with its ``[[target.series]]`` (:func:`bondcal.study.series.parse`)."""
    from .series import parse

    return replace(config, series=parse(raw_target, config, owner))


#: Keys of [target] reader: the options of :func:`bondcal.experiment.readers.read_curves`.
READER_KEYS = ("layout", "displacement_column", "force_column", "displacement_unit", "force_unit",
               "specimen_column", "delimiter", "encoding", "crosshead_speed_m_per_s", "time_unit", "decimal",
               "time_column", "specimen_height_m")


def check_reader(reader: dict[str, Any], owner: str, where: str = "target.reader") -> None:
    """Refuse an unknown or ill-typed curve reader option (``where``: the table, for messages)."""
    for key, value in reader.items():
        if key not in READER_KEYS:
            raise unknown_key(key, READER_KEYS, f"{owner} [{where}]")
        if key in ("crosshead_speed_m_per_s", "specimen_height_m"):
            check_number(value, f"{where}.{key}", owner, lo=0, unit="m/s" if key[0] == "c" else "m")
            continue
        if key == "decimal" and value not in (",", "."):
            raise ConfigError(f"The '{where}.decimal' parameter of {owner} must be \",\" or \".\". Got {value!r} "
                              f"instead.")
        if isinstance(value, bool) or not isinstance(value, (str, int)):
            raise ConfigError(f"The '{where}.{key}' parameter of {owner} must be a string (or a column "
                              f"number). Got {value!r} instead.")
        if isinstance(value, str) and not value.strip() and key != "delimiter":  # "" was taken as not given
            raise ConfigError(f"The '{where}.{key}' parameter of {owner} is empty; give a value or leave the key out.")
    if "crosshead_speed_m_per_s" in reader and "displacement_column" in reader:
        raise ConfigError(f"{owner} [{where}]: crosshead_speed_m_per_s makes the travel from the time column, and "
                          f"displacement_column names a travel column: give one of them.")
    from ..experiment.readers import check_reader_options  # a unit, encoding or layout typo: at load, not at the stage

    try:
        check_reader_options(**reader)
    except ConfigError as exc:
        raise ConfigError(f"{owner} [{where}]: {exc}") from None


#: Keys of a ``[target] curves`` entry written as a table: its files, and reader options for them.
CURVE_ENTRY_KEYS = ("files",) + READER_KEYS


def check_curves(curves: list, reader: dict[str, Any], owner: str, where: str = "target.curves") -> None:
    """Refuse a ``curves`` entry written as a table (``{ files = "lab2/*.txt", force_unit = "gf" }``)
    with an unknown key, no files, or reader options that, over ``reader`` (the table's
    ``[target.reader]``, or a series' reader), no file could make right; ``where`` names the table."""
    from .series import curve_entry

    for i, entry in enumerate(curves, start=1):
        if not isinstance(entry, dict):
            continue
        at = f"{where}[{i}]"
        for key in entry:
            if key not in CURVE_ENTRY_KEYS:
                raise unknown_key(key, CURVE_ENTRY_KEYS, f"{owner} [{at}]")
        patterns, options = curve_entry(entry)
        if not patterns:
            raise ConfigError(f"{owner} [{at}]: 'files' must be a tester file or glob, or a non-empty list of them "
                              f"(relative to the study folder). Got {entry.get('files')!r} instead.")
        check_reader({**reader, **options}, owner, at)


def _check_target(t: dict[str, Any], owner: str, has_series: bool = False) -> None:
    check_reader(t["reader"], owner)
    check_curves(t["curves"] or [], t["reader"], owner)
    if has_series:
        return  # each series gives its curves (bondcal.study.series.parse)
    has_values = t["crushing_displacement_m"] is not None or t["crushing_load_N"] is not None
    if has_values and t["curves"]:
        raise ConfigError(f"{owner} [target]: give either the values (crushing_displacement_m, crushing_load_N) or curves, not both.")
    if has_values and (t["crushing_displacement_m"] is None or t["crushing_load_N"] is None):
        missing = "crushing_load_N" if t["crushing_load_N"] is None else "crushing_displacement_m"
        raise ConfigError(f"{owner} [target]: '{missing}' is missing; give both values or tester curves.")
    if not has_values and not t["curves"]:
        raise ConfigError(f"{owner} [target]: give crushing_displacement_m and crushing_load_N, or curves = [files].")


def _check_features(s: dict[str, dict[str, Any]], owner: str, has_series: bool) -> None:
    """``[target] features``: known names, each once; beyond the crushing point only from curves
    (docs/features.md)."""
    from ..core.features import FEATURE_NAMES

    feats = s["target"]["features"]
    if not feats or len(set(feats)) != len(feats):
        raise ConfigError(f"The 'target.features' parameter of {owner} must name each feature once, at least one "
                          f"(valid: {', '.join(FEATURE_NAMES)}). Got {feats!r} instead.")
    for f in feats:
        if f not in FEATURE_NAMES:
            raise ConfigError(f"The 'target.features' parameter of {owner} names an unknown feature {f!r}; valid "
                              f"names: {', '.join(FEATURE_NAMES)}.")
    more = [f for f in feats if f not in RESPONSES]
    if list(feats) == list(RESPONSES):
        return
    if more and not has_series and not s["target"]["curves"]:
        raise ConfigError(f"{owner} [target] features: {', '.join(more)} can only be measured on tester curves; "
                          f"targets given as values carry the crushing point only: give [target] curves.")


def _check_weights(s: dict[str, dict[str, Any]], owner: str, given: bool) -> None:
    """``[inverse] weights``: one per feature of ``[target] features`` (equal when not written),
    normalised here, once: every stage reads weights that sum to 1 (no overflow for 1e308)."""
    feats = s["target"]["features"]
    n = len(feats)
    weights = s["inverse"]["weights"] if given or n == len(RESPONSES) else [1.0] * n
    if len(weights) != n or not any(w > 0 for w in weights):
        what = "(displacement, load)" if list(feats) == list(RESPONSES) else f"(one per [target] features: {feats})"
        raise ConfigError(f"The 'inverse.weights' parameter of {owner} must be {n} numbers >= 0, "
                          f"not all zero {what}. Got {weights!r} instead.")
    s["inverse"]["weights"] = normalise_weights(weights, n, f"{owner} [inverse] weights").tolist()


def _check_cross(s: dict[str, dict[str, Any]], factors: dict[str, tuple[float, float]], owner: str) -> None:
    """Checks that involve several keys."""
    n = len(factors)
    runs = s["screening"]["runs"]
    if s["screening"]["design"] == "pb" and (runs % 4 or runs <= n):
        raise ConfigError(f"The 'screening.runs' parameter of {owner} must be a multiple of 4 greater than the "
                          f"number of factors ({n}). Got {runs!r} instead.")
    sig = s["screening"]["significant_factors"]
    for f in sig or []:
        if f not in factors:
            raise unknown_key(f, factors, f"{owner} [screening] significant_factors")
    for f in s["ascent"]["limits"] or {}:
        if f not in factors:
            raise unknown_key(f, factors, f"{owner} [ascent] limits")
    for f in s["ascent"]["step"] or {}:
        if f not in factors:
            raise unknown_key(f, factors, f"{owner} [ascent] step")
    if s["ascent"]["step"] and s["ascent"]["method"] == "target":
        # the step table sets a steepest-ascent path; with 'target' it would silently replace the walk
        raise ConfigError(f"{owner} [ascent]: a step table sets the steps of method = 'steepest', but method is "
                          f"'target'; delete the [ascent.step] table or set method = \"steepest\".")
    for f in s["ascent"]["base"] or {}:
        if f not in factors:
            raise unknown_key(f, factors, f"{owner} [ascent] base")
    fr = s["ascent"]["factorial_range"]
    for f in fr or {}:
        if f not in factors:
            raise unknown_key(f, factors, f"{owner} [ascent] factorial_range")
    split = s["surrogate"]["split"]
    if len(split) != 3 or abs(sum(split) - 1.0) > 1e-9 or min(split) <= 0:
        raise ConfigError(f"The 'surrogate.split' parameter of {owner} must be three fractions > 0 summing to 1 "
                          f"(training, validation, test). Got {split!r} instead.")
    for b in s["surrogate"]["baselines"]:
        if b not in SURROGATES:
            raise unknown_key(b, SURROGATES, f"{owner} [surrogate] baselines")
    _check_surrogate_options(s["surrogate"], owner)
    v, c = s["verification"]["candidates"], s["inverse"]["candidates"]
    if v is not None and v > c:
        raise ConfigError(f"The 'verification.candidates' parameter of {owner} must be <= inverse.candidates ({c}). Got {v!r} instead.")
    best = s["verification"]["best"]
    if best is not None and best > (v or c):
        raise ConfigError(f"The 'verification.best' parameter of {owner} must be <= the number of verified candidates ({v or c}). Got {best!r} instead.")
    _check_sequential(s, factors, owner)
    _check_sizes(s, factors, owner)
    ex = s["executor"]["name"]
    why = executor_name_problem(ex)
    if why:
        raise ConfigError(f"The 'executor.name' parameter of {owner} {why}. Got {ex!r} instead.")


def _check_surrogate_options(sur: dict[str, Any], owner: str) -> None:
    """``[surrogate] options``: keys of the PSO-BP network (and of BP, the same network), checked
    as the network checks them, at load: they pass over the schema's own keys (``pso_particles``
    over ``particles``), so a NaN, a wrong type or a count over its limit reached the fit (a numpy
    traceback, 276 GiB asked for, or a surrogate stage that never ended)."""
    if not sur["options"]:
        return
    from ..surrogate.psobp import PSOBPRegressor
    from ..surrogate.serialize import make_surrogate

    ints = PSOBPRegressor.INT_PARAMS  # 30.0 is a count, as in the schema's own keys (the fit wants an int)
    sur["options"] = {k: int(v) if k in ints and isinstance(v, float) and v.is_integer() else v
                      for k, v in sur["options"].items()}
    try:
        make_surrogate("pso-bp", **{"hidden": sur["hidden"] or "auto", **sur["options"]}).check_params()
    except ConfigError as exc:
        raise ConfigError(f"{owner} [surrogate] options: {exc}") from None


def _check_sequential(s: dict[str, dict[str, Any]], factors: dict[str, tuple[float, float]], owner: str) -> None:
    """The sequential method's budget against its start design (checked for either method)."""
    q = s["sequential"]
    n_init = q["n_init"] if q["n_init"] is not None else 2 * len(factors)
    if q["max_runs"] < n_init:
        which = "n_init" if q["n_init"] is not None else f"2 x the {len(factors)} factors"
        raise ConfigError(f"The 'sequential.max_runs' parameter of {owner} must be at least the start design "
                          f"({n_init} runs: {which}). Got {q['max_runs']!r} instead.")


def _check_sizes(s: dict[str, dict[str, Any]], factors: dict[str, tuple[float, float]], owner: str) -> None:
    """Counts that size arrays or campaigns, against :mod:`bondcal.limits` (before any run)."""
    from ..limits import check_count

    levels = s["factorial"]["levels"]
    fr, sig = s["ascent"]["factorial_range"], s["screening"]["significant_factors"]
    k = len(fr) if fr else len(sig) if sig else 1  # the factorial varies at least one factor
    check_count(float(levels) ** k, f"runs of the full factorial (factorial.levels = {levels}, {k} factor(s))",
                owner, advice="lower factorial.levels")
    # each int key is checked against its own limit (Key.limit) when it is read; the defaults too
    for section, keys in SCHEMA.items():
        for name, key in keys.items():
            v = s[section][name]
            if key.kind == "int" and key.limit and v is not None:
                check_count(v, f"({section}.{name})", owner, key.limit, advice=f"lower {section}.{name}")


def parse_executor(value: str, where: str = "--executor") -> str:
    """Validate an executor name given on the command line."""
    why = executor_name_problem(value)
    if why is None:
        return value
    raise ConfigError(f"{where} {why}. Got {value!r} instead.")


def packing_in_folder(model: dict[str, Any], folder: Path) -> dict[str, Any]:
    """``model`` (parameter keys) with a relative ``packing.file`` taken from ``folder`` (the
    study's), as ``[target] curves`` are: it was read from the folder bondcal was started in (not
    found there, or another ``packing.csv`` there calibrated another granule, silently)."""
    if relative_path(model.get("packing.file")):
        return {**model, "packing.file": str((folder / model["packing.file"]).absolute())}
    return model


def load(path: str | Path) -> StudyConfig:
    """Read and validate a study config file.

    Raises
    ------
    ConfigError
        Missing file, TOML syntax error (with line and column) or any invalid key or value.
    """
    from ..limits import read_toml

    path = Path(path)
    if path.is_dir():
        path = path / "study.toml"
    try:
        raw = read_toml(path, "study config")  # a regular file, size and nesting bounded
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such study config (create one with `bondcal init DIR`).") from None
    return validate(raw, path)


#: The stage names in pipeline order (defined by :mod:`bondcal.study.stages`; re-exported here for
#: the commands that name stages).
