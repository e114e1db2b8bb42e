"""The command-template engine: any program that reads a parameter file and writes a result file.

The config names the program and its arguments, with placeholders::

    [engine]
    name = "command"
    command = ["my-dem", "--params", "{params_json}", "--out", "{result_json}"]
    timeout_s = 600

bondcal runs the command once per point, **without a shell** (arguments are passed as they are,
so no quoting or injection issues), in a fresh, empty working folder, with a timeout. A program
given by a relative path is resolved when the engine is made (in a study, from the study folder:
:meth:`CommandEngine.in_folder`); other relative paths in the
arguments are relative to the run's working folder, so give them absolute.

Placeholders (written ``{name}``; a literal brace is ``{{`` or ``}}``)
    ``{params_json}``  path of the input file bondcal writes (schema below)
    ``{result_json}``  path where the program must write its result (schema below)
    ``{workdir}``      the run's fresh working folder (also the current directory)
    ``{run_key}``      the point's hash (16 hex characters), unique per point
    ``{packing_csv}``  path of the run's packing, written into the working folder only when
                       the template uses it: CSV ``x,y,z,r`` in m, the same spheres as the
                       built-in engine (:func:`bondcal.dem.compression.granule_for`)

Input file (``params_json``)::

    {"schema": "bondcal-params/1", "point": {key: SI value}, "model": {key: SI value, ...},
     "run_key": "...", "units": {key: "SI unit"}}

``model`` is the complete parameter set (base model overridden by the point), keys as in
:mod:`bondcal.core.parameters`.

Result file (``result_json``), JSON object::

    {"status": "ok" | "no-crush" | "unstable" | "failed",        (optional, default "ok")
     "crushing_displacement_m": float, "crushing_load_N": float,  (optional, see below)
     "travel_m": [...], "force_top_N": [...], "force_bottom_N": [...],   (optional curve)
     "message": str, "diagnostics": {...},                        (optional)
     "run_key": str}                                              (optional: params_json's, echoed)

Any other key makes the run ``failed`` (a misspelt ``"Status"`` must not leave an ``ok`` run);
put what else the program reports in ``diagnostics``.

With ``status = "ok"`` either both responses are given, or a curve (``travel_m`` and
``force_top_N``) from which the shared :func:`bondcal.core.crushing.detect_crushing` finds them (with
``loading.drop_fraction``); a curve without a crushing point gives ``no-crush``. A non-zero exit
status, a timeout, a missing or invalid result file give a ``failed`` run whose message carries
the tail of the program's stderr — the study goes on with the other points.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import string
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.crushing import detect_crushing
from ..core.errors import BondcalError, EngineError, check_number, suggest
from ..core.io import MAX_NESTING, jsonable, nesting_depth
from ..core.model import Model
from ..core.parameters import PARAMETERS
from ..core.results import RUN_STATUSES, RunResult, implausible_crushing, point_hash
from .base import all_keys_but
from .process import SubprocessEngine, program_in_folder, run_program, stderr_tail

PLACEHOLDERS = ("params_json", "result_json", "workdir", "run_key", "packing_csv")
PARAMS_SCHEMA = "bondcal-params/1"
#: The keys a result file may hold (see the module docstring).
RESULT_KEYS = ("status", "crushing_displacement_m", "crushing_load_N", "travel_m", "force_top_N", "force_bottom_N",
               "message", "diagnostics", "run_key")


def parse_template(command: Sequence[str] | str) -> list[str]:
    """Validate a command template; return it as a list of argument templates.

    Raises
    ------
    EngineError
        Not a non-empty list of strings, an unknown or malformed placeholder (one line, naming it
        and the valid ones), or no ``{result_json}`` anywhere.
    """
    if isinstance(command, str) or not isinstance(command, Sequence) or not command:
        raise EngineError(f"The command engine's 'command' must be a non-empty list of strings, e.g. "
                          f'["my-dem", "--params", "{{params_json}}", "--out", "{{result_json}}"]. Got {command!r} instead.')
    args = []
    used = set()
    for arg in command:
        if not isinstance(arg, str):
            raise EngineError(f"The command engine's 'command' must hold strings only. Got {arg!r} in {list(command)!r}.")
        if "\0" in arg:
            raise EngineError(f"The command engine's argument {arg!r} holds a NUL character, which no program "
                              f"argument can carry.")
        try:
            fields = [f for _, f, spec, conv in string.Formatter().parse(arg) if f is not None]
            specs = [(spec, conv) for _, f, spec, conv in string.Formatter().parse(arg) if f is not None]
        except ValueError as exc:
            raise EngineError(f"Malformed placeholder in command argument {arg!r} ({exc}); write a literal "
                              f"brace as '{{{{' or '}}}}'.") from None
        for f, (spec, conv) in zip(fields, specs):
            if f in PLACEHOLDERS and (spec or conv):  # it read "Unknown placeholder '{result_json}'. Did you mean 'result_json'?"
                raise EngineError(f"Placeholder '{{{f}}}' in command argument {arg!r} takes no conversion or format "
                                  f"({'!' + conv if conv else ':' + spec!r}); write it as '{{{f}}}'.")
            if f not in PLACEHOLDERS:
                raise EngineError(f"Unknown placeholder '{{{f}}}' in command argument {arg!r}.{suggest(f, PLACEHOLDERS)}"
                                  f" Valid placeholders: {', '.join('{' + p + '}' for p in PLACEHOLDERS)}.")
            used.add(f)
        args.append(arg)
    if "result_json" not in used:
        raise EngineError("The command engine's 'command' must contain '{result_json}', where the program "
                          "writes its result.")
    return args


def resolve_program(exe: str) -> str:
    """The program's absolute path (runs happen in their own folder), or a one-line EngineError."""
    path = Path(exe) if os.sep in exe else (Path(shutil.which(exe)) if shutil.which(exe) else None)
    if path is None or not path.exists():
        raise EngineError(f"The command engine's program {exe!r} is not found (not on PATH and not a file).")
    if path.is_dir():
        raise EngineError(f"The command engine's program {exe!r} is a folder, not a program.")
    if not os.access(path, os.X_OK):
        raise EngineError(f"The command engine's program {exe!r} is not executable (chmod +x it, or give its "
                          f"interpreter first: [\"python3\", {exe!r}, ...]).")
    return str(path.resolve()) if os.sep in exe else exe


