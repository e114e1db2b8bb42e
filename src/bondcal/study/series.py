"""Test series: several sets of tester curves, each on its own granule, fitted by one parameter set.

A study with series has ``[[target.series]]`` tables instead of ``[target]`` values or curves
(docs/series.md)::

    [[target.series]]
    name = "small"                      # unique; letters, digits, '-', '_'
    curves = ["small/*.csv"]            # globs relative to the study folder
    weight = 1.0                        # optional (> 0): the series' share of eq. 7
    reader = { force_unit = "kN" }      # optional: over [target.reader]
    [target.series.model]               # overrides of [model] for this series
    "granule.diameter" = 3.0e-3

Each series' model is the study's ``[model]`` with its table over it
(:meth:`bondcal.study.config.StudyConfig.with_model`). Every design point runs once per series,
stored under the stage label ``<stage>@<series>`` (:func:`label`); the combined responses are
the columns ``<series>:<response>`` (:func:`bondcal.columns.series_column`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.errors import ConfigError, InputFileError, check_number, unknown_key
from ..core.parameters import PARAMETERS

if TYPE_CHECKING:
    from .config import StudyConfig

#: The keys of one ``[[target.series]]`` table.
SERIES_KEYS = ("name", "curves", "reader", "weight", "model")
#: The name of a test series (and of an advisor's candidate test): it becomes part of stage labels,
#: run ids, file names and column names (a sieve class such as ``d3.98``). ``\Z``, not ``$``: ``$``
#: also matches before a final newline, which let ``"small\n"`` through into file names.
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,39}\Z")
#: What :data:`NAME` allows, for messages.
NAME_RULE = "1 to 40 letters, digits, '.', '-' or '_', starting with a letter or digit"
#: Separates a stage from its series in a stage label (``sequential@small``).
AT = "@"


@dataclass(frozen=True)
class Series:
    """One test series of a study.

    Attributes
    ----------
    name : str
    curves : tuple of str
        Its tester curve globs, relative to the study folder.
    reader : dict
        Curve reader options (``[target.reader]`` with the series' own over them).
    weight : float
        Its weight in eq. 7 (> 0; the study normalises the weights of all series).
    model_table : dict
        Its ``[target.series.model]`` overrides as written (dotted keys, SI).
    config : StudyConfig
        The study's config with the series' model, curves and reader.
    """

    name: str
    curves: tuple[str, ...]
    reader: dict[str, Any]
    weight: float
    model_table: dict[str, Any]
    config: "StudyConfig"

    def describe(self) -> dict[str, Any]:
        """What sets its numbers (part of the stages' inputs hashes)."""
        return {"name": self.name, "curves": list(self.curves), "reader": dict(self.reader), "weight": self.weight,
                "model": dict(self.model_table)}


def name_clash(name: str, taken: Iterable[str]) -> str | None:
    """The name of ``taken`` that ``name`` cannot stand beside, or None.

    A name becomes part of file names (``stages/targets/curves@NAME.npz``, the export's
    ``<stage>@NAME_results.csv``, the report's figures): two names that differ only in case are
    one file on a case-insensitive file system (macOS, Windows), where the second series'
    files silently replaced the first's.
    """
    return next((t for t in taken if t.casefold() == name.casefold()), None)


def clash_line(name: str, other: str) -> str:
    """What is wrong with ``name`` beside ``other`` (:func:`name_clash`), for messages."""
    if name == other:
        return f"name = {name!r} is used twice; give each a unique name."
    return (f"names {other!r} and {name!r} differ only in case: their files (curves@NAME.npz, the export's "
            f"tables) are one file on a case-insensitive file system (macOS, Windows); give each a distinct name.")


def label(stage: str, series: str) -> str:
    """The store's stage label of ``stage``'s runs on ``series``: ``"sequential@small"``."""
    return f"{stage}{AT}{series}"


def split_label(text: str) -> tuple[str, str | None]:
    """``"sequential@small"`` -> ``("sequential", "small")``; a plain stage -> ``(stage, None)``."""
    stage, at, series = text.partition(AT)
    return stage, (series if at else None)


def series_of_label(text: str) -> str | None:
    """The test series a stored stage label's runs are of: ``"sequential@small"`` -> ``"small"``;
    None for a plain stage and for a ``bondcal advise`` candidate's ``advise@NAME`` (a candidate
    test, not a series: the report tabled its runs as series and left the study's own out)."""
    stage, series = split_label(text)
    return None if stage == "advise" else series


def parse(raw_target: Any, base: "StudyConfig", owner: str) -> tuple["Series", ...]:
    """The ``[[target.series]]`` tables of ``raw_target`` (the parsed ``[target]``), validated.

    Parameters
    ----------
    raw_target : dict
        ``[target]`` as parsed from TOML (its ``series`` entry is read here).
    base : StudyConfig
        The study's config without series (its model is the base each series overrides).
    owner : str
        The config file, for messages.

    Raises
    ------
    ConfigError
        One line naming the file, the series and the key: a single table instead of an array,
        an unknown key, a bad name or a duplicate, no curves or globs that match nothing, a bad
        weight, an unknown or bad model key, a granule the built-in engine cannot afford, or
        ``[target]`` values/curves given beside the series.
    """
    tables = raw_target.get("series")
    if isinstance(tables, dict):
        raise ConfigError(f"{owner} [target.series] must be an array of tables: write each series as "
                          f"[[target.series]] (two brackets). Got a single table.")
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise ConfigError(f"{owner} [target.series] must be one or more [[target.series]] tables. Got {tables!r}.")
    for key in ("crushing_displacement_m", "crushing_load_N", "curves"):
        if key in raw_target:
            raise ConfigError(f"{owner} [target]: '{key}' is given beside [[target.series]]; with series each "
                              f"series gives its own curves: delete [target] {key}.")
    out: list[Series] = []
    owners: dict = {}  # file identity -> the series whose curve it is
    for i, table in enumerate(tables):
        s = _one(table, i, base, owner)
        other = name_clash(s.name, [o.name for o in out])
        if other is not None:
            raise ConfigError(f"{owner} [target.series]: two series' {clash_line(s.name, other)}")
        _claim_curves(s, owners, owner)
        out.append(s)
    return tuple(out)


def _claim_curves(s: Series, owners: dict, owner: str) -> None:
    """Refuse a tester file that is also another series' curve (a glob copied from one series to the
    next): each test is one granule of one size class, and it was fitted as both, without a word."""
    from ..experiment.readers import file_identity

    for path in s.config.curve_paths():
        first = owners.setdefault(file_identity(path), s.name)
        if first != s.name:
            raise ConfigError(f"{owner} [target.series]: {path} is a curve of both series {first!r} and "
                              f"{s.name!r}; each test belongs to one granule: give each file to one series.")


def _one(table: dict[str, Any], i: int, base: "StudyConfig", owner: str) -> Series:
    """Series ``i`` (0-based) of the file."""
    name = table.get("name")
    for key in table:  # first: a misspelt 'name' was "'name' must be ... Got None instead"
        if key not in SERIES_KEYS:
            raise unknown_key(key, SERIES_KEYS, f"{owner} [target.series] {name if isinstance(name, str) else i + 1}")
    if not isinstance(name, str) or not NAME.match(name):
        raise ConfigError(f"{owner} [target.series] {i + 1}: 'name' must be {NAME_RULE}. "
                          f"Got {name!r} instead.")
    where = f"{owner} [target.series] {name}"
    curves = table.get("curves")
    if isinstance(curves, (str, dict)):
        curves = [curves]
    if (not isinstance(curves, list) or not curves
            or not all((isinstance(c, str) and c) or isinstance(c, dict) for c in curves)):
        raise ConfigError(f"{where}: 'curves' must be a non-empty list of tester files (globs relative to the "
                          f"study folder, or tables {{ files = ..., reader options }}). Got {curves!r} instead.")
    weight = table.get("weight", 1.0)
    if isinstance(weight, bool) or not isinstance(weight, (int, float)):
        raise ConfigError(f"{where}: 'weight' must be a number > 0. Got {weight!r} instead.")
    weight = float(check_number(weight, "weight", where, lo=0, lo_closed=False))
    if not math.isfinite(weight) or weight > 1e12:
        raise ConfigError(f"{where}: 'weight' must be a finite number > 0 and <= 1e12. Got {weight!r} instead.")
    reader = table.get("reader", {})
    if not isinstance(reader, dict):
        raise ConfigError(f"{where}: 'reader' must be a table of reader options. Got {reader!r} instead.")
    model_table = table.get("model", {})
    if not isinstance(model_table, dict):
        raise ConfigError(f"{where}: 'model' must be a table of parameter keys ([target.series.model]). "
                          f"Got {model_table!r} instead.")
    cfg = base.with_model(model_table, f"{where} model")
    reader = {**base["target"]["reader"], **reader}
    target = {**cfg["target"], "curves": list(curves), "reader": reader}
    cfg = replace(cfg, sections={**cfg.sections, "target": target}, series=(), series_name=name)
    from .config import check_curves, check_reader

    check_reader(reader, where, "reader")
    check_curves(curves, reader, where, "curves")
    cfg.curve_paths()  # every glob matches a file: one line naming the series otherwise
    if cfg.engine_name == "builtin":
        check_budget(cfg, where)
        check_box(cfg, where)
    from ..core.io import flatten

    return Series(name, tuple(curves), reader, weight, flatten(dict(model_table), where=f"{where} model"), cfg)


def check_budget(cfg: "StudyConfig", where: str) -> None:
    """Refuse a series' (or an advisor candidate's) granule the built-in engine cannot afford (the
    sphere and step limits of :mod:`bondcal.dem.budget`), before any packing is drawn."""
    m = cfg.model
    if m["packing.file"]:
        return  # the packing's size is known once it is read
    bond_r = float(cfg.factors.get("bond.radius", (m["bond.radius"],) * 2)[1])  # a factor's [model] value is unused
    why = _budget(m, bond_r, f"{where} model")
    if why:
        raise ConfigError(f"{where} model: {why}")


def check_box(cfg: "StudyConfig", where: str) -> None:
    """Refuse a ``[factors]`` range whose low or high end no built-in run can take: a bond radius
    of half the granule or more (a size in mm given as metres), a granule smaller than its spheres,
    or a run over the step, record or memory limits (a stiffness of 1e25 N/m^3). Each end is
    checked with the other factors at the model's values, so the screening is refused before its
    first run instead of storing a campaign of failed runs; a factor's own ``[model]`` value, which
    no run takes (the design sets it), counts as its default (``"bond.radius" = 3`` there, unused,
    was blamed on another factor's end). A run refused with this factor at its default too is the
    model's fault, and named so (``packing.bond_radius_reference = 1e-300``, a bond radius of 5e292 m,
    was blamed on the first factor's low end). A corner of two ends each fine alone is still refused
    per run, as before."""
    if cfg.engine_name != "builtin" or cfg.model["packing.file"]:
        return
    unused = {k: PARAMETERS[k].default for k in cfg.factors}
    for key, (lo, hi) in cfg.factors.items():
        for end, value in (("low", lo), ("high", hi)):
            m = {**cfg.model, **unused, key: value}
            line = _refusal(m, f'{where} [factors."{key}"] {end} = {value:g}')
            if line and _refusal({**m, key: unused[key]}, where):
                line = _refusal(m, f"{where} [model]")  # refused whatever this factor is
            if line:
                raise ConfigError(line)


def _refusal(m: dict[str, Any], head: str) -> str | None:
    """The line for the run of model ``m`` that no built-in run can take (:func:`check_box`), or None."""
    from ..dem import budget
    from ..dem.compression import bond_radius_of

    try:
        budget.check_granule_geometry(m, head)
    except ConfigError as exc:
        return str(exc)
    rb, half = bond_radius_of(m), 0.5 * min(float(a) for a in _axes(m))
    if rb >= half:
        ref = float(m["packing.bond_radius_reference"])  # > 0: bond.radius scaled by the sphere size
        how = (f" (bond.radius {float(m['bond.radius']):g} m x packing.sphere_radius / packing.bond_radius_reference "
               f"{ref:g} m)" if ref > 0 else "")
        return (f"{head}: a bond radius of {rb:g} m{how} is not smaller than half the granule ({half:g} m); is it in "
                f"metres (0.2 mm = 0.0002)?")
    why = _budget(m, rb, head)
    return f"{head}: {why}" if why else None


def _axes(m: dict[str, Any]) -> tuple:
    """The granule's full lengths along x, y, z (m) as ``m`` describes it."""
    if m["granule.shape"] == "sphere":
        return (m["granule.diameter"],) * 3
    return m["granule.axis_x"], m["granule.axis_y"], m["granule.axis_z"]


def _budget(m: dict[str, Any], bond_radius_m: float, where: str) -> str:
    """:func:`bondcal.dem.budget.check_run` for the granule ``m`` describes (nominal sizes)."""
    import numpy as np

    from ..dem import budget

    axes = _axes(m)
    r, p = float(m["packing.sphere_radius"]), float(m["packing.polydispersity"])
    budget.check_sphere_count(m["granule.shape"], axes, r, p, where)
    n = max(int(budget.sphere_count(axes, r, p)), 1)
    radii = np.full(n, r)
    radii[0] = r * (1 - p)  # the smallest sphere sets the step
    return budget.check_run(m, radii, float(axes[2]), bond_radius_m)


def curve_entry(entry: "str | dict[str, Any]") -> tuple[list[str], dict[str, Any]]:
    """``(patterns, reader options)`` of one ``curves`` entry: a glob alone, or a table
    ``{ files = "lab2/*.txt", force_unit = "gf" }`` (``files`` a glob or a list of them; the other
    keys are reader options for those files). Patterns that are not non-empty strings give ``[]``."""
    if isinstance(entry, str):
        return [entry], {}
    files = entry.get("files")
    files = [files] if isinstance(files, str) else files
    ok = isinstance(files, list) and bool(files) and all(isinstance(f, str) and f for f in files)
    return (list(files) if ok else []), {k: v for k, v in entry.items() if k != "files"}


def curve_groups(cfg: "StudyConfig", what: str) -> list[tuple[list[Path], dict[str, Any]]]:
    """``(files, reader options)`` per entry of ``cfg``'s ``[target] curves`` (:func:`curve_paths`
    for each pattern; a table's options over ``[target] reader``)."""
    t = cfg.sections["target"]
    out = []
    for entry in t["curves"] or []:
        patterns, options = curve_entry(entry)
        out.append(([p for pattern in patterns for p in curve_paths(cfg, what, pattern)],
                    {**t["reader"], **options}))
    return out


def curve_paths(cfg: "StudyConfig", what: str, pattern: str) -> list[Path]:
    """The tester files of one pattern of ``cfg``'s ``[target] curves``, as ``bondcal target`` takes them.

    A glob may have wildcards in any part (``tests/*/*.csv``, ``tests/**/*.csv``); a folder, given
    or matched (``tests/d*``), gives its curve files (:data:`bondcal.experiment.readers.CURVE_SUFFIXES`;
    hidden files and Office owner files left out, :func:`bondcal.experiment.readers.hidden`).
    Matches and a folder's files are in natural order (``Specimen_RawData_2`` before ``_10``).
    A name that exists but is not a regular file (``/dev/zero``) is returned as it is: the reader
    (:func:`bondcal.core.io.read_regular_file`) says what it is, in one line.
    ``what`` names the curves in messages (``"[target] curves"``, ``"[target.series] small curves"``).
    """
    from ..experiment.readers import CURVE_SUFFIXES, folder_curve_files, glob_matches, path_is

    if "\0" in pattern:  # no file name holds one (os.stat raised ValueError: a traceback)
        raise ConfigError(f"{cfg.path}: {what} pattern {pattern!r} holds a NUL character, which no file name can.")
    p = Path(pattern)
    base = p if p.is_absolute() else cfg.dir / p
    if not path_is(base, "exists") and any(c in pattern for c in "*?["):  # a name with [ ] that exists is a name
        try:
            found = glob_matches(p, root=cfg.dir)
        except InputFileError as exc:
            raise ConfigError(f"{cfg.path}: {what}: {exc}") from None
        if not found:
            raise ConfigError(f"{cfg.path}: {what} pattern {pattern!r} matches no file.")
        return found
    if path_is(base, "is_dir"):
        files = folder_curve_files(base)
        if not files:
            raise ConfigError(f"{cfg.path}: {what} folder {pattern!r} holds no curve files "
                              f"({', '.join(CURVE_SUFFIXES)}).")
        return files
    if not path_is(base, "exists"):
        try:
            base.stat()
        except FileNotFoundError:
            raise ConfigError(f"{cfg.path}: {what} file {pattern!r} does not exist ({base}).") from None
        except OSError as exc:
            raise ConfigError(f"{cfg.path}: {what} file {pattern!r}: {exc.strerror or exc}.") from None
    return [base]


def config_of_label(config: "StudyConfig", stage_label: str) -> "StudyConfig":
    """The config a stored stage label's runs ran on: the study's, its series' (``stage@series``),
    or a ``bondcal advise`` candidate test's (``advise@NAME``: they were read as a series the
    study lacks, so that after advise planned runs for the external engine every import-results
    stopped).

    Raises
    ------
    ConfigError
        The label names a series (or an advise candidate) the study does not have.
    """
    stage, series = split_label(stage_label)
    if series is None:
        return config
    if stage == "advise":
        from .advise import candidates

        tests = candidates(config)[0]
        for c in tests:
            if c.name == series:
                return c.config
        raise ConfigError(f"{config.path}: stage label {stage_label!r} names the advise candidate {series!r}, which "
                          f"the study does not have (candidates: {', '.join(c.name for c in tests) or 'none'}).")
    for s in config.series:
        if s.name == series:
            return s.config
    names = ", ".join(s.name for s in config.series) or "none"
    raise ConfigError(f"{config.path}: stage label {stage_label!r} names the test series {series!r}, which "
                      f"[[target.series]] does not have (series: {names}).")


def combine_runs(runs: "dict[str, Any]", keys: list[str], stage: str, features=None) -> Any:
    """One row per design point from each series' runs of it (``{series: DataFrame}``, the same
    points in the same order).

    Columns: ``run``, ``run_id`` (``<stage>-<run:03d>``: the point; its stored runs are
    ``<series>:run_id``), the factors, ``status`` (``ok`` when every series' run is, else the
    first other status), ``message`` (the first), ``wall_s`` (their sum), ``run_key`` (the
    series' keys joined by ``+``), then per series ``<series>:status``, ``<series>:run_id``,
    ``<series>:run_key`` and its responses ``<series>:<response>`` (and ``<series>:<feature>`` of
    every other of ``features`` the series' runs carry).
    """
    import numpy as np
    import pandas as pd

    from ..columns import RESPONSE_NAMES, series_column

    names = list(runs)
    first = runs[names[0]].reset_index(drop=True)
    out = pd.DataFrame({"run": first["run"].to_numpy(int),
                        "run_id": [f"{stage}-{int(r):03d}" for r in first["run"]]})
    for k in keys:
        out[k] = first[k].to_numpy(float)
    statuses = np.array([runs[n]["status"].astype(str).to_numpy() for n in names])  # (series, points)
    bad = statuses != "ok"
    out["status"] = [statuses[bad[:, j], j][0] if bad[:, j].any() else "ok" for j in range(statuses.shape[1])]
    msgs = [runs[n]["message"].fillna("").astype(str).to_numpy() for n in names]
    out["message"] = [next((m[j] for m in msgs if m[j]), "") for j in range(len(out))]
    out["wall_s"] = sum(runs[n]["wall_s"].to_numpy(float) for n in names)
    out["run_key"] = ["+".join(str(runs[n]["run_key"].iloc[j]) for n in names) for j in range(len(out))]
    for n in names:
        df = runs[n].reset_index(drop=True)
        for col in ("status", "run_id", "run_key"):
            out[series_column(n, col)] = df[col].to_numpy()
        for r in [*RESPONSE_NAMES, *(f for f in features or () if f not in RESPONSE_NAMES)]:
            out[series_column(n, r)] = df[r].to_numpy(float)
    return out


def dead_series_line(runs: Any) -> str:
    """`` every run of series 'small' failed (24 of 24: <message>)`` for each series of a combined
    table (:func:`combine_runs`) none of whose runs is ok while another series has ok runs; ""
    when there is none (no series, or no series ran ok either). Said where a stage stops for want
    of ok points: the combined status alone read "none of the 24 runs simulated ok"."""
    from ..columns import split_series_column

    cols = [c for c in getattr(runs, "columns", ()) if split_series_column(c)[1] == "status"
            and split_series_column(c)[0] is not None]
    if len(cols) < 2 or not len(runs):
        return ""
    ok = {c: runs[c].astype(str) == "ok" for c in cols}
    dead = [c for c in cols if not ok[c].any()]
    if not dead or len(dead) == len(cols):
        return ""
    parts = []
    for c in dead:
        name = split_series_column(c)[0]
        states = runs[c].astype(str)
        first = next((str(m) for m, st in zip(runs["message"].fillna(""), states) if st != "ok" and str(m)), "")
        parts.append(f"every run of series '{name}' failed ({len(states)} of {len(states)}"
                     + (f", {states.value_counts().idxmax()}: {first}" if first else "") + ")")
    alive = [split_series_column(c)[0] for c in cols if c not in dead]
    return (f"; {', '.join(parts)}, so no point has a result on every series (series {', '.join(alive)} ran ok); "
            f"change that series' [target.series.model] or its curves")


def response_columns(series: "tuple[Series, ...]", features=None) -> list[str]:
    """The combined columns ``<series>:<feature>``, series by series, for each of ``features``
    (``[target] features``; default the crushing point)."""
    from ..columns import RESPONSE_NAMES, series_column

    return [series_column(s.name, r) for s in series for r in (features or RESPONSE_NAMES)]


def column_weights(series: "tuple[Series, ...]", weights, features=None) -> dict[str, float]:
    """Eq. 7 weight of each combined column: the series' weight x the feature's
    (``[inverse] weights``, one per feature of ``features``), normalised to sum 1."""
    from ..columns import RESPONSE_NAMES, series_column
    from ..doe.objective import normalise_weights

    raw = [s.weight * float(w) for s in series for w in weights]
    cols = [series_column(s.name, r) for s in series for r in (features or RESPONSE_NAMES)]
    return dict(zip(cols, normalise_weights(raw, len(raw), "[target.series] weights x [inverse] weights").tolist()))
