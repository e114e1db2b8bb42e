"""The Yade engine: the same compression test run by Yade (Debian ``yade``, 2023.02a).

For every point bondcal writes the packing and the mapped parameters to a JSON file in a fresh
working folder, runs ``yade -x -n -j 1 yade_script.py input.json output.json`` as a subprocess
with a timeout, and turns the recorded platen forces into a :class:`RunResult` with the shared
crushing-point detector. Install Yade with ``apt-get install -y yade python3-yade``.

The same test as the built-in engine
------------------------------------
* Packing: the built-in engine's spheres (:func:`bondcal.dem.compression.granule_for`, through
  :class:`bondcal.engines.process.SubprocessEngine`: the same ``packing_hash``); bottom platen touching the lowest sphere, top platen
  ``loading.initial_gap`` above the highest, moving down at ``loading.platen_speed``.
* Time step: :func:`bondcal.dem.materials.time_step` (the same step as the built-in engine).
* Stop rule: as the built-in engine — ``loading.stop_travel_after_crush`` past the first drop of
  ``loading.drop_fraction``, or ``loading.max_travel`` after first contact.
* Platens are fixed spheres of 1 m radius: Yade's Hertz-Mindlin takes the effective radius
  ``R1 R2 / (R1 + R2)`` even for walls and boxes (``r / 2`` instead of ``r``); a 1 m sphere is
  flat within ``r / 1 m`` (0.025 % for 0.25 mm spheres).

Mapping of the five bond parameters to Yade's cohesive contacts
--------------------------------------------------------------
Bonds are ``CohFrictPhys`` interactions (``CohFrictMat``, ``Ip2_CohFrictMat_CohFrictMat_CohFrictPhys``
with ``setCohesionNow`` on one step with ``interactionDetectionFactor = packing.contact_radius_ratio``,
``Law2_ScGeom6D_CohFrictPhys_CohesionMoment`` with the incremental moment form). After that step
each bond's values are set from the parallel bond (paper eq. 1-2), ``A = pi RB^2``,
``J = pi RB^4 / 2``:

==============================  ===========================  =================================
Yade                            parallel bond                 from
==============================  ===========================  =================================
``kn`` (N/m)                    ``Sn A``                      X1, X5
``ks`` (N/m)                    ``St A``                      X2, X5
``kr`` bending (N m/rad)        ``Sn J / 2``                  X1, X5
``ktw`` twisting (N m/rad)      ``St J``                      X2, X5
``normalAdhesion`` (N)          ``sigma_c A``                 X3, X5
``shearAdhesion`` (N)           ``tau_c A``                   X4, X5
==============================  ===========================  =================================

Where the models differ (so Yade and the built-in engine do not give the same crushing values on
a bonded granule, and are not expected to):

* Failure. The parallel bond breaks when ``-Fn/A + 2|Mt| RB/J >= sigma_c`` or
  ``|Ft|/A + |Mn| RB/J >= tau_c`` (eq. 3): bending adds to the tensile stress and twisting to the
  shear stress. Yade's cohesive law breaks on the force alone: tension ``-Fn > sigma_c A`` (the
  interaction is erased) or shear ``|Fs| > tau_c A`` (``cohesionDisablesFriction``, ``fragile``:
  cohesion is lost, a frictional contact with the bond's stiffness remains). Moments never
  break a Yade bond, so Yade bonds are stronger in bending.
* Compression. A parallel bond acts beside the Hertz-Mindlin contact of overlapping spheres; a
  Yade cohesive interaction is one linear spring, ``kn (un - un0)``, in tension and compression,
  with no Hertz part while bonded.
* Unbonded particle-particle contacts (new contacts and broken bonds) are Yade's linear
  ``CohFrictPhys``: ``kn = 2 E1 r1 E2 r2 / (E1 r1 + E2 r2)``, ``ks = nu kn``, no damping, no
  rolling friction — Yade has no Hertz-Mindlin for a ``CohFrictMat`` pair. The built-in engine
  uses Hertz-Mindlin with restitution damping and rolling friction there.
* Particle-platen contacts are Hertz-Mindlin in both (``Ip2_FrictMat_FrictMat_MindlinPhys`` with
  the damping ratio ``sqrt(5/6) |beta|`` of the restitution, which is EDEM's damping; the
  friction ``platen.static_friction``); Yade's Mindlin shear stiffness uses mean moduli, and it
  has no rolling friction here.
* Bonds carry no damping in either.
* ``packing.break_beyond_contact_radius = 1`` (break a bond once its contact spheres separate)
  has no Yade counterpart; the default (0) is the same in both.

A model key with no counterpart here is refused, not ignored, when a study gives it
(:attr:`YadeEngine.MODEL_KEYS`, docs/engines.md "Model keys").
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..core.crushing import detect_crushing
from ..core.errors import BondcalError, EngineError, check_number
from ..core.model import Model
from ..core.results import RunResult, implausible_crushing
from ..limits import read_input
from .base import all_keys_but
from .process import SubprocessEngine, check_flag, program_in_folder, run_program, stderr_tail

INSTALL_HINT = "install it with 'apt-get install -y yade python3-yade' (Debian/Ubuntu), or choose another engine"
PLATEN_RADIUS_M = 1.0


def script_text() -> str:
    """The Yade script run for every point (``yade_script.py`` beside this module)."""
    return resources.files(__package__).joinpath("yade_script.py").read_text()


def find_yade(binary: str = "yade") -> str:
    """Path of the Yade executable, or a one-line EngineError saying how to install it."""
    if not isinstance(binary, str) or not binary.strip():  # was a TypeError traceback
        raise EngineError(f"The Yade engine's 'binary' must be a program name or path, e.g. \"yade\". Got {binary!r}.")
    path = shutil.which(binary)
    if path is None and os.sep in binary:  # a path given: say what is wrong with it, not "not on PATH"
        p = Path(binary)
        what = ("is a folder" if p.is_dir() else "is not executable" if p.exists() else "does not exist")
        raise EngineError(f"The Yade engine's binary '{binary}' {what}; give the yade program (e.g. /usr/bin/yade), "
                          f"or {INSTALL_HINT}.")
    if path is None:
        raise EngineError(f"Yade is not installed (no '{binary}' on PATH); {INSTALL_HINT}.")
    # absolute: runs happen in their own folder (a relative './yade' was 'No such file or directory' there)
    return str(Path(path).absolute()) if os.sep in binary else path


def yade_version(binary: str) -> str:
    """``yade --version``'s version string ("2023.02a"): its ``Yade version:`` line, else the first
    line naming a version (a warning printed before it must not become the version, which is part
    of the settings key). Asked as a run is (:func:`run_program`): stdin closed (a binary that reads
    it does not wait on the terminal), only the last MiB of its output kept (a binary that ignores
    ``--version`` and prints was held whole in memory for up to 60 s), its session killed after."""
    try:
        done = run_program([binary, "--version"], os.getcwd(), dict(os.environ), 60.0)
    except OSError as exc:
        raise EngineError(f"Yade ('{binary}') does not start ({exc}); {INSTALL_HINT}.") from None
    if done.timed_out:
        raise EngineError(f"Yade ('{binary}') does not start (its --version did not end within 60 s); "
                          f"{INSTALL_HINT}.")
    out = done.stdout.decode("utf-8", "replace")
    lines = out.splitlines()
    for line in [ln for ln in lines if ln.strip().lower().startswith("yade")] + lines:
        if "version" in line.lower():
            return line.split(":", 1)[-1].strip()
    return out.strip() or "unknown"


def bond_mapping(params: dict[str, Any], bond_radius_m: float | None = None) -> dict[str, float]:
    """Yade ``CohFrictPhys`` values of one bond from the parallel-bond parameters (SI).

    ``bond_radius_m`` is the bonded disk radius actually used (default ``bond.radius``; the
    engine passes :func:`bondcal.dem.compression.bond_radius_of`, which applies
    ``packing.bond_radius_reference`` as the built-in engine does).

    Returns
    -------
    dict
        ``kn_N_m = Sn A``, ``ks_N_m = St A``, ``kr_Nm_rad = Sn J / 2``, ``ktw_Nm_rad = St J``,
        ``normal_adhesion_N = sigma_c A``, ``shear_adhesion_N = tau_c A``, with ``A = pi RB^2``,
        ``J = pi RB^4 / 2`` (paper eq. 2).
    """
    rb = float(params["bond.radius"] if bond_radius_m is None else bond_radius_m)
    sn = float(params["bond.normal_stiffness_per_area"])
    st = float(params["bond.shear_stiffness_per_area"])
    area = math.pi * rb**2
    polar = math.pi * rb**4 / 2.0
    return {
        "kn_N_m": sn * area,
        "ks_N_m": st * area,
        "kr_Nm_rad": sn * polar / 2.0,
        "ktw_Nm_rad": st * polar,
        "normal_adhesion_N": float(params["bond.critical_normal_stress"]) * area,
        "shear_adhesion_N": float(params["bond.critical_shear_stress"]) * area,
    }


def yade_input(params: dict[str, Any], packing, *, bonded: bool = True, platen_radius_m: float = PLATEN_RADIUS_M,
               max_wall_s: float | None = None) -> dict[str, Any]:
    """Everything the Yade script needs for one run (JSON-serialisable, SI)."""
    from ..dem.compression import bond_radius_of
    from ..dem.materials import CONTACT_THRESHOLD_N, damping_factor, time_step, youngs_modulus
    from ..dem.packing import z_extent

    z_min, z_max = z_extent(packing)
    rb = bond_radius_of(params)
    ts = time_step(params, packing.radii, rb)
    return {
        "spheres": np.column_stack([packing.positions, packing.radii]).tolist(),
        "z_min_m": z_min,
        "z_max_m": z_max,
        "platen_radius_m": platen_radius_m,
        "particle": {
            "young_Pa": youngs_modulus(params["particle.shear_modulus"], params["particle.poisson_ratio"]),
            "poisson_ratio": params["particle.poisson_ratio"],
            "density_kg_m3": params["particle.density"],
            "friction": params["particle.static_friction"],
        },
        "platen": {
            "young_Pa": youngs_modulus(params["platen.shear_modulus"], params["platen.poisson_ratio"]),
            "poisson_ratio": params["platen.poisson_ratio"],
            "density_kg_m3": params["platen.density"],
            "friction": params["platen.static_friction"],
            # Yade's cn = 2 betan sqrt(m kn) equals EDEM's 2 sqrt(5/6) |beta| sqrt(m kn)
            "damping_ratio": damping_factor(params["platen.restitution"]) / 2.0,
        },
        "bond": {
            "enabled": bool(bonded),
            "contact_radius_ratio": params["packing.contact_radius_ratio"],
            "normal_strength_Pa": params["bond.critical_normal_stress"],
            "shear_strength_Pa": params["bond.critical_shear_stress"],
            "bond_radius_m": rb,
            **bond_mapping(params, rb),
        },
        "loading": {
            "dt_s": ts.dt_s,
            "platen_speed_m_s": params["loading.platen_speed"],
            "initial_gap_m": params["loading.initial_gap"],
            "record_every": int(params["loading.record_every"]),
            "drop_fraction": params["loading.drop_fraction"],
            "contact_threshold_N": CONTACT_THRESHOLD_N,
            "stop_travel_after_crush_m": params["loading.stop_travel_after_crush"],
            "max_travel_m": params["loading.max_travel"],
        },
        "max_wall_s": max_wall_s if max_wall_s is not None else 1e9,
    }


class YadeEngine(SubprocessEngine):
    """Runs each point in Yade (see the module docstring for the model mapping).

    Parameters
    ----------
    binary : str
        Yade executable (``yade``; Debian also ships ``yade-double`` etc.).
    timeout_s : float
        Wall-clock limit per run (s); a run past it is killed and stored as ``failed``.
    bonded : bool
        Form bonds (False: an unbonded packing, for validation).
    keep_workdirs : bool
        Keep each run's folder (input.json, output.json, the script, Yade's log).
    work_root : path, optional
        Where run folders are made (default: the system temporary folder); a relative
        path is taken from the study folder in a study (from the current folder otherwise).
    workers : int, optional
        Yade processes run at the same time (each single-threaded); the executors pass the
        study's core count (None: 1). Results do not depend on it.

    Raises
    ------
    EngineError
        When Yade is not installed, with how to install it.
    """

    name = "yade"
    OPTIONS = ("binary", "timeout_s", "bonded", "keep_workdirs", "work_root")
    workdir_prefix = "yade-"
    #: What :func:`yade_input` and the packing use. Refused: what Yade's cohesive law has no
    #: counterpart for (bond variants, breaking beyond the contact radius, particle damping and
    #: rolling friction) and what the built-in engine does around its runs (force scale, ensembles).
    MODEL_KEYS = all_keys_but(
        "packing.break_beyond_contact_radius", "packing.ensemble", "particle.restitution",
        "particle.rolling_friction", "platen.rolling_friction", "bond.lifecycle", "bond.apply_torques",
        "bond.rotate_stored", "bond.breakage", "granule.force_scale")

    def __init__(self, *, binary: str = "yade", timeout_s: float = 3600.0, bonded: bool = True,
                 keep_workdirs: bool = False, work_root: str | os.PathLike | None = None,
                 workers: int | None = None, progress: bool = False):
        parallel = int(check_number(workers if workers is not None else 1, "workers", "the Yade engine",
                                    lo=1, lo_closed=True, integer=True))
        self.binary = find_yade(binary)
        self.version = yade_version(self.binary)
        super().__init__(owner="the Yade engine", timeout_s=timeout_s, keep_workdirs=keep_workdirs,
                         work_root=work_root, parallel=parallel)
        self.workers = parallel
        self.bonded = check_flag(bonded, "bonded", "the Yade engine")
        self._script = script_text()

    @classmethod
    def in_folder(cls, options: Mapping[str, Any], folder: str | os.PathLike) -> dict[str, Any]:
        """``options`` with a relative ``work_root`` and a ``binary`` given by a relative path
        (``tools/yade``) taken from ``folder`` (a study's): it was looked for in the folder bondcal
        started in ('does not exist')."""
        out = super().in_folder(options, folder)
        if "binary" in out:
            out["binary"] = program_in_folder(out["binary"], folder)
        return out

    def settings_key(self, model: Mapping[str, Any]) -> dict[str, Any]:
        """Yade's version, the script's hash, the packing's hash and the bond switch."""
        return {"engine": self.name, "version": self.version, "bonded": self.bonded,
                "script_sha256": hashlib.sha256(self._script.encode()).hexdigest()[:16],
                "packing_hash": self.packing(model).sha256[:16]}

    def base_diagnostics(self, point: dict[str, Any], params: Model) -> dict[str, Any]:
        packing = self.packing(params)
        return {"engine": self.name, "engine_version": self.version, "packing_hash": packing.sha256[:16],
                "n_particles": packing.n}

    def run_in(self, workdir: Path, point: dict[str, Any], params: Model, diag: dict[str, Any]) -> RunResult:
        """Write ``input.json`` and the script, run Yade, read ``output.json``."""
        inp = yade_input(params, self.packing(params), bonded=self.bonded, max_wall_s=self.timeout_s)
        (workdir / "input.json").write_text(json.dumps(inp))
        (workdir / "yade_script.py").write_text(self._script)
        argv = [self.binary, "-x", "-n", "-j", "1", "yade_script.py", "input.json", "output.json"]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        env.pop("DISPLAY", None)
        # the script stops itself at timeout_s (counted once Yade has started); the grace is for
        # Yade's start-up and the output file
        done = run_program(argv, workdir, env, self.timeout_s + min(30.0, 0.25 * self.timeout_s), self.running)
        if done.timed_out:
            return RunResult(point=dict(point), status="failed",
                             message=f"Yade timed out after {self.timeout_s:g} s{stderr_tail(done.stderr)}")
        if self.keep_workdirs:
            (workdir / "yade.log").write_bytes(done.stdout + b"\n--- stderr ---\n" + done.stderr)
        result = workdir / "output.json"
        tail = stderr_tail(done.stderr or done.stdout)
        if done.returncode != 0:
            return RunResult(point=dict(point), status="failed", message=f"Yade {done.status_text()}{tail}")
        if not result.is_file():
            return RunResult(point=dict(point), status="failed",
                             message=f"Yade exited 0 but wrote no output.json (is '{self.binary}' Yade?){tail}")
        try:  # written by bondcal's script, but the binary may be anything: a failed run, never a traceback
            out = json.loads(read_input(result, "Yade's output.json"))  # a regular file, size-bounded
            return result_from_output(out, point, params)
        except BondcalError as exc:
            return RunResult(point=dict(point), status="failed", message=f"Yade's output.json: {exc}{tail}")
        except (ValueError, TypeError, KeyError, IndexError, AttributeError, RecursionError,
                UnicodeDecodeError, OverflowError) as exc:  # OverflowError: an integer of 400 digits
            return RunResult(point=dict(point), status="failed",
                             message=f"Yade's output.json cannot be read ({type(exc).__name__}: {exc}){tail}")


def result_from_output(out: dict[str, Any], point: dict[str, Any], params: dict[str, Any]) -> RunResult:
    """RunResult from the Yade script's output (travel from first contact, shared detector)."""
    from ..dem.materials import CONTACT_THRESHOLD_N

    x = np.asarray(out["travel_m"], dtype=float)
    ft = np.asarray(out["force_top_N"], dtype=float)
    fb = np.asarray(out["force_bottom_N"], dtype=float)
    ke = np.asarray(out.get("kinetic_energy_J", []), dtype=float)
    diag = {k: out[k] for k in ("n_particles", "n_bonds_formed", "n_bonds_broken", "steps",
                                "simulated_time_s", "dt_s", "stopped", "yade_wall_s") if k in out}
    if not (x.ndim == ft.ndim == fb.ndim == 1 and x.size == ft.size == fb.size):
        raise ValueError(f"travel_m, force_top_N and force_bottom_N differ in shape "
                         f"({x.shape}, {ft.shape}, {fb.shape})")
    if out.get("stopped") == "unstable" or not all(np.all(np.isfinite(a)) for a in (x, ft, fb)):
        return RunResult(point=dict(point), status="unstable", message="non-finite platen travel or force in Yade",
                         diagnostics=diag)
    cp = detect_crushing(x, ft, drop_fraction=float(params["loading.drop_fraction"]),
                         contact_threshold_N=CONTACT_THRESHOLD_N, source="Yade output")
    x0 = x[cp.contact_index] if cp.contact_index >= 0 else 0.0
    diag["first_contact_travel_m"] = float(x0)  # top platen travel from its start to first contact
    if cp.contact_index >= 0 and ke.size == x.size:
        c = cp.contact_index
        work = np.concatenate([[0.0], np.cumsum(0.5 * (ft[c + 1:] + ft[c:-1]) * np.diff(x[c:]))])
        end = cp.peak_index + 1 if cp.found else x.size
        ratio = ke[c:end] / np.maximum(work[: end - c], 1e-300)
        diag["kinetic_to_work_ratio"] = float(np.max(ratio[1:])) if ratio.size > 1 else float("nan")
    common = dict(point=dict(point), travel_m=x - x0, force_top_N=ft, force_bottom_N=fb, diagnostics=diag)
    if out.get("stopped") == "max_wall_s":
        return RunResult(status="failed", message="Yade run stopped at the engine's timeout_s", **common)
    if not cp.found:
        return RunResult(status="no-crush", message=cp.reason, **common)
    diag["force_mismatch"] = float(abs(ft[cp.peak_index] - fb[cp.peak_index]) / max(ft[cp.peak_index], 1e-300))
    why = implausible_crushing(cp.displacement_m, cp.load_N, params)
    if why:  # a diverging run, or a binary that is not bondcal's script: never an ok run
        return RunResult(status="failed", message=f"Yade output: {why}", **common)
    return RunResult(status="ok", crushing_displacement_m=cp.displacement_m, crushing_load_N=cp.load_N, **common)