#: How an argument that is a path inside the study folder starts in a study's settings key
#: (:meth:`CommandEngine.study_key`); no program or PATH name starts so.
IN_STUDY = "<study>/"


def in_study(path: Any, folder: str | os.PathLike) -> str | None:
    """:data:`IN_STUDY` + the path from ``folder`` of ``path`` when it is an absolute path inside
    ``folder`` (links resolved, as :func:`resolve_program` does), else None."""
    if not isinstance(path, str) or not os.path.isabs(path):
        return None
    try:
        rel = Path(path).resolve().relative_to(Path(folder).resolve())
    except (ValueError, OSError, RuntimeError):  # outside the folder; a link loop
        return None
    return IN_STUDY + rel.as_posix()


def literal(arg: Any) -> str | None:
    """The text of a command argument that holds no placeholder (``{{`` read as ``{``), else None."""
    try:
        parts = list(string.Formatter().parse(arg)) if isinstance(arg, str) else None
    except ValueError:  # malformed: parse_template says so
        return None
    return None if parts is None or any(f is not None for _, f, _, _ in parts) else "".join(t for t, *_ in parts)


def keyed_arg(arg: str, folder: str | os.PathLike) -> str:
    """A command argument as a study's settings key writes it: :func:`in_study` when it stands
    for a path inside ``folder``, else as it is."""
    rel = in_study(literal(arg), folder)
    return escaped(rel) if rel else arg


def escaped(text: str) -> str:
    """``text`` as a command argument that stands for itself: a study folder named ``run{1}`` made
    the program's path an unknown placeholder ``{1}``."""
    return text.replace("{", "{{").replace("}", "}}")


