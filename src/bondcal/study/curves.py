"""``bondcal run --resimulate-missing-curves``: the curve files of stored ``ok`` runs that are gone.

A run's row holds its crushing point; its force-travel curve is ``curves/<run_key>.npz``. When that
file is deleted or damaged, the features beyond the crushing point (``[target] features``), the
report's curve figures and ``bondcal sensitivity`` have nothing to read: the stage that needs it
stops with one line naming the file, the report draws the crushing point only and says so, and
``sensitivity`` leaves the run out and counts it. This simulates each such run again, on the model
it was stored with (the study's or a test series', found by the run key's settings hash), and
restores its curve only where the new crushing point is the stored one (engines are
deterministic: the same point and settings give the same bits). The rows are never changed; a run
whose new crushing point differs, or that was stored with settings the study no longer has, keeps
no curve and is named in one line (exit status 2).
"""

from __future__ import annotations

import math
import sys
from typing import TYPE_CHECKING

from .executors import evaluate_safely
from .store import StoreError

if TYPE_CHECKING:
    from ..core.results import RunResult
    from .campaign import Campaigns

#: Relative difference of a crushing response above which a run simulated again is not the stored one.
SAME_RTOL = 1e-9


def same_crushing_point(stored: "RunResult", new: "RunResult") -> bool:
    """``new`` is ``ok`` with the crushing point of ``stored`` (within :data:`SAME_RTOL`)."""
    return new.status == "ok" and all(
        math.isclose(float(getattr(stored, r)), float(getattr(new, r)), rel_tol=SAME_RTOL, abs_tol=0.0)
        for r in ("crushing_displacement_m", "crushing_load_N"))


def restore_missing_curves(campaigns: "Campaigns") -> list[str]:
    """Simulate again the ``ok`` runs whose curve file is gone and restore those whose crushing
    point matches; return the run keys restored. Raises :class:`StoreError` (one line) when a run
    cannot be restored; the matching ones are restored first."""
    store, config = campaigns.store, campaigns.config
    missing = store.missing_curves()
    if not missing:
        print("bondcal run: --resimulate-missing-curves: every stored ok run has its curve file.", file=sys.stderr)
        return []
    if not getattr(campaigns.engine, "simulates", True):
        raise StoreError(f"{store.dir / 'curves'}: {len(missing)} ok run(s) miss their curve file (first "
                         f"{missing[0][0]}); the {config.engine_name} engine does not simulate: import them again "
                         f"with their curves (`bondcal import-results --overwrite`).")
    models = {}
    for series, model in [(None, config.model), *((s.name, s.config.model) for s in config.series)]:
        models[campaigns.settings(series)[0]] = model
        for old in campaigns.legacy_hashes(series):  # runs stored before the study folder's paths were keyed relative
            models[old] = model
    restored, refused = [], []
    chunk = max(1, int(config["executor"]["chunk_size"] or 8))
    for sh, model in models.items():
        group = [(key, old) for key, h, old in missing if h == sh]
        for i in range(0, len(group), chunk):
            part = group[i:i + chunk]
            for (key, old), new in zip(part, evaluate_safely(campaigns.engine, config.engine_name, model,
                                                             [old.point for _, old in part])):
                if same_crushing_point(old, new):
                    store.restore_curve(key, new)
                    restored.append(key)
                else:
                    refused.append(f"run {key}: simulated again it gives {_point_text(new)} against the stored "
                                   f"{_point_text(old)}")
    unknown = [key for key, h, _ in missing if h not in models]
    gone = {key for key, _, _ in store.missing_curves()} if unknown and restored else set(unknown)
    refused += [f"run {key}: stored with engine settings this study no longer has" for key in unknown
                if key in gone]  # not a row whose curve file a copy of it shares, restored above
    campaigns.events.write("curves-restored", n=len(restored), refused=len(refused))
    if refused:
        raise StoreError(f"{store.dir / 'curves'}: {len(restored)} of {len(missing)} missing curve(s) restored; "
                         f"{len(refused)} not, the stored rows kept as they are ({refused[0]}"
                         f"{'; ...' if len(refused) > 1 else ''}): the engine or its version changed since they were "
                         f"stored; simulate them in a new study folder.")
    print(f"bondcal run: --resimulate-missing-curves: {len(restored)} of {len(missing)} run(s) without their curve "
          f"file simulated again with their crushing point unchanged; curves restored.", file=sys.stderr)
    return restored


def _point_text(r: "RunResult") -> str:
    if r.status != "ok":
        return f"{r.status} ({r.message})"
    return f"{r.crushing_displacement_m * 1e3:.6g} mm / {r.crushing_load_N:.6g} N"
