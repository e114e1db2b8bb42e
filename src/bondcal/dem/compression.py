"""The uniaxial compression test of one bonded granule: set up, run (batched), read back.

Glue between the parameter dicts of :mod:`bondcal.core.parameters` and the kernels of
:mod:`bondcal.dem.kernels`:

* :func:`run_batch` runs B design points on one packing, one compiled call a point
  (:func:`bondcal.dem.kernels.compress_point`, which releases the GIL) on ``workers`` threads,
  each taking the next point when it is free; points that need a
  different packing (``granule.*``, ``packing.*`` structure keys) go to separate calls;
* :func:`run_compression` runs one model, optionally with snapshots for VTK/GIF output.

The test (docs/engine.md, "The test"): bottom platen fixed and touching the lowest sphere, top platen moving
down at ``loading.platen_speed`` from ``loading.initial_gap`` above the granule; forces recorded
every ``loading.record_every`` steps (mean over those steps); crushing point by
:func:`bondcal.core.crushing.detect_crushing` on the recorded top-platen curve (the kernel stops early
with the same rule); stop ``loading.stop_travel_after_crush`` past it, or ``loading.max_travel``
after first contact (``no-crush``).

Bond radius. ``bond.radius`` is absolute (m), as the paper's X5. With
``packing.bond_radius_reference > 0`` it is scaled by ``packing.sphere_radius /
packing.bond_radius_reference`` (for resolution studies: the same bonded fraction of the sphere
at every sphere size). A bond radius above the largest sphere radius of the packing is refused
(a disk wider than the spheres it joins overlaps its neighbours' disks); up to that it is allowed.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import __version__
from ..core.crushing import detect_crushing
from ..core.errors import BondcalError, ConfigError
from ..core.model import Model, as_model
from ..core.parameters import PARAMETERS, resolve
from ..core.results import RunResult
from . import budget
from . import kernels as K
from . import materials as mat

ENGINE_NAME = "builtin"
#: Bumped whenever the kernels change the numbers; part of the settings key.
KERNEL_REVISION = "4"
ENGINE_VERSION = f"{__version__}+k{KERNEL_REVISION}"

#: Keys that change the packing or its bond list: points differing in them run in separate calls.
STRUCTURE_KEYS = (
    "granule.shape", "granule.diameter", "granule.axis_x", "granule.axis_y", "granule.axis_z",
    "packing.sphere_radius", "packing.polydispersity", "packing.seed", "packing.file",
    "packing.contact_radius_ratio", "packing.formation", "packing.compacted_fraction",
)

_ENGINE_DIAG = {"engine": ENGINE_NAME, "engine_version": ENGINE_VERSION}


@dataclass(frozen=True)
class Granule:
    """A packing and the bonds formed on it.

    Attributes
    ----------
    packing : bondcal.dem.packing.Packing
    bonds : ndarray of int64, shape (nb, 2)
        Pairs ``i < j`` whose contact spheres (``packing.contact_radius_ratio`` x radius) overlap.
    contact_radius_ratio : float
    """

    packing: Any
    bonds: np.ndarray
    contact_radius_ratio: float

    @property
    def max_bonds_per_sphere(self) -> int:
        """Largest number of bonds on one sphere (sets the bonded stability step)."""
        if self.bonds.shape[0] == 0:
            return 1
        return int(np.max(np.bincount(self.bonds.ravel(), minlength=self.packing.n)))

    @property
    def positions(self) -> np.ndarray:
        return self.packing.positions

    @property
    def radii(self) -> np.ndarray:
        return self.packing.radii


_GRANULES: dict[tuple, Granule] = {}


def granule_for(model: dict[str, Any], packing=None) -> Granule:
    """The packing of ``model`` (generated or loaded, cached per process) with its bonds.

    Parameters
    ----------
    model : dict
        Validated parameters.
    packing : Packing, optional
        Use this packing instead of the one the model describes.
    """
    from .packing import packing_from_model

    ratio = float(model["packing.contact_radius_ratio"])
    if packing is None:
        key = tuple(model[k] for k in STRUCTURE_KEYS)
        if model["packing.file"]:  # a file rewritten since it was read is read again
            try:
                key += (os.stat(model["packing.file"]).st_mtime_ns,)
            except OSError:
                pass  # packing_from_model names the missing file
        if key not in _GRANULES:
            p = _formed(packing_from_model(model), model)
            _GRANULES[key] = Granule(p, _bonds_of(p, ratio), ratio)
        return _GRANULES[key]
    packing = _formed(packing, model)
    return Granule(packing, _bonds_of(packing, ratio), ratio)


def _formed(packing, model: dict[str, Any]):
    """The packing in the state the bonds form in (``packing.formation``)."""
    if model.get("packing.formation", "relaxed") != "compacted":
        return packing
    from .packing import compact_packing

    return compact_packing(packing, model["packing.compacted_fraction"])


def _bonds_of(packing, ratio: float) -> np.ndarray:
    if packing.n < 2:
        return np.zeros((0, 2), np.int64)
    # writable copies: the kernels then see one array type wherever they are called from (each
    # read-only/writable mix is one more compiled signature)
    return K.bonded_pairs(np.array(packing.positions, order="C"), np.array(packing.radii, order="C"), ratio)


def bond_radius_of(model: dict[str, Any]) -> float:
    """Bonded disk radius (m) used for ``model`` (see the module docstring on scaling)."""
    rb = float(model["bond.radius"])
    ref = float(model["packing.bond_radius_reference"])
    if ref > 0.0:
        rb *= float(model["packing.sphere_radius"]) / ref
    return rb


def check_bond_radius(model: dict[str, Any], granule: Granule, owner: str) -> tuple[float, str]:
    """The bond radius (m) and a warning ("" if none).

    EDEM does not bound the bonded disk radius by the spheres it joins, and neither does bondcal:
    a disk wider than the largest sphere gets a warning (it overlaps the neighbours' disks, so
    the model is stiffer than its spheres suggest). A disk wider than the granule itself is
    refused.

    Raises
    ------
    ConfigError
        When the bond radius reaches half the granule's smallest extent.
    """
    rb = bond_radius_of(model)
    r_max = float(np.max(granule.radii))
    half = 0.5 * min(z_extent_of(granule))
    if rb >= half:
        raise ConfigError(
            f"The 'bond.radius' parameter of {owner} must be smaller than half the granule "
            f"({half:.4g} m). Got {rb:.4g} m instead."
        )
    if rb > r_max * (1.0 + 1e-12):
        return rb, (f"bond.radius {rb:.4g} m is larger than the largest sphere ({r_max:.4g} m): "
                    "the bonded disks overlap their neighbours' (allowed, as in EDEM)")
    return rb, ""


def z_extent_of(granule: Granule) -> tuple[float, float, float]:
    """Extent of the granule's spheres along x, y, z (m)."""
    lo = granule.positions - granule.radii[:, None]
    hi = granule.positions + granule.radii[:, None]
    return tuple(float(v) for v in (hi.max(axis=0) - lo.min(axis=0)))