def check_env(env: Any) -> dict[str, str]:
    """The ``env`` option as a dict of strings, or a one-line EngineError naming the bad entry."""
    if env is None:
        return {}
    if not isinstance(env, Mapping):
        raise EngineError(f"The command engine's 'env' must be a table of names and values, e.g. "
                          f"env = {{OMP_NUM_THREADS = \"1\"}}. Got {env!r} instead.")
    out = {}
    for k, v in env.items():
        if isinstance(v, (Mapping, list, tuple)) or v is None:
            raise EngineError(f"The command engine's env.{k} must be a string or a number, got {v!r}.")
        k, v = str(k), (str(v).lower() if isinstance(v, bool) else str(v))
        if not k or "=" in k or "\0" in k:
            raise EngineError(f"The command engine's env has an invalid variable name {k!r} (empty, or with '=' or a NUL).")
        if "\0" in v:
            raise EngineError(f"The command engine's env.{k} holds a NUL character, which no environment can carry.")
        out[k] = v
    return out


class CommandEngine(SubprocessEngine):
    """Runs an external program once per point (see the module docstring).

    Parameters
    ----------
    command : list of str
        The program and its arguments, with placeholders.
    timeout_s : float
        Wall-clock limit per run (s); a run past it is killed and stored as ``failed``.
    label : str
        Name of the program and its version, part of the settings key (change it when the program
        changes, so that old results are not reused).
    keep_workdirs : bool
        Keep each run's working folder (under ``work_root``) instead of removing it.
    work_root : path, optional
        Where working folders are made (default: the system temporary folder); a relative
        path is taken from the study folder in a study (from the current folder otherwise).
    env : dict, optional
        Extra environment variables for the program.
    jobs : int
        Runs at the same time (default 1: some programs are licensed per seat); ``workers`` is
        not used.
    """

    name = "command"
    version = "1"
    OPTIONS = ("command", "timeout_s", "label", "keep_workdirs", "work_root", "env", "jobs")
    workdir_with_key = True
    #: Every key reaches the program (``params_json``'s ``model``), which answers for them; refused
    #: are the two that bondcal itself applies around the built-in engine's runs: the force scale
    #: and the packing ensemble.
    MODEL_KEYS = all_keys_but("granule.force_scale", "packing.ensemble")
    #: The program writes the responses: a study refuses a unit slip in them (kN written into
    #: crushing_load_N) before a stage uses them (:mod:`bondcal.study.magnitudes`).
    CHECK_MAGNITUDES = True

    def __init__(self, *, command: Sequence[str], timeout_s: float = 3600.0, label: str = "",
                 keep_workdirs: bool = False, work_root: str | os.PathLike | None = None,
                 env: dict[str, str] | None = None, jobs: int = 1, workers: int | None = None,
                 progress: bool = False):
        self.command = parse_template(command)
        jobs = int(check_number(jobs, "jobs", "the command engine", lo=1, lo_closed=True, integer=True))
        super().__init__(owner="the command engine", timeout_s=timeout_s, keep_workdirs=keep_workdirs,
                         work_root=work_root, parallel=jobs)
        self.jobs = jobs
        self.label = str(label)
        self.env = check_env(env)
        if self.work_root is not None and self.work_root.exists() and not self.work_root.is_dir():
            raise EngineError(f"The command engine's work_root {str(self.work_root)!r} is not a folder.")
        self.uses_packing = any("{packing_csv}" in a.replace("{{", "") for a in self.command)
        program = literal(self.command[0])
        if program is not None:  # its absolute path, as an argument that stands for itself
            self.command[0] = escaped(resolve_program(program))

    @classmethod
    def in_folder(cls, options: Mapping[str, Any], folder: str | os.PathLike) -> dict[str, Any]:
        """``options`` with a relative ``work_root`` and a program given by a relative path
        (``./dem.sh``, ``tools/dem``) taken from ``folder`` (a study's): the program was looked
        for in the folder bondcal started in, where another ``dem.sh`` may be."""
        out = super().in_folder(options, folder)
        cmd = out.get("command")
        program = literal(cmd[0]) if isinstance(cmd, list) and cmd else None
        absolute = program_in_folder(program, folder)
        if absolute != program:
            out["command"] = [escaped(absolute), *cmd[1:]]
        return out

    @classmethod
    def study_key(cls, key: Mapping[str, Any], folder: str | os.PathLike) -> dict[str, Any]:
        """``key`` (a :meth:`settings_key`) with each argument that is a path inside ``folder`` (a
        study's), the program first, and each such ``env`` value, written :data:`IN_STUDY` + its path
        from there: the key of a study's runs must not change when the folder is moved or copied
        (the program's absolute path in it made every stored run unmatched, all simulated again). A
        program outside the folder, or a name found on PATH, keeps its key."""
        out = dict(key)
        if isinstance(key.get("command"), list):
            out["command"] = [keyed_arg(a, folder) for a in key["command"]]
        if isinstance(key.get("env"), Mapping):
            out["env"] = {k: in_study(v, folder) or v for k, v in key["env"].items()}
        return out

    @classmethod
    def rooted_key(cls, key: Mapping[str, Any], folder: str | os.PathLike) -> dict[str, Any]:
        """The inverse of :meth:`study_key`: ``key`` with each :data:`IN_STUDY` path written as the
        absolute path under ``folder``, the key a study's runs had there before study_key."""
        def root(v: Any) -> Any:
            return str(Path(folder, v[len(IN_STUDY):])) if isinstance(v, str) and v.startswith(IN_STUDY) else v

        out = dict(key)
        if isinstance(key.get("command"), list):
            out["command"] = [root(a) for a in key["command"]]
        if isinstance(key.get("env"), Mapping):
            out["env"] = {k: root(v) for k, v in key["env"].items()}
        return out

    def settings_key(self, model: Mapping[str, Any]) -> dict[str, Any]:
        """The command template, the label and ``env``: what decides the numbers besides the point."""
        key = {"engine": self.name, "command": list(self.command), "label": self.label}
        if self.env:  # MY_DEM_MODEL=v2 changes the numbers as an argument would; absent when empty (older keys)
            key["env"] = dict(sorted(self.env.items()))
        if self.uses_packing:
            key["packing_hash"] = self.packing(model).sha256[:16]
        return key

    def base_diagnostics(self, point: dict[str, Any], params: Model) -> dict[str, Any]:
        return {"engine": self.name, "engine_version": self.label or self.version}

    def run_in(self, workdir: Path, point: dict[str, Any], params: Model, diag: dict[str, Any]) -> RunResult:
        """Write ``params.json`` (and ``packing.csv``), run the program, read ``result.json``."""
        key = point_hash(point)
        subs = {
            "params_json": str(workdir / "params.json"),
            "result_json": str(workdir / "result.json"),
            "workdir": str(workdir),
            "run_key": key,
            "packing_csv": str(workdir / "packing.csv"),
        }
        diag["command"] = argv = [a.format(**subs) for a in self.command]
        if self.uses_packing:
            from ..dem.packing import save_packing_csv

            save_packing_csv(self.packing(params), subs["packing_csv"])
        Path(subs["params_json"]).write_text(json.dumps({
            "schema": PARAMS_SCHEMA, "run_key": key, "point": jsonable(point), "model": jsonable(params),
            "units": {k: PARAMETERS[k].unit for k in params if k in PARAMETERS},
        }, indent=1))
        try:
            done = run_program(argv, workdir, {**os.environ, **self.env}, self.timeout_s, self.running)
        except FileNotFoundError:
            raise EngineError(f"The command engine's program {argv[0]!r} is not found.") from None
        except PermissionError:
            raise EngineError(f"The command engine's program {argv[0]!r} is not executable.") from None
        if done.timed_out:
            return RunResult(point=dict(point), status="failed",
                             message=f"timed out after {self.timeout_s:g} s{stderr_tail(done.stderr)}")
        diag["returncode"] = done.returncode
        if done.returncode != 0:
            return RunResult(point=dict(point), status="failed",
                             message=f"{done.status_text()}{stderr_tail(done.stderr)}")
        if not os.path.lexists(subs["result_json"]) and done.stdout.strip():  # it read "wrote no result file" alone
            last = one_line(done.stdout.decode("utf-8", "replace").strip().splitlines()[-1])[:120]
            return RunResult(point=dict(point), status="failed",
                             message=f"the program exited 0 but wrote no result file result.json; its stdout ends with "
                                     f"{last!r}: write the result into the file named by the {{result_json}} "
                                     f"argument{stderr_tail(done.stderr)}")
        return read_result_json(subs["result_json"], point, params, stderr_tail=stderr_tail(done.stderr))


