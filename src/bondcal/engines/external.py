"""The external engine: any simulator bondcal cannot drive (EDEM...), by file exchange.

bondcal plans the runs, the user runs them in their own program, bondcal reads the results back
and the study carries on. Three file formats, all plain text, one module each:

Design file (:mod:`bondcal.engines.external_design`, ``bondcal export-design``)
    CSV, one row per run: ``run_id`` and one column per factor with a units row.

Results table (:mod:`bondcal.engines.results_table`)
    A header row with a ``run_id`` column and the two responses, with their units.

Force export (:mod:`bondcal.engines.force_export`), one file per run
    A text table of time, platen position and force, as EDEM Analyst writes it; the shared
    crushing-point detector turns it into responses.

This module holds the engine, which reads both kinds of files back (:meth:`ExternalEngine.read_files`).
Their functions are also importable from here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..core.errors import ConfigError, EngineError, InputFileError, check_number, suggest
from ..core.parameters import PARAMETERS
from ..core.results import RunResult, implausible_crushing
from ..core.units import si_factor
from .base import ALL_MODEL_KEYS
from .external_design import display_unit, write_design, write_results_template
from .force_export import ForceCurve, read_force_export, result_from_curve, run_id_of_file
from .results_table import _RESPONSE_SI, RESPONSE_COLUMNS, is_results_table, read_results_table

__all__ = ["ExternalEngine", "ForceCurve", "RESPONSE_COLUMNS", "display_unit", "is_results_table",
           "read_force_export", "read_results_table", "result_from_curve", "run_id_of_file", "write_design",
           "write_results_template"]



def _check_option_types(units: Any, delimiter: Any, columns: Mapping[str, Any], column_units: Mapping[str, Any]) -> None:
    """One line for an option of the wrong kind (they were AttributeError/ValueError tracebacks,
    or a delimiter of ';;' that failed only when a file was read)."""
    def bad(name: str, want: str, value: Any) -> ConfigError:
        return ConfigError(f"The external engine's '{name}' must be {want}. Got {value!r} instead.")

    if units is not None and not (isinstance(units, Mapping) and all(isinstance(u, str) for u in units.values())):
        raise bad("units", 'a table of key = "unit", e.g. units = {"bond.radius" = "mm"}', units)
    if delimiter is not None and not (isinstance(delimiter, str) and len(delimiter) == 1):
        raise bad("delimiter", 'one character (",", ";", "\\t" or " ")', delimiter)
    for name, col in columns.items():
        if col is None or isinstance(col, str):
            continue
        if isinstance(col, bool) or not isinstance(col, int) or col < 0:
            raise bad(name, "a header label (or a unique part of it) or a 0-based column index", col)
    for name, u in column_units.items():
        if u is not None and not isinstance(u, str):
            raise bad(name, 'a unit name, e.g. "mm"', u)

class ExternalEngine:
    """Engine whose runs happen outside bondcal (EDEM or any program), by file exchange.

    ``evaluate`` does not simulate: the runs of a stage are written with
    ``bondcal export-design`` and read back with ``bondcal import-results``; until then they are
    pending. The options say how to read the files back.

    Parameters
    ----------
    label : str
        Name of the simulator ("EDEM 2022.1"), part of the settings key: results of different
        simulators are kept apart.
    units : dict
        Factor key (or ``crushing_displacement``/``crushing_load``) -> unit in the design and
        results files; defaults :data:`bondcal.core.units.DISPLAY_UNITS`.
    delimiter : str
        Delimiter of written designs (``,``) and of read files (detected when not given).
    time_column, position_column, force_column : int or str
        Force-export columns, by header label (or a unique part of it) or 0-based index.
    time_unit, position_unit, force_unit : str
        Their units, where the export's header does not write them (default s, m, N); where it
        does, a given one must agree.
    force_sign : {"abs", "+", "-"}
        See :func:`read_force_export`.
    contact_threshold_N : float
        Force that defines first contact in force exports (N).
    """

    name = "external"
    version = "1"
    OPTIONS = ("label", "units", "delimiter", "time_column", "position_column", "force_column", "time_unit",
               "position_unit", "force_unit", "force_sign", "contact_threshold_N")
    #: The pipeline checks this: an engine that does not simulate leaves runs pending.
    simulates = False
    #: Every key: it simulates nothing, and every key reaches the person who runs the model
    #: (``bondcal export-design`` writes the factors and model.json); what is imported is what
    #: that model reports, force scale and packing ensemble included.
    MODEL_KEYS = ALL_MODEL_KEYS

    def __init__(self, *, label: str = "external", units: Mapping[str, str] | None = None,
                 delimiter: str | None = None, time_column: int | str | None = None,
                 position_column: int | str | None = None, force_column: int | str | None = None,
                 time_unit: str | None = None, position_unit: str | None = None, force_unit: str | None = None,
                 force_sign: str = "abs", contact_threshold_N: float = 0.05,
                 workers: int | None = None, progress: bool = False):
        _check_option_types(units, delimiter, {"time_column": time_column, "position_column": position_column,
                                               "force_column": force_column},
                            {"time_unit": time_unit, "position_unit": position_unit, "force_unit": force_unit})
        self.label = str(label)
        self.units = dict(units or {})
        for key, u in self.units.items():
            si = _RESPONSE_SI.get(key) or (PARAMETERS[key].unit if key in PARAMETERS else None)
            if si is None:
                raise ConfigError(f"Unknown key '{key}' in the external engine's units.{suggest(key, [*PARAMETERS, *_RESPONSE_SI])}")
            si_factor(u, si, f"'{key}' in the external engine's units")
        self.delimiter = delimiter
        self.columns = {"time": time_column, "position": position_column, "force": force_column}
        self.column_units = {"time": time_unit, "position": position_unit, "force": force_unit}
        for role, si in (("time", "s"), ("position", "m"), ("force", "N")):
            if self.column_units[role] is not None:
                si_factor(self.column_units[role], si, f"the external engine's {role}_unit")
        if force_sign not in ("abs", "+", "-"):
            raise ConfigError(f"The 'force_sign' parameter of the external engine must be one of 'abs', '+', '-'. "
                              f"Got {force_sign!r} instead.")
        self.force_sign = force_sign
        self.contact_threshold_N = float(check_number(contact_threshold_N, "contact_threshold_N",
                                                      "the external engine", lo=0, unit="N"))

    def settings_key(self, model: dict[str, Any]) -> dict[str, Any]:
        """Engine name and the simulator label (how files are read does not change the physics)."""
        return {"engine": self.name, "label": self.label}

    def evaluate(self, model: dict[str, Any], points: list[dict[str, Any]]) -> list[RunResult]:
        """Refuse: external runs are exported and imported, never simulated here."""
        raise EngineError(
            f"The external engine does not run simulations; {len(points)} run(s) are pending: write them with "
            f"'bondcal export-design DIR --stage STAGE', run them in {self.label}, and read the results "
            f"back with 'bondcal import-results DIR FILES...'.")

    def read_files(self, files: Sequence[str | Path], points: Mapping[str, Mapping[str, Any]], model: Mapping[str, Any],
                   *, allow_no_crush: bool = False, warnings: list[str] | None = None) -> dict[str, RunResult]:
        """Read results tables and force exports for the given runs; all files or nothing.

        Parameters
        ----------
        files : sequence of path
            Results tables (recognised by their ``run_id`` column) and force exports (one per run,
            named after the run id).
        points : dict run id -> point
            The runs that may be imported.
        model : dict
            The base model: ``loading.platen_speed`` and ``loading.drop_fraction`` are used for
            force exports.
        warnings : list, optional
            Gets a line for each results table whose rows could not be checked against the
            design's factor values (:func:`read_results_table`).

        Returns
        -------
        dict
            Run id -> RunResult.

        Raises
        ------
        InputFileError
            Any problem in any file, or a run given twice across files.
        """
        out: dict[str, RunResult] = {}
        origin: dict[str, str] = {}
        ids = list(points)
        given: dict[Path, Path] = {}
        for f in files:
            f = Path(f)
            try:
                real = f.resolve()
            except (OSError, RuntimeError):  # a link loop (a RuntimeError traceback): the reader names it
                real = f.absolute()
            same = given.setdefault(real, f)
            if same is not f:  # read "run X is also in" the very same file
                raise InputFileError(f"{f}: the same file is given twice (also as {same}); give each file once.")
            if is_results_table(f):
                got = read_results_table(f, points, units=self.units, delimiter=self.delimiter, warnings=warnings)
            else:
                rid = run_id_of_file(f, ids)
                params = {**model, **points[rid]}  # a factor may be the platen speed itself
                curve = read_force_export(f, columns=self.columns, units=self.column_units,
                                          platen_speed_m_s=float(params.get("loading.platen_speed", 0.0)) or None,
                                          delimiter=self.delimiter, force_sign=self.force_sign)
                got = {rid: result_from_curve(points[rid], curve,
                                              drop_fraction=float(params.get("loading.drop_fraction", 0.3)),
                                              contact_threshold_N=self.contact_threshold_N, source=str(f),
                                              run_id=rid, allow_no_crush=allow_no_crush)}
                got[rid].diagnostics.setdefault("units", {"crushing_displacement_m": curve.units.get("position", "m"),
                                                          "crushing_load_N": curve.units["force"]})
            for rid, res in got.items():
                if rid in out:
                    raise InputFileError(f"{f}: run {rid} is also in {origin[rid]}; give each run once.")
                why = implausible_crushing(res.crushing_displacement_m, res.crushing_load_N,
                                           {**model, **points[rid]}) if res.status == "ok" else None
                if why:  # 1e308 N, or mm read as m: refused at the edge, never stored
                    raise InputFileError(f"{f}: run {rid}: {why}")
                res.diagnostics.setdefault("engine_version", self.label)
                out[rid] = res
                origin[rid] = str(f)
        return out