def _record_capacity(prm: np.ndarray, granule: Granule) -> int:
    z = granule.positions[:, 2]
    height = float(np.max(z + granule.radii) - np.min(z - granule.radii)) if granule.packing.n else 0.0
    if prm[mat.P_SETTLE_STEPS] > 0:
        height *= 1.2  # a granule released from its mould grows a little
    travel = prm[mat.P_GAP] + height + prm[mat.P_MAX_TRAVEL]
    steps = travel / (prm[mat.P_SPEED] * prm[mat.P_DT])
    return int(steps / max(int(prm[mat.P_RECORD_EVERY]), 1)) + 8


@dataclass
class _Prepared:
    point: dict[str, Any]
    model: dict[str, Any] | None
    prm: np.ndarray | None
    step: mat.TimeStep | None
    bond_radius: float
    error: str = ""
    warning: str = ""


def _prepare(base: Model, point: dict[str, Any], granule: Granule, owner: str,
             trusted: frozenset[str] = frozenset()) -> _Prepared:
    try:
        model = base.with_point(point, owner, trusted=trusted)
        rb, warning = check_bond_radius(model, granule, owner)
    except BondcalError as exc:
        return _Prepared(point, None, None, None, math.nan, str(exc))
    too_big = budget.check_granule_run(model, granule, rb)  # sized before anything is allocated
    if too_big:
        return _Prepared(point, None, None, None, rb, too_big)
    ts = mat.time_step(model, granule.radii, rb, granule.max_bonds_per_sphere)
    brk = model["packing.contact_radius_ratio"] if model["packing.break_beyond_contact_radius"] else 0.0
    return _Prepared(point, model, mat.parameter_vector(model, ts.dt_s, rb, brk), ts, rb, warning=warning)