def read_result_json(path: str | os.PathLike, point: dict[str, Any], params: dict[str, Any],
                     stderr_tail: str = "") -> RunResult:
    """Validate a program's result file into a RunResult (``failed`` with the reason if invalid).

    Parameters
    ----------
    path : path
        The ``result_json`` file.
    point : dict
        The design point (SI).
    params : dict
        The complete parameters of the run (``loading.drop_fraction`` is used for curves).
    """
    from ..limits import read_input

    path = Path(path)

    def failed(msg: str) -> RunResult:
        return RunResult(point=dict(point), status="failed", message=f"{msg}{stderr_tail}")

    if not (path.exists() or path.is_symlink()):
        return failed(f"the program exited 0 but wrote no result file {path.name}")
    if path.is_symlink():  # a link to one shared file: runs at the same time would read each other's result
        return failed(f"{path.name} is a symbolic link (to {os.readlink(path)!r}), not a file; write the result "
                      f"into the run's own file (a shared file mixes the results of runs made at the same time)")
    try:  # a regular file of at most BONDCAL_MAX_DATA_BYTES: not a pipe, /dev/zero or 10 GB; bytes, so
        # that json tells UTF-8 (with the BOM .NET writes), UTF-16 (PowerShell 5's Out-File) and UTF-32
        # apart, as RFC 8259 readers do (a BOM or UTF-16 made every run fail as "not valid JSON")
        data = json.loads(read_input(path, "result file of the command engine"), object_pairs_hook=_Object)
    except FileNotFoundError:
        return failed(f"the program exited 0 but wrote no result file {path.name}")
    except BondcalError as exc:
        return failed(str(exc))
    except (ValueError, UnicodeDecodeError) as exc:
        return failed(f"{path.name} is not valid JSON ({exc})")
    except RecursionError:  # json recurses once per level of brackets
        return failed(f"{path.name}: JSON nested more than {MAX_NESTING} deep")
    if nesting_depth(data) > MAX_NESTING:
        return failed(f"{path.name}: JSON nested more than {MAX_NESTING} deep")
    if not isinstance(data, dict):
        return failed(f"{path.name} must hold a JSON object, got {type(data).__name__}")
    if data.twice:  # {"crushing_load_N": 58, "crushing_load_N": 0.058}: the last one was stored, silently
        return failed(f"{path.name}: key {data.twice!r} is given twice; give each key once")
    unknown = sorted(set(data) - set(RESULT_KEYS))
    if unknown:  # a typo ('Status', 'crushing_load_kN') must not leave an ok run with a default
        return failed(f"{path.name}: unknown key {unknown[0]!r}.{suggest(unknown[0], RESULT_KEYS)} Valid keys: "
                      f"{', '.join(RESULT_KEYS)} (anything else belongs in 'diagnostics')")
    if "run_key" in data and data["run_key"] != point_hash(point):  # the params_json's, echoed back
        return failed(f"{path.name}: run_key {data['run_key']!r} is not this run's ({point_hash(point)}); "
                      f"was it written for another run?")
    status = data.get("status", "ok")
    if status not in RUN_STATUSES:
        return failed(f"{path.name}: unknown status {status!r}; valid: {', '.join(RUN_STATUSES)}")
    message = one_line(str(data.get("message", "")))  # printed in the stage's error lines
    diagnostics = data.get("diagnostics", {})
    if not isinstance(diagnostics, dict):
        return failed(f"{path.name}: 'diagnostics' must be an object")
    curves = {}
    for k in ("travel_m", "force_top_N", "force_bottom_N"):
        if data.get(k) is not None:
            # "0.1" or true is refused here as in the responses: numpy turned them into numbers, silently
            odd = next((v for v in data[k] if isinstance(v, (str, bool))), None) if isinstance(data[k], list) else None
            if odd is not None:
                return failed(f"{path.name}: '{k}' must be a list of numbers, got {_short(odd)} in it")
            try:
                a = np.asarray(data[k], dtype=float)
            except (TypeError, ValueError, OverflowError):  # OverflowError: an integer of 400 digits
                return failed(f"{path.name}: '{k}' must be a list of numbers")
            if a.ndim != 1 or not np.all(np.isfinite(a)):
                return failed(f"{path.name}: '{k}' must be a flat list of finite numbers")
            curves[k] = a
    n = {a.size for a in curves.values()}
    if len(n) > 1:
        return failed(f"{path.name}: travel_m, force_top_N and force_bottom_N differ in length")
    common = dict(point=dict(point), message=message, diagnostics=diagnostics, **curves)
    if status != "ok":
        return RunResult(status=status, **{**common, "message": message or status})
    have = [k for k in ("crushing_displacement_m", "crushing_load_N") if data.get(k) is not None]
    if len(have) == 2:
        vals = {}
        for k in have:
            v = data[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v) or v <= 0:
                return failed(f"{path.name}: '{k}' must be a positive number, got {_short(v)}")
            vals[k] = float(v)
        why = implausible_crushing(vals["crushing_displacement_m"], vals["crushing_load_N"], params)
        if why:
            return failed(f"{path.name}: {why}")
        return RunResult(status="ok", **vals, **common)
    if len(have) == 1:
        return failed(f"{path.name}: gives {have[0]} but not the other response")
    if "travel_m" in curves and "force_top_N" in curves:
        try:  # an empty curve, one sample: this run's problem, not every point's
            cp = detect_crushing(curves["travel_m"], curves["force_top_N"],
                                 drop_fraction=float(params.get("loading.drop_fraction", 0.3)), source=path.name)
        except BondcalError as exc:
            return failed(str(exc))
        if not cp.found:
            return RunResult(status="no-crush", **{**common, "message": cp.reason})
        why = implausible_crushing(cp.displacement_m, cp.load_N, params)
        if why:
            return failed(f"{path.name}: the curve's {why}")
        return RunResult(status="ok", crushing_displacement_m=cp.displacement_m, crushing_load_N=cp.load_N, **common)
    return failed(f"{path.name}: status ok but neither crushing_displacement_m/crushing_load_N nor a "
                  f"travel_m/force_top_N curve")