def _run_kernel(granule: Granule, prms: np.ndarray, workers: int | None, progress: bool,
                snapshot_every: int = 0, n_snap: int = 0, label: str = "simulating"):
    """Call :func:`kernels.compress_point` for each row of ``prms`` (B, N_PARAMS), on up to
    ``workers`` threads; returns ``(rec, out, outf, snapshots arrays, wall_s)``.

    Each point runs the same serial code on its own arrays, so its numbers do not depend on the
    batch it is in nor on the number of threads. Threads take the next point when they are free
    (runs differ in length). ``prog`` (B,) holds the steps done, read while the kernels run.
    """
    import numba

    b = prms.shape[0]
    n = granule.packing.n
    nb = granule.bonds.shape[0]
    cap = max(_record_capacity(p, granule) for p in prms)
    rec = np.zeros((b, cap, K.N_REC_COLS))
    out = np.zeros((b, K.N_OUT), np.int64)
    outf = np.full((b, K.N_OUTF), np.nan)
    prog = np.zeros(b, np.int64)
    snaps = (np.zeros((b, n_snap, n, 3)), np.zeros((b, n_snap, n, 3)), np.zeros((b, n_snap, n, 3)),
             np.zeros((b, n_snap, nb), np.bool_), np.zeros((b, n_snap)))
    pos = np.array(granule.positions, order="C")  # writable copies: see _bonds_of
    rad = np.array(granule.radii, order="C")
    # NUMBA_NUM_THREADS (the cores, unless set) caps the threads, as it capped numba's own
    threads = max(1, min(workers or numba.config.NUMBA_NUM_THREADS, numba.config.NUMBA_NUM_THREADS, b))

    def one(i: int) -> None:
        K.compress_point(pos, rad, granule.bonds, prms[i], rec[i], out[i], outf[i], prog[i:i + 1], snapshot_every,
                         snaps[0][i], snaps[1][i], snaps[2][i], snaps[3][i], snaps[4][i])

    def call():
        if threads == 1:
            for i in range(b):
                one(i)
            return
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(threads, thread_name_prefix="bondcal-dem") as pool:
            for _ in pool.map(one, range(b)):  # in order: the first error is raised
                pass

    from . import announce_compilation

    announce_compilation(K.compress_point)
    t0 = time.perf_counter()
    if progress and sys.stderr.isatty():
        total = int(sum(_record_capacity(p, granule) * max(int(p[mat.P_RECORD_EVERY]), 1) for p in prms))
        _with_progress(call, prog, total, label)
    else:
        call()
    return rec, out, outf, snaps, time.perf_counter() - t0


def _with_progress(call, prog: np.ndarray, total: int, label: str) -> None:
    """Run ``call`` in a thread (the kernel releases the GIL) and show rich progress after 2 s."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    error: list[BaseException] = []

    def target():
        try:
            call()
        except BaseException as exc:  # re-raised in the caller's thread
            error.append(exc)

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(2.0)
    if th.is_alive():
        with Progress(TextColumn("{task.description}"), BarColumn(),
                      TextColumn("{task.completed:,} steps (upper bound {task.total:,})"),
                      TimeElapsedColumn(), transient=True) as bar:
            task = bar.add_task(label, total=total)
            while th.is_alive():
                th.join(0.25)
                bar.update(task, completed=int(prog.sum()))
    th.join()
    if error:
        raise error[0]


def _result(prep: _Prepared, granule: Granule, rec: np.ndarray, out: np.ndarray, outf: np.ndarray,
            wall_s: float) -> RunResult:
    model = prep.model
    status_code = int(out[K.O_STATUS])
    nrec = int(out[K.O_NREC])
    r = rec[:nrec]
    travel, ftop, fbot = r[:, K.C_TRAVEL], r[:, K.C_FTOP], r[:, K.C_FBOT]
    crc = int(out[K.O_CONTACT_REC])
    origin = travel[crc] if crc >= 0 else model["loading.initial_gap"]
    steps = int(out[K.O_STEPS])
    diag: dict[str, Any] = {
        "dt_s": prep.step.dt_s,
        "dt_limited_by": prep.step.limited_by,
        "rayleigh_step_s": prep.step.rayleigh_s,
        "bond_critical_step_s": prep.step.bond_critical_s,
        "bond_stability_step_s": prep.step.bond_stability_s,
        "steps": steps,
        "simulated_time_s": steps * prep.step.dt_s,
        "n_particles": int(granule.packing.n),
        "n_bonds_formed": int(out[K.O_BONDS_FORMED]),
        "n_bonds_formed_later": int(out[K.O_BONDS_LATER]),
        "n_bonds_broken": int(out[K.O_NBROKEN]),
        "formation": model["packing.formation"],
        "formation_kinetic_energy_J": float(outf[K.F_SETTLE_KE]) if model["packing.formation"] == "compacted" else 0.0,
        "formation_max_speed_m_s": float(outf[K.F_SETTLE_VMAX]) if model["packing.formation"] == "compacted" else 0.0,
        "formation_settle_steps": int(outf[K.F_SETTLE_STEPS]) if model["packing.formation"] == "compacted" else 0,
        "n_bonds_broken_settling": int(out[K.O_SETTLE_BROKEN]),
        "force_scale": float(model["granule.force_scale"]),
        "bond_radius_m": prep.bond_radius,
        "n_neighbour_rebuilds": int(out[K.O_REBUILDS]),
        "kinetic_to_work_ratio": math.nan,
        "force_mismatch": math.nan,
        "wall_s": wall_s,
        "engine": ENGINE_NAME,
        "engine_version": ENGINE_VERSION,
        "packing_hash": granule.packing.sha256,
    }
    warnings = [prep.warning] if prep.warning else []
    if granule.bonds.shape[0] == 0:  # a legitimate contact check, or a packing/ratio given wrong
        warnings.append(f"no bond at formation (packing.contact_radius_ratio = {granule.contact_radius_ratio:g}, "
                        f"{granule.packing.n} spheres): loose spheres, not a bonded granule, so a peak is not a "
                        "crushing point; check the packing or raise packing.contact_radius_ratio")
    if warnings:
        diag["warning"] = "; ".join(warnings)
    res = RunResult(point=prep.point, status="ok", travel_m=travel - origin, force_top_N=ftop.copy(),
                    force_bottom_N=fbot.copy(), diagnostics=diag)
    end_travel = float(travel[-1] - origin) if nrec else 0.0
    if status_code in (K.ST_NAN, K.ST_ENERGY, K.ST_ESCAPE):
        why = {K.ST_NAN: "forces or energies became NaN",
               K.ST_ENERGY: "kinetic energy exceeded twice the work done by the platen (energy created)",
               K.ST_ESCAPE: "a sphere centre passed through a platen"}[status_code]
        res.status = "unstable"
        res.message = (f"{why} after {steps} steps (travel {end_travel * 1e3:.4g} mm from first contact, "
                       f"dt {prep.step.dt_s:.3g} s); "
                       + _unstable_advice(model, prep.step.dt_s, float(np.min(granule.radii))))
        _indicators(res, r, origin, nrec - 1)
        return res
    if status_code == K.ST_FULL:
        res.status = "failed"
        res.message = "record buffer full (internal limit); raise loading.record_every"
        return res
    cp = detect_crushing(travel, ftop, drop_fraction=model["loading.drop_fraction"],
                         contact_threshold_N=float(prep.prm[mat.P_CONTACT_N]), source="the simulated curve")
    if status_code == K.ST_CRUSHED and cp.found:
        res.crushing_displacement_m = cp.displacement_m
        res.crushing_load_N = cp.load_N
        _indicators(res, r, origin, cp.peak_index)
        _fell_apart(res, r, cp.peak_index, int(out[K.O_BONDS_FORMED]) + int(out[K.O_BONDS_LATER]), prep.bond_radius)
        return res
    res.status = "no-crush"
    peak = float(np.max(ftop)) if nrec else 0.0
    if crc < 0:
        res.message = (f"the platen never reached {float(prep.prm[mat.P_CONTACT_N]):g} N within "
                       f"{travel[-1] * 1e3 if nrec else 0:.4g} mm of travel")
    else:
        res.message = (f"no drop of {model['loading.drop_fraction']:.0%} below the peak within "
                       f"loading.max_travel = {model['loading.max_travel'] * 1e3:.4g} mm "
                       f"(peak {peak:.4g} N)")
    _indicators(res, r, origin, nrec - 1)
    return res


#: Fraction of the bonds broken at the crushing point above which the granule had fallen apart.
FELL_APART_FRACTION = 0.9


def _fell_apart(res: RunResult, r: np.ndarray, peak: int, formed: int, bond_radius_m: float) -> None:
    """Record the bonds broken at the crushing point (``bonds_broken_at_crushing``) and warn when
    nearly all were: the peak is then that of loose spheres jammed between the platens, not of
    the bonded granule (e.g. a bond radius given in the wrong unit)."""
    if formed <= 0 or peak < 0:
        return
    broken = int(r[peak, K.C_BROKEN])
    res.diagnostics["bonds_broken_at_crushing"] = broken
    if broken >= FELL_APART_FRACTION * formed:
        line = (f"{broken} of {formed} bonds ({100 * broken / formed:.0f} %) were broken at the crushing point: the "
                "granule fell apart before it crushed, and the peak is that of loose spheres between the platens; "
                f"check bond.radius ({bond_radius_m:.4g} m) and the bond strengths")
        res.diagnostics["warning"] = "; ".join(w for w in (res.diagnostics.get("warning"), line) if w)


def _indicators(res: RunResult, r: np.ndarray, origin: float, upto: int) -> None:
    """Quasi-static indicators: peak kinetic/work ratio from 10% of the travel to ``upto``, and
    the top/bottom force mismatch at ``upto``."""
    if upto < 0 or r.shape[0] == 0:
        return
    travel = r[: upto + 1, K.C_TRAVEL] - origin
    sel = (travel >= 0.1 * travel[-1]) & (r[: upto + 1, K.C_WORK] > 0.0) & np.isfinite(r[: upto + 1, K.C_KE])
    if np.any(sel) and travel[-1] > 0:
        ratio = r[: upto + 1, K.C_KE][sel] / r[: upto + 1, K.C_WORK][sel]
        res.diagnostics["kinetic_to_work_ratio"] = float(np.max(ratio))
    top, bot = r[upto, K.C_FTOP], r[upto, K.C_FBOT]
    if math.isfinite(top) and math.isfinite(bot) and top > 0:
        res.diagnostics["force_mismatch"] = float(abs(top - bot) / top)


def run_batch(model: dict[str, Any], points: list[dict[str, Any]], *, workers: int | None = None,
              progress: bool = False, packing=None, owner: str = "the design point") -> list[RunResult]:
    """Simulate each point (``model`` overridden by the point) and return one result per point.

    Points sharing the structure keys (:data:`STRUCTURE_KEYS`) run as one batch in one compiled
    call, split over ``workers`` cores; a point's numbers do not depend on its batch or on
    ``workers``. A point with an invalid value gets status ``failed`` and the one-line message.
    With ``packing.ensemble = N > 1`` each point runs on the N packings of seeds
    ``packing.seed, ..., packing.seed + N - 1`` and its responses are their mean
    (:func:`ensemble_result`).

    Parameters
    ----------
    model : dict
        Base parameters (dotted keys, SI); missing keys take their defaults.
    points : list of dict
        Factor values overriding ``model``.
    workers : int, optional
        Threads (default: all cores numba sees).
    progress : bool
        Show progress on a terminal for runs longer than 2 s.
    packing : Packing, optional
        Use this packing for every point instead of the model's (no ensemble then).
    """
    subpoints: list[dict[str, Any]] = []
    trusted: list[frozenset[str]] = []  # per subpoint: the keys run_batch set from validated values
    members: list[list[int] | RunResult] = []
    for pt in points:
        try:
            n_ens = _ensemble_value(model, pt, "packing.ensemble", owner)
            seed = _ensemble_value(model, pt, "packing.seed", owner)
        except BondcalError as exc:
            members.append(RunResult(point=pt, status="failed", message=str(exc), diagnostics=dict(_ENGINE_DIAG)))
            continue
        if n_ens == 1 or packing is not None:
            members.append([len(subpoints)])
            subpoints.append(pt)
            trusted.append(frozenset())
            continue
        members.append(list(range(len(subpoints), len(subpoints) + n_ens)))
        subpoints.extend({**pt, "packing.seed": seed + e, "packing.ensemble": 1} for e in range(n_ens))
        trusted.extend([_ENSEMBLE_KEYS] * n_ens)
    runs = _run_points(model, subpoints, workers=workers, progress=progress, packing=packing, owner=owner,
                       trusted=trusted)
    results = []
    for pt, mem in zip(points, members):
        if isinstance(mem, RunResult):
            results.append(mem)
        elif len(mem) == 1:
            results.append(runs[mem[0]])
        else:
            results.append(ensemble_result(pt, [runs[i] for i in mem], model={**model, **pt}))
    return results


def ensemble_result(point: dict[str, Any], members: list[RunResult],
                    model: dict[str, Any] | None = None) -> RunResult:
    """One point's result from its runs on several packings (``packing.ensemble``).

    ``ok`` when more than half of the packings' runs are ``ok``: the responses are then the means
    over those, and the diagnostics carry each packing's status and responses and the sample
    standard deviations over the ``ok`` ones (``ensemble_*``; ``ensemble_n_ok``), and the mean and
    s.d. of each curve feature (:mod:`bondcal.core.features`) over the ``ok`` packings' own curves
    (``features``, ``ensemble_sd_features``: name -> SI value, None where undefined; the detector
    as the run's, ``model``'s ``loading.drop_fraction`` and ``granule.force_scale``). Otherwise the
    status and message of the first run that is not ``ok``, naming its seed. The curve is the
    first ``ok`` packing's; every packing's is in ``member_curves``.
    """
    first = next((r for r in members if r.ok), members[0])
    seeds = [int(r.point.get("packing.seed", PARAMETERS["packing.seed"].default)) for r in members]
    y1 = np.array([r.crushing_displacement_m for r in members], float)
    y2 = np.array([r.crushing_load_N for r in members], float)
    diag = dict(first.diagnostics)
    diag.update({
        "ensemble_size": len(members),
        "ensemble_seeds": seeds,
        "ensemble_status": [r.status for r in members],
        "ensemble_crushing_displacement_m": [float(v) for v in y1],
        "ensemble_crushing_load_N": [float(v) for v in y2],
        "wall_s": float(sum(float(r.diagnostics.get("wall_s", 0.0)) for r in members)),
    })
    warned = [(s, r.diagnostics["warning"]) for s, r in zip(seeds, members) if r.diagnostics.get("warning")]
    if len({w for _, w in warned}) == 1 and len(warned) == len(members):
        diag["warning"] = warned[0][1]  # the same for every packing (e.g. the bond radius)
    elif warned:  # every packing's, not only the first's
        diag["warning"] = "; ".join(f"packing seed {s}: {w}" for s, w in warned)
    res = RunResult(point=point, status="ok", travel_m=first.travel_m, force_top_N=first.force_top_N,
                    force_bottom_N=first.force_bottom_N, diagnostics=diag,
                    member_curves=[(r.travel_m, r.force_top_N) for r in members])
    ok = np.array([r.ok for r in members])
    diag["ensemble_n_ok"] = int(ok.sum())
    if 2 * ok.sum() <= len(members):
        seed, r = next((s, r) for s, r in zip(seeds, members) if not r.ok)
        res.status = r.status
        res.message = (f"{len(members) - int(ok.sum())} of {len(members)} packings not ok; "
                       f"packing seed {seed}: {r.message}")
        return res
    res.crushing_displacement_m = float(y1[ok].mean())
    res.crushing_load_N = float(y2[ok].mean())
    diag["ensemble_sd_displacement_m"] = float(y1[ok].std(ddof=1))
    diag["ensemble_sd_load_N"] = float(y2[ok].std(ddof=1))
    diag["features"], diag["ensemble_sd_features"] = _ensemble_features([r for r in members if r.ok],
                                                                       {**(model or {}), **point})
    return res


def _ensemble_features(members: list[RunResult], model: dict[str, Any]) -> tuple[dict, dict]:
    """Mean and sample s.d. (ddof 1) of each curve feature over ``members``' own curves (None
    where fewer than one, or two, packings define it)."""
    from ..core.errors import InputFileError
    from ..core.features import FEATURE_NAMES, curve_features

    get = lambda k: model.get(k, PARAMETERS[k].default)  # noqa: E731
    rows = []
    for r in members:
        try:
            rows.append(curve_features(r.travel_m, r.force_top_N, drop_fraction=float(get("loading.drop_fraction")),
                                       contact_threshold_N=mat.CONTACT_THRESHOLD_N * float(get("granule.force_scale")),
                                       source="a packing's simulated curve"))
        except InputFileError:
            continue  # no crushing point on this packing's curve: it adds no features
    mean, sd = {}, {}
    for name in FEATURE_NAMES:
        v = np.array([row[name] for row in rows], float)
        v = v[np.isfinite(v)]
        mean[name] = float(v.mean()) if v.size else None
        sd[name] = float(v.std(ddof=1)) if v.size > 1 else None
    return mean, sd


_ENSEMBLE_KEYS = frozenset(("packing.seed", "packing.ensemble"))


def _ensemble_value(model: dict[str, Any], point: dict[str, Any], key: str, owner: str) -> Any:
    """``key`` (an :data:`_ENSEMBLE_KEYS`) of ``model`` overridden by ``point``: the point's own
    value, validated; else the model's, validated unless ``model`` is a :class:`Model` (trusted)."""
    if key not in point and isinstance(model, Model):
        return model[key]
    return PARAMETERS[key].validate({**model, **point}.get(key, PARAMETERS[key].default), owner)