class _Object(dict):
    """A JSON object that remembers the first key it was given twice (``twice``, else None): JSON
    keeps the last value, so a result file could say two things and be read as one."""

    def __init__(self, pairs: list[tuple[str, Any]]) -> None:
        super().__init__(pairs)
        self.twice: str | None = None
        seen: set[str] = set()
        for k, _ in pairs if len(self) < len(pairs) else ():
            if k in seen:
                self.twice = k
                break
            seen.add(k)


#: Characters of a program's ``message`` kept (it is printed in the stage's error lines).
MESSAGE_CHARS = 400


def one_line(text: str) -> str:
    """``text`` on one line, at most :data:`MESSAGE_CHARS` characters (a 5 MB message, or one with
    newlines, was stored and printed whole in the line that stops a stage)."""
    text = " | ".join(ln.strip() for ln in text.splitlines() if ln.strip())
    return text if len(text) <= MESSAGE_CHARS else text[:MESSAGE_CHARS] + f"... ({len(text)} characters)"


def _finite(v: int | float) -> bool:
    """Whether a JSON number is a finite float (an integer of 400 digits is not: it overflows)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _short(v: Any) -> str:
    """``repr(v)``, at most 40 characters (an integer of 400 digits)."""
    text = repr(v)
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} characters)"