def _run_points(model, points, *, workers, progress, packing, owner, trusted=None) -> list[RunResult]:
    """:func:`run_batch` without ensembles: one run per point, batched by structure (``trusted``:
    per point, the keys :meth:`Model.with_point` takes as they are)."""
    try:
        base = as_model(model, owner)
    except BondcalError as exc:  # every point carries the base model's problem
        return [RunResult(point=pt, status="failed", message=str(exc), diagnostics=dict(_ENGINE_DIAG))
                for pt in points]
    results: list[RunResult | None] = [None] * len(points)
    groups: dict[tuple, list[int]] = {}
    merged = []
    for k, pt in enumerate(points):
        m = {**model, **pt}
        merged.append(m)
        key = tuple(m.get(s, PARAMETERS[s].default) for s in STRUCTURE_KEYS)
        groups.setdefault(key, []).append(k)
    for idx in groups.values():
        first = merged[idx[0]]
        try:
            structure = resolve({s: first[s] for s in STRUCTURE_KEYS if s in first}, owner)
            granule = granule_for(structure, packing)
        except BondcalError as exc:
            for k in idx:
                results[k] = RunResult(point=points[k], status="failed", message=str(exc),
                                       diagnostics=dict(_ENGINE_DIAG))
            continue
        preps = {k: _prepare(base, points[k], granule, owner, trusted[k] if trusted else frozenset()) for k in idx}
        good = [k for k in idx if not preps[k].error]
        for k in idx:
            if preps[k].error:
                results[k] = RunResult(point=points[k], status="failed", message=preps[k].error,
                                       diagnostics={**_ENGINE_DIAG, "packing_hash": granule.packing.sha256})
        for part in memory_batches([preps[k].prm for k in good], granule):
            sub = [good[i] for i in part]
            prms = np.stack([preps[k].prm for k in sub])
            rec, out, outf, _, wall = _run_kernel(granule, prms, workers, progress)
            total_steps = max(int(out[:, K.O_STEPS].sum()), 1)
            for row, k in enumerate(sub):
                share = wall * out[row, K.O_STEPS] / total_steps
                results[k] = _result(preps[k], granule, rec[row], out[row], outf[row], share)
                results[k].diagnostics["batch_wall_s"] = wall
                results[k].diagnostics["batch_size"] = len(sub)
    return results  # type: ignore[return-value]


def memory_batches(prms: list[np.ndarray], granule: Granule) -> list[list[int]]:
    """Split a batch (the points' parameter vectors, in order) so that each part's force records
    fit ``BONDCAL_MAX_MEMORY`` together.

    :func:`_run_kernel` gives every point of a batch a record buffer as long as the longest
    one's, ``B x max(rows) x 48`` bytes, all held until the batch ends. Each point passed the
    one-run limit (:func:`bondcal.dem.budget.check_granule_run`), but a chunk of 256 points near
    it (``loading.record_every = 1``) would need 256 times that. Consecutive points go into one
    part while the part stays within the limit; a point's numbers do not depend on its part.

    Returns
    -------
    list of list of int
        Indices into ``prms``, in order, each part non-empty.
    """
    from ..limits import limits

    budget_bytes = float(limits().max_memory)
    parts: list[list[int]] = []
    longest = 0
    for i, prm in enumerate(prms):
        rows = _record_capacity(prm, granule)
        if parts and (len(parts[-1]) + 1) * max(longest, rows) * budget.RECORD_ROW_BYTES <= budget_bytes:
            parts[-1].append(i)
            longest = max(longest, rows)
        else:
            parts.append([i])
            longest = rows
    return parts


def run_compression(model: dict[str, Any], snapshot_every: int | None = None, *, packing=None,
                    progress: bool = False, max_snapshots: int = 400, owner: str = "the model"):
    """Run one compression test.

    Parameters
    ----------
    model : dict
        Parameters (dotted keys, SI); missing keys take their defaults. Invalid values raise.
    snapshot_every : int, optional
        Keep a snapshot (positions, velocities, forces, bond states) every this many steps.
    packing : Packing, optional
        Use this packing instead of the model's.
    progress : bool
        Show progress on a terminal for runs longer than 2 s.
    max_snapshots : int
        At most this many snapshots are kept (the first ones).

    Returns
    -------
    result : RunResult
    snapshots : list of bondcal.dem.export.Snapshot
        Empty unless ``snapshot_every``.

    Raises
    ------
    BondcalError
        For an invalid parameter value or bond radius (one line).
    """
    full = as_model(model, owner)
    granule = granule_for(full, packing)
    prep = _prepare(full, {}, granule, owner)
    if prep.error:
        raise ConfigError(prep.error)
    prep.point = {}
    every = int(snapshot_every or 0)
    n_snap = 0
    if every > 0:
        cap = _record_capacity(prep.prm, granule) * max(int(prep.prm[mat.P_RECORD_EVERY]), 1)
        n_snap = min(max_snapshots, cap // every + 1)
    rec, out, outf, snaps, wall = _run_kernel(granule, prep.prm[None], 1, progress, every, n_snap)
    res = _result(prep, granule, rec[0], out[0], outf[0], wall)
    snapshots = []
    if n_snap:
        from .export import Snapshot

        # platen heights follow from the loading time and the kernel's start heights
        z_bottom = float(outf[0, K.F_Z_BOTTOM])
        z_top0 = float(outf[0, K.F_Z_TOP0])
        speed = full["loading.platen_speed"]
        raw_travel = rec[0, : int(out[0, K.O_NREC]), K.C_TRAVEL]
        # res.travel_m is the raw travel less the travel at first contact
        origin = float(raw_travel[0] - res.travel_m[0]) if raw_travel.size else 0.0
        for s in range(int(out[0, K.O_NSNAP])):
            t = float(snaps[4][0, s])
            travel = speed * t
            force = float(np.interp(travel, raw_travel, rec[0, : raw_travel.size, K.C_FTOP])) if raw_travel.size else math.nan
            snapshots.append(Snapshot(time_s=t, positions=snaps[0][0, s].copy(),
                                      radii=np.asarray(granule.radii), velocities=snaps[1][0, s].copy(),
                                      forces=snaps[2][0, s].copy(), bond_pairs=granule.bonds,
                                      bond_broken=snaps[3][0, s].copy(), platen_top_z_m=z_top0 - travel,
                                      platen_bottom_z_m=z_bottom, platen_force_N=force,
                                      travel_m=travel - origin))
    return res, snapshots


#: Material keys an unstable run is blamed on when they lie this many times from their default.
_FAR_MATERIAL = 1e3


#: Platen travel per time step, as a fraction of the smallest sphere radius, above which an
#: unstable run is blamed on ``loading.platen_speed`` (the defaults move it about 1.4e-4 of one).
_FAR_PLATEN_STEP = 0.01


def _unstable_advice(model, dt_s: float, min_radius_m: float) -> str:
    """What to change after an unstable run.

    The platen speed when the platen moves :data:`_FAR_PLATEN_STEP` of the smallest sphere radius
    or more per time step ``dt_s`` (s); else the material value farthest from its default when it
    is :data:`_FAR_MATERIAL` times or more away (a granule of 1 Pa passes through the platen at
    any time step); else the time step and the platen speed."""
    from ..core.parameters import PARAMETERS

    speed = float(model["loading.platen_speed"])
    with np.errstate(over="ignore", invalid="ignore"):
        per_step = float(np.float64(speed) * np.float64(dt_s) / np.float64(min_radius_m))
    if per_step >= _FAR_PLATEN_STEP:
        return (f"loading.platen_speed = {speed:.4g} m/s moves the top platen {per_step:.3g} of the smallest "
                f"sphere radius ({min_radius_m * 1e3:.4g} mm) each time step ({dt_s:.3g} s), the likeliest "
                f"cause: lower it or loading.time_step_fraction (the default "
                f"{PARAMETERS['loading.platen_speed'].default:.4g} m/s moves it "
                f"{PARAMETERS['loading.platen_speed'].default * dt_s / min_radius_m:.2g})")
    far = []
    for key in ("particle.density", "particle.shear_modulus", "platen.shear_modulus"):
        v, d = float(model[key]), float(PARAMETERS[key].default)
        if v > 0 and max(v / d, d / v) >= _FAR_MATERIAL:
            far.append((max(v / d, d / v), key, v, d))
    if not far:
        return "reduce loading.time_step_fraction or loading.platen_speed"
    ratio, key, v, d = max(far)
    unit = PARAMETERS[key].unit
    return (f"{key} = {v:.4g} {unit} is {ratio:.3g} times {'above' if v > d else 'below'} its default "
            f"({d:.4g} {unit}), the likeliest cause: bring it closer")
