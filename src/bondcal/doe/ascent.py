"""Steepest ascent (descent of the calibration error) from a screening, and the range it finds.

Direction. Each response ``i`` has a first-order model in coded units from its screening,
``Y_i(c) = b0_i + sum_j b_ij c_j``. The calibration error is paper eq. 7,
``E(c) = sum_i w_i |Y_i(c) - T_i| / |T_i|``. At the base point its steepest-descent direction is

    g_j = sum_i w_i * s_i * b_ij / |T_i|,   s_i = sign(T_i - Y_i(base))

i.e. each response pulls the factors the way that moves its prediction toward its target, weighted
by ``w_i / |T_i|`` (a relative, unit-free scale). ``g`` is taken over the factors that move (by
default those significant for any response); the others are held. This is how two responses are
combined; with one response it reduces to Montgomery's path of steepest ascent or descent.

Steps (Montgomery, *Design and Analysis of Experiments*, sec. 11.2): the factor with the largest
``|g_j|`` (or ``step_factor``) moves ``step_size`` per step (default one coded unit) and the
others in proportion ``g_j / |g_ref|``; or a dict of per-factor natural steps fixes the path as
given (as the paper's Table 4 did). Step 1 is the base point.

Range. Given the simulated responses at the steps, :func:`choose_range` takes the step of least
eq.-7 error and, among the windows of ``levels`` consecutive steps that contain it, the one whose
responses bracket every target with the least mean error; its step values become the factor
levels of the next full factorial (paper: best step 3, steps 1..4 -> Table 5).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from bondcal.core.errors import ConfigError, check_number
from bondcal.core.io import jsonable

from .anova import ScreeningResult
from .coding import geometric_coded, geometric_natural
from .designs import MAX_FACTOR_MAGNITUDE, Factor
from .objective import normalise_weights, relative_error, weighted_relative_error


@dataclass
class AscentPlan:
    """A path of steepest descent of the eq.-7 error.

    Attributes
    ----------
    steps : DataFrame
        ``step`` (1 = base), the moving factors in natural units (paper Table 4's columns),
        then ``<response>_pred`` and ``error_pred`` from the first-order models.
    coded_steps : DataFrame
        ``step`` and every factor (moving and held) in coded units.
    direction : Series
        ``g`` scaled so that ``max |g_j| = 1``, coded units, moving factors only.
    step_coded : Series
        Coded change per step of each moving factor.
    held : dict
        Held factor -> natural value.
    base : dict
        Moving factor -> natural value at step 1.
    responses, targets, weights
        Response names, their targets and normalised weights (eq. 7).
    factors : list of Factor
    notes : list of str
    meeting : dict or None
        :func:`target_path`: moving factor -> natural value where the first-order models meet
        the targets, whatever the path's limits (positive factors kept above 5 % of their LOW);
        None for a steepest-ascent path.
    """

    steps: pd.DataFrame
    coded_steps: pd.DataFrame
    direction: pd.Series
    step_coded: pd.Series
    held: dict
    base: dict
    responses: list[str]
    targets: dict
    weights: dict
    factors: list[Factor]
    notes: list[str] = field(default_factory=list)
    meeting: dict | None = None

    @property
    def moving(self) -> list[str]:
        return list(self.direction.index)

    def points(self) -> list[dict[str, float]]:
        """Natural values of every factor (moving and held) at each step, for an engine."""
        out = []
        for _, r in self.steps.iterrows():
            p = {f.name: float(r[f.name]) if f.name in self.moving else float(self.held[f.name])
                 for f in self.factors}
            out.append(p)
        return out

    def to_dict(self) -> dict:
        return jsonable({
            "steps": self.steps.to_dict("records"),
            "direction": dict(self.direction.items()),
            "step_coded": dict(self.step_coded.items()),
            "held": dict(self.held.items()),
            "base": dict(self.base.items()),
            "targets": dict(self.targets),
            "weights": dict(self.weights),
            "notes": list(self.notes),
        })

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def to_text(self) -> str:
        lines = ["Steepest-descent path of the eq. 7 error (step 1 = base)",
                 self.steps.to_string(index=False, float_format=lambda v: f"{v:.5g}"), ""]
        lines.append("Coded step: " + ", ".join(f"{k} {v:+.4g}" for k, v in self.step_coded.items()))
        if self.held:
            lines.append("Held: " + ", ".join(f"{k} = {v:.5g}" for k, v in self.held.items()))
        lines += [""] + [f"{i}. {n}" for i, n in enumerate(self.notes, 1)]
        return "\n".join(lines)

    def to_csv(self, path) -> None:
        """Write :attr:`steps` as CSV, atomically."""
        from bondcal.atomic import atomic_write_csv

        atomic_write_csv(path, self.steps, index=False, float_format="%.10g")


@dataclass
class AscentResult:
    """The simulated steps of a path, the best step and the range for the factorial.

    Attributes
    ----------
    table : DataFrame
        ``step``, factor columns, responses, ``<response>_rel_error`` (fraction) and ``error``
        (eq. 7, fraction) per step.
    best_step : int
        Step of least ``error``.
    window : (int, int)
        First and last step of the chosen range.
    range : dict
        Moving factor -> (low, high) natural values over the window (low < high).
    levels : dict
        Moving factor -> natural values at the window's steps, in step order (a factorial's
        levels, paper Table 5).
    held : dict
    notes : list of str
    """

    table: pd.DataFrame
    best_step: int
    window: tuple[int, int]
    range: dict
    levels: dict
    held: dict
    notes: list[str] = field(default_factory=list)

    def factors(self, units: Mapping[str, str] | None = None) -> list[Factor]:
        """The range as :class:`Factor` objects for :func:`bondcal.doe.designs.full_factorial`."""
        units = units or {}
        return [Factor(k, lo, hi, units.get(k, "")) for k, (lo, hi) in self.range.items()]

    def to_dict(self) -> dict:
        return jsonable({
            "table": self.table.to_dict("records"),
            "best_step": int(self.best_step),
            "window": list(self.window),
            "range": {k: [float(a), float(b)] for k, (a, b) in self.range.items()},
            "levels": {k: [float(v) for v in vs] for k, vs in self.levels.items()},
            "held": dict(self.held.items()),
            "notes": list(self.notes),
        })

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def to_text(self) -> str:
        t = self.table.copy()
        for c in [c for c in t.columns if c.endswith("_rel_error") or c == "error"]:
            t[c] = 100 * t[c]
        t = t.rename(columns=lambda c: c.replace("_rel_error", "_err_pct") if c != "error" else "error_pct")
        lines = ["Steepest-descent results (errors in %, eq. 7)",
                 t.to_string(index=False, float_format=lambda v: f"{v:.5g}"), "",
                 f"Best step: {self.best_step}; range: steps {self.window[0]}..{self.window[1]}", ""]
        n = max(len(v) for v in self.levels.values())
        head = f"{'Factor':<10}" + "".join(f"{'Level ' + str(i + 1):>14}" for i in range(n))
        lines.append(head)
        for k, vs in self.levels.items():
            lines.append(f"{k:<10}" + "".join(f"{v:>14.5g}" for v in vs))
        lines += [""] + [f"{i}. {n}" for i, n in enumerate(self.notes, 1)]
        return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
def _factor_list(screenings: Mapping[str, ScreeningResult], factors) -> list[Factor]:
    if factors is None:
        rng: dict = {}
        for s in screenings.values():
            rng.update(s.factor_ranges)
        first = next(iter(screenings.values()))
        missing = [f for f in first.factors if f not in rng]
        if missing:
            raise ConfigError(f"steepest_ascent_path needs the LOW/HIGH of factor '{missing[0]}' "
                              "(pass factors=[Factor(...)]).")
        return [Factor(f, *rng[f]) for f in first.factors]
    out = []
    for f in factors:
        if not isinstance(f, Factor):
            raise ConfigError("steepest_ascent_path takes factors as Factor(name, low, high) objects.")
        out.append(f)
    return out


def steepest_ascent_path(
    screenings: Mapping[str, ScreeningResult],
    factors: Sequence[Factor] | None,
    targets: Mapping[str, float],
    weights: Mapping[str, float] | None = None,
    base: Mapping[str, float] | None = None,
    step_factor: str | None = None,
    step_size: float | Mapping[str, float] | None = None,
    n_steps: int = 5,
    hold: str | Mapping[str, float] = "center",
    move: Sequence[str] | None = None,
) -> AscentPlan:
    """Path of steepest descent of the eq.-7 error under the screenings' first-order models.

    Parameters
    ----------
    screenings : {response: ScreeningResult}
        One screening per response (e.g. ``Y1``, ``Y2``), fitted on the same factors.
    factors : list of Factor or None
        LOW/HIGH of every screened factor (coding); None: the ranges the screenings recorded.
    targets : {response: float}
        Measured value of each response (its unit); non-zero.
    weights : {response: float}, optional
        Eq. 7 weights; normalised to sum 1; default equal (paper: 0.5, 0.5).
    base : {factor: float}, optional
        Natural value of moving factors at step 1; default the centre of LOW..HIGH.
    step_factor : str, optional
        The factor whose step is ``step_size``; default the one with the largest ``|g_j|``.
    step_size : float or {factor: float}, optional
        Float: natural step of ``step_factor`` (its sign is taken from the direction); default
        one coded unit. Dict: the natural step of every moving factor, used as given.
    n_steps : int
        Number of steps including the base (paper: 5).
    hold : {"center", "low", "high"} or {factor: float}
        Level of the factors that do not move (a dict gives natural values; unspecified ones
        stay at the centre).
    move : list of str, optional
        The moving factors; default those significant for any response.

    Returns
    -------
    AscentPlan

    Raises
    ------
    ConfigError
        Missing target or screening, zero target, no factor to move, unknown factor names.
    """
    responses, T, w = _checked_responses(screenings, targets, weights, "steepest_ascent_path")
    n_steps = int(check_number(n_steps, "n_steps", "steepest_ascent_path", lo=2, lo_closed=True,
                               integer=True))
    facs = _factor_list(screenings, factors)
    by_name = {f.name: f for f in facs}
    for r, s in screenings.items():
        unknown = [f for f in s.factors if f not in by_name]
        if unknown:
            raise ConfigError(f"The screening of {r} has factor '{unknown[0]}', absent from factors=.")
    move, why = _moving(screenings, facs, by_name, move)
    held_names = [f.name for f in facs if f.name not in move]
    held, hold_txt = _held_levels(hold, held_names, by_name)
    base = dict(base or {})
    for k in base:
        if k not in move:
            raise ConfigError(f"base names '{k}', which does not move; moving: {', '.join(move)}.")
    for k, v in base.items():
        v = check_number(v, f"base[{k}]", "steepest_ascent_path")
        if abs(v) > MAX_FACTOR_MAGNITUDE or (by_name[k].low > 0 and v <= 0):
            raise ConfigError(f"The base value of '{k}' must be > 0 and <= {MAX_FACTOR_MAGNITUDE:g}, as over its "
                              f"screened range {by_name[k].low:g}..{by_name[k].high:g}. Got {v:g}.")
        base[k] = v
    base_nat = {m: float(base.get(m, by_name[m].center)) for m in move}

    # coded point at step 1 and the models' predictions there
    c0 = {m: float(by_name[m].to_coded(v)) for m, v in base_nat.items()}
    c0.update({h: float(by_name[h].to_coded(v)) for h, v in held.items()})
    yb = np.array([_predict(screenings[r], c0) for r in responses])
    sgn = np.sign(T - yb)
    g = pd.Series(0.0, index=move)
    for i, r in enumerate(responses):
        s = screenings[r]
        for m in move:
            if m in s.coefficients.index:
                g[m] += w[i] * sgn[i] * s.coefficients[m] / abs(T[i])
    notes = [
        f"Moving {', '.join(move)} ({why}); "
        + (f"held {', '.join(held_names)} {hold_txt}." if held_names else "nothing held."),
        "Direction: steepest descent of eq. 7 under the first-order models, "
        "g_j = sum_i w_i sign(T_i - Y_i(base)) b_ij / |T_i|; predicted at the base: "
        + ", ".join(f"{r} {yb[i]:.5g} ({'below' if sgn[i] > 0 else 'above' if sgn[i] < 0 else 'at'} "
                    f"target {T[i]:.5g})" for i, r in enumerate(responses)) + ".",
    ]
    step_c = _montgomery_steps(g, move, by_name, step_factor, step_size, notes)
    coded, natural = _steps_table(facs, move, by_name, c0, step_c, n_steps, notes)
    dirn = g / g.abs().max() if g.abs().max() > 0 else g
    plan = _predicted_plan(screenings, responses, T, w, coded, natural, log=False, direction=dirn,
                           step_coded=step_c, held=held, base=base_nat, factors=facs, notes=notes)
    kmin = int(np.argmin(plan.steps["error_pred"].to_numpy()))
    if kmin < len(plan.steps) - 1:
        notes.append(f"The models predict the least error at step {kmin + 1} (a response passes its "
                     "target there); the simulated steps decide, but a smaller step may resolve it better.")
    return plan


def _predicted_plan(screenings, responses: list[str], T: np.ndarray, w: np.ndarray, coded: pd.DataFrame,
                    natural: pd.DataFrame, *, log: bool, **fields) -> AscentPlan:
    """The shared tail of both paths: each step's model predictions and eq.-7 error, then the plan.

    Parameters
    ----------
    screenings : {response: ScreeningResult}
        The first-order models, in coded factors (of ``ln Y`` when ``log``).
    responses : list of str
        Response names, the order of ``T`` and ``w``.
    T, w : ndarray
        Targets (the responses' units) and normalised eq.-7 weights.
    coded, natural : DataFrame
        The steps in coded units (every factor) and in natural units (moving factors); ``natural``
        gets ``<response>_pred`` and ``error_pred``.
    log : bool
        The models predict ``ln Y``.
    **fields
        The other :class:`AscentPlan` fields (``direction``, ``step_coded``, ``held``, ``base``,
        ``factors``, ``notes``, ``meeting``).
    """
    Yp = np.column_stack([[_predict(screenings[r], rec) for rec in coded.to_dict("records")]
                          for r in responses])
    if log:
        Yp = np.exp(Yp)
    for i, r in enumerate(responses):
        natural[f"{r}_pred"] = Yp[:, i]
    natural["error_pred"] = weighted_relative_error(Yp, T, w)
    return AscentPlan(
        steps=natural.reset_index(drop=True),
        coded_steps=coded.reset_index(drop=True),
        responses=responses,
        targets={r: float(T[i]) for i, r in enumerate(responses)},
        weights={r: float(w[i]) for i, r in enumerate(responses)},
        **fields,
    )


def _predict(s: ScreeningResult, c: Mapping[str, float]) -> float:
    """A screening's first-order model at the coded point ``c``."""
    return float(s.coefficients["Intercept"] + sum(s.coefficients[f] * c[f] for f in s.factors))


def _checked_responses(screenings, targets, weights, who: str) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The screened responses, their targets and normalised eq.-7 weights (one-line errors)."""
    if not screenings:
        raise ConfigError(f"{who} needs at least one screening.")
    responses = list(screenings)
    missing = [r for r in responses if r not in targets]
    if missing:
        raise ConfigError(f"No target given for response '{missing[0]}' (use --target {missing[0]}=VALUE).")
    extra = [r for r in targets if r not in screenings]
    if extra:
        raise ConfigError(f"Target for '{extra[0]}', which has no screening; responses: {', '.join(responses)}.")
    T = np.array([float(targets[r]) for r in responses])
    weighted_relative_error(T, T)  # validates the targets (finite, non-zero)
    stray = [r for r in (weights or {}) if r not in screenings]
    if stray:
        raise ConfigError(f"Weight for '{stray[0]}', which has no screening; responses: {', '.join(responses)}.")
    w = normalise_weights(None if weights is None else [weights.get(r, 0.0) for r in responses],
                          len(responses), who)
    return responses, T, w


def _moving(screenings, facs, by_name, move) -> tuple[list[str], str]:
    """The moving factors (default: significant for any response) and why they move."""
    if move is None:
        sig = {f for s in screenings.values() for f in s.significant_factors}
        move = [f.name for f in facs if f.name in sig]
        if not move:
            raise ConfigError("No factor is significant in any screening: there is no direction "
                              "to follow (pass move=[...] to choose the factors).")
        return move, "significant for at least one response"
    move = list(move)
    bad = [m for m in move if m not in by_name]
    if bad:
        raise ConfigError(f"Unknown factor '{bad[0]}' in move=; factors: {', '.join(by_name)}.")
    return move, "chosen"


def _held_levels(hold, held_names, by_name) -> tuple[dict[str, float], str]:
    """Natural levels of the factors that do not move, and how they were chosen (for the notes)."""
    held: dict[str, float] = {}
    if isinstance(hold, str):
        if hold not in ("center", "low", "high"):
            raise ConfigError(f"hold must be 'center', 'low', 'high' or a dict. Got {hold!r}.")
        for h in held_names:
            f = by_name[h]
            held[h] = {"center": f.center, "low": f.low, "high": f.high}[hold]
        return held, (f"at their {hold}" if hold != "center" else "at the centre of LOW..HIGH")
    for k in hold:
        if k not in held_names:
            raise ConfigError(f"hold names '{k}', which is not a held factor; held: "
                              f"{', '.join(held_names) or 'none'}.")
    for h in held_names:
        held[h] = float(hold.get(h, by_name[h].center))
    return held, "at the given levels"


def _montgomery_steps(g: pd.Series, move, by_name, step_factor, step_size, notes: list[str]) -> pd.Series:
    """Coded step of each moving factor: as given (a dict of natural steps), or Montgomery's
    proportional steps along ``g`` with ``step_factor`` moving ``step_size``."""
    if isinstance(step_size, Mapping):
        bad = [k for k in step_size if k not in move]
        if bad or set(step_size) != set(move):
            raise ConfigError("A dict step_size must give the natural step of every moving factor: "
                              f"{', '.join(move)}.")
        step_c = pd.Series({m: float(step_size[m]) / by_name[m].half_range for m in move})
        disagree = [m for m in move if step_c[m] * g[m] < 0]
        notes.append("Steps as given (natural units)"
                     + (f"; {', '.join(disagree)} step against the descent direction." if disagree else "."))
        return step_c
    if not np.any(g.to_numpy() != 0):
        raise ConfigError("The first-order models give no direction at the base point "
                          "(every response is at its target or has zero coefficients).")
    ref = step_factor or str(g.abs().idxmax())
    if ref not in move:
        raise ConfigError(f"step_factor '{ref}' does not move; moving: {', '.join(move)}.")
    if g[ref] == 0:
        raise ConfigError(f"step_factor '{ref}' has no component along the direction.")
    if step_size is None:
        dref = 1.0
    else:
        dref = abs(check_number(step_size, "step_size", "steepest_ascent_path",
                                lo=0)) / by_name[ref].half_range
    notes.append(f"Montgomery's steps: {ref} moves {dref:.4g} coded unit(s) "
                 f"({dref * by_name[ref].half_range:.5g} natural) per step, the others in proportion.")
    return g / abs(g[ref]) * dref


def _steps_table(facs, move, by_name, c0, step_c, n_steps, notes: list[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Coded and natural steps of the path, cut before a positive factor would reach 0."""
    ks = np.arange(n_steps)
    coded = pd.DataFrame({"step": ks + 1})
    natural = pd.DataFrame({"step": ks + 1})
    for f in facs:
        if f.name in move:
            coded[f.name] = c0[f.name] + ks * step_c[f.name]
        else:
            coded[f.name] = c0[f.name]
    for m in move:
        natural[m] = by_name[m].to_natural(coded[m].to_numpy())
    # physical positivity: a factor screened on positive values must stay positive
    bad_rows = np.zeros(n_steps, bool)
    for m in move:
        if by_name[m].low > 0:
            bad_rows |= natural[m].to_numpy() <= 0
    if bad_rows.any():
        first = int(np.argmax(bad_rows))
        notes.append(f"Path cut after step {first}: the next step makes a positive factor <= 0.")
        coded, natural = coded.iloc[:first].copy(), natural.iloc[:first].copy()
        if first < 2:
            raise ConfigError("The step is so large that step 2 makes a factor <= 0; give a smaller step_size.")
    outside = [m for m in move if (coded[m].abs() > 1 + 1e-9).any()]
    if outside:
        notes.append(f"The path leaves the screened range for {', '.join(outside)}: "
                     "the first-order predictions there are extrapolations.")
    return coded, natural


def choose_range(
    plan: AscentPlan,
    results_df: pd.DataFrame,
    targets: Mapping[str, float] | None = None,
    weights: Mapping[str, float] | None = None,
    levels: int = 4,
    where: str = "the step results",
    min_span: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> AscentResult:
    """Best step of a simulated path and the range of steps for the factorial (paper Table 5).

    Parameters
    ----------
    plan : AscentPlan
    results_df : DataFrame
        One row per simulated step: the plan's response columns, and ``step`` (else rows are
        taken in step order). Factor columns, when present, are checked against the plan.
    targets, weights : {response: float}, optional
        Default: the plan's.
    levels : int
        Number of consecutive steps in the range (= the factorial's levels per factor).
    min_span : {factor: float}, optional
        Least natural width of a moving factor's range. A narrower window is widened to it,
        centred on the best step (kept above 0 for a positive factor), and its levels are then
        ``levels`` equal divisions: a range narrower than the runs' scatter leaves a surrogate
        fitting noise.
    bounds : {factor: (low, high)}, optional
        Natural bounds a widened range may not leave (the path's limits); it is shifted inside
        them, and cut where they are narrower than ``min_span``.

    Returns
    -------
    AscentResult
    """
    targets = dict(plan.targets if targets is None else targets)
    resp = plan.responses
    miss = [r for r in resp if r not in results_df.columns]
    if miss:
        raise ConfigError(f"Response column '{miss[0]}' is missing from {where}.")
    missing_t = [r for r in resp if r not in targets]
    if missing_t:
        raise ConfigError(f"No target given for response '{missing_t[0]}'.")
    T = np.array([float(targets[r]) for r in resp])
    wd = plan.weights if weights is None else weights
    w = normalise_weights([wd.get(r, 0.0) for r in resp], len(resp), "choose_range")
    df = results_df.copy()
    if "step" not in df.columns:
        df.insert(0, "step", np.arange(1, len(df) + 1))
    df = df.sort_values("step").reset_index(drop=True)
    steps = df["step"].to_numpy()
    if len(df) < 2 or np.any(np.diff(steps) != 1):
        raise ConfigError(f"{where} must hold at least 2 consecutive steps. Got steps {steps.tolist()}.")
    known = set(plan.steps["step"].tolist())
    unknown = [int(s) for s in steps if s not in known]
    if unknown:
        raise ConfigError(f"Step {unknown[0]} of {where} is not in the plan (steps 1..{len(known)}).")
    notes: list[str] = []
    pl = plan.steps.set_index("step")
    for m in plan.moving:
        if m in df.columns:
            ref = pl.loc[steps, m].to_numpy()
            if not np.allclose(df[m].to_numpy(dtype=float), ref, rtol=1e-3, atol=0):
                notes.append(f"The {m} values in {where} differ from the plan's by more than 0.1%.")
        else:
            df[m] = pl.loc[steps, m].to_numpy()
    Y = df[resp].to_numpy(dtype=float)
    bad = np.argwhere(~np.isfinite(Y))
    if bad.size:
        i, j = bad[0]
        raise ConfigError(f"{resp[j]} is missing or not finite at step {int(steps[i])} of {where}.")
    rel = relative_error(Y, T)
    err = weighted_relative_error(Y, T, w)
    table = df[["step", *plan.moving, *resp]].copy()
    for j, r in enumerate(resp):
        table[f"{r}_rel_error"] = rel[:, j]
    table["error"] = err
    ib = int(np.argmin(err))
    best = int(steps[ib])

    n = len(df)
    L = int(check_number(levels, "levels", "choose_range", lo=2, lo_closed=True, integer=True))
    if L > n:
        notes.append(f"Only {n} steps: the range spans all of them ({L} levels asked).")
        L = n
    cands = [(a, a + L - 1) for a in range(0, n - L + 1) if a <= ib <= a + L - 1]

    def brackets(a: int, b: int) -> bool:
        seg = Y[a:b + 1]
        return bool(np.all((seg.min(axis=0) <= T) & (T <= seg.max(axis=0))))

    br = [c for c in cands if brackets(*c)]
    pool = br or cands
    a, b = min(pool, key=lambda c: (err[c[0]:c[1] + 1].mean(), c[0]))
    if not br:
        notes.append("No window of steps around the best one brackets every target: the range "
                     "is the window of least mean error; consider a longer or shifted path.")
    if ib == n - 1:
        notes.append("The least error is at the last step: the optimum may lie beyond the path.")
    elif ib == 0:
        notes.append("The least error is at the first step: the optimum may lie before the base.")
    if not (np.all(np.diff(err[: ib + 1]) <= 0) and np.all(np.diff(err[ib:]) >= 0)):
        notes.append("The error does not fall then rise monotonically along the path.")
    rng = {m: (float(table[m].iloc[a:b + 1].min()), float(table[m].iloc[a:b + 1].max()))
           for m in plan.moving}
    lev = {m: [float(v) for v in table[m].iloc[a:b + 1]] for m in plan.moving}
    widened = []
    for m, span in (min_span or {}).items():
        if m not in rng or rng[m][1] - rng[m][0] >= span:
            continue
        centre = float(table[m].iloc[ib])
        lo = centre - span / 2
        if lo <= 0 < centre:  # a positive factor stays positive
            lo = 0.5 * min(rng[m][0], centre)
        blo, bhi = (bounds or {}).get(m, (-np.inf, np.inf))
        lo = max(min(lo, bhi - span), blo)  # shifted inside the bounds
        hi = min(lo + span, bhi)
        if hi - lo <= rng[m][1] - rng[m][0]:
            continue
        rng[m] = (lo, hi)
        lev[m] = [float(v) for v in np.linspace(lo, hi, b - a + 1)]
        widened.append(m)
    if widened:
        notes.append(f"The steps' range of {', '.join(widened)} was narrower than min_span; widened to it about "
                     f"the best step, with {b - a + 1} equal levels.")
    notes.insert(0, f"Best step {best} (eq. 7 error {100 * err[ib]:.3g}%); range from steps "
                    f"{int(steps[a])}..{int(steps[b])}, {b - a + 1} levels per factor"
                    + (", bracketing every target." if br else "."))
    return AscentResult(table=table, best_step=best, window=(int(steps[a]), int(steps[b])),
                        range=rng, levels=lev, held=dict(plan.held), notes=notes)


def target_path(
    screenings: Mapping[str, ScreeningResult],
    factors: Sequence[Factor] | None,
    targets: Mapping[str, float],
    weights: Mapping[str, float] | None = None,
    base: Mapping[str, float] | None = None,
    n_steps: int = 5,
    reach: float = 1.25,
    spacing: float | None = None,
    hold: str | Mapping[str, float] = "center",
    move: Sequence[str] | None = None,
    limits: Mapping[str, tuple[float, float]] | None = None,
    scale: str = "linear",
) -> AscentPlan:
    """Path from the base straight toward the point where the first-order models meet the targets.

    With two responses the eq.-7 gradient direction of :func:`steepest_ascent_path` zig-zags as
    soon as one response passes its target, and its unit steps cannot walk far when the targets
    lie well outside the screened box. This path instead solves the screenings' first-order
    models for the targets: the smallest coded move ``dc`` (least squares, rows scaled by
    ``w_i / |T_i|``, a vanishing ridge choosing the least-norm solution among exact ones) with
    ``B dc = T - Y(base)`` inside ``limits``; the steps are ``c_k = c_0 + k * spacing * dc``.
    With the default ``spacing = reach / (n_steps - 1)`` the last step lies ``reach`` times as far
    as the predicted target point, so the simulated steps can bracket it.

    Parameters
    ----------
    screenings, factors, targets, weights, base, hold, move
        As :func:`steepest_ascent_path`.
    n_steps : int
        Number of steps including the base. Calling again with a larger ``n_steps`` and the same
        ``spacing`` extends the same path (its first steps are unchanged).
    reach : float
        Fraction of the way to the predicted target point covered by ``n_steps`` steps.
    spacing : float, optional
        Fraction of ``dc`` per step (overrides ``reach``).
    limits : {factor: (low, high)}, optional
        Natural bounds the path may not leave (e.g. the largest bond radius a packing allows).
        Factors screened on positive values stay above 5% of their LOW.
    scale : {"linear", "log"}
        ``"log"``: the screenings were fitted to ``ln Y`` (pass them so) and the factors are coded
        geometrically (``c = (ln x - ln sqrt(LOW HIGH)) / ln sqrt(HIGH/LOW)``, the same +-1 at LOW
        and HIGH), i.e. power-law models ``Y ~ prod x_j^b_j``. DEM responses scale that way with
        stiffness, strength and bond radius (load ~ sigma_c RB^2), so the extrapolation far outside
        the box is much safer than a linear one, and factors stay positive.

    Returns
    -------
    AscentPlan
        ``direction`` is ``dc`` scaled to ``max |dc_j| = 1``; ``step_coded`` is ``spacing * dc``.
    """
    plan0 = steepest_ascent_path(screenings, factors, targets, weights, base=base, n_steps=2,
                                 hold=hold, move=move)
    facs, movers, responses = plan0.factors, plan0.moving, plan0.responses
    by_name = {f.name: f for f in facs}
    n_steps = int(check_number(n_steps, "n_steps", "target_path", lo=2, lo_closed=True, integer=True))
    reach = float(check_number(reach, "reach", "target_path", lo=0))
    T = np.array([plan0.targets[r] for r in responses])
    w = np.array([plan0.weights[r] for r in responses])
    c0 = plan0.coded_steps.iloc[0]
    if scale not in ("linear", "log"):
        raise ConfigError(f"scale must be 'linear' or 'log'. Got {scale!r} instead.")
    log = scale == "log"
    if log:
        bad = [f.name for f in facs if f.low <= 0]
        if bad:
            raise ConfigError(f"scale = 'log' needs positive factor ranges; '{bad[0]}' has LOW <= 0.")
        if np.any(T <= 0):
            raise ConfigError("scale = 'log' needs positive targets.")
        c0 = pd.Series({**{m: float(_to_coded(by_name[m], v, log)) for m, v in plan0.base.items()},
                        **{h: float(_to_coded(by_name[h], v, log)) for h, v in plan0.held.items()}})
    dc, lo, hi = _meeting_move(screenings, responses, movers, by_name, c0, T, w, limits, log)
    spacing = reach / (n_steps - 1) if spacing is None else float(
        check_number(spacing, "spacing", "target_path", lo=0))

    ks = np.arange(n_steps)
    coded = pd.DataFrame({"step": ks + 1})
    natural = pd.DataFrame({"step": ks + 1})
    for f in facs:
        if f.name in movers:
            j = movers.index(f.name)
            path = c0[f.name] + ks * spacing * dc[f.name]
            coded[f.name] = np.clip(path, c0[f.name] + lo[j], c0[f.name] + hi[j])
        else:
            coded[f.name] = c0[f.name]
    for m in movers:
        natural[m] = _to_natural(by_name[m], coded[m].to_numpy(), log)
    notes = [plan0.notes[0]] + _target_path_notes(screenings, responses, movers, by_name, c0, dc, lo, hi, log,
                                                  spacing, n_steps, coded)
    return _predicted_plan(screenings, responses, T, w, coded, natural, log=log, direction=dc / dc.abs().max(),
                           step_coded=dc * spacing, held=dict(plan0.held), base=dict(plan0.base), factors=facs,
                           notes=notes, meeting=_meeting_point(screenings, responses, movers, by_name, c0, T, w, log))


def _meeting_point(screenings, responses, movers, by_name, c0, T, w, log: bool) -> dict[str, float]:
    """Where the first-order models meet the targets with no limits but positivity (natural)."""
    dc, _, _ = _meeting_move(screenings, responses, movers, by_name, c0, T, w, None, log)
    return {m: float(_to_natural(by_name[m], c0[m] + dc[m], log)) for m in movers}


def _to_coded(f: Factor, x, log: bool):
    """Coded value of ``x``: linear, or geometric (``log``: +-1 at LOW and HIGH in ln x)."""
    if not log:
        return f.to_coded(x)
    return geometric_coded(x, f.low, f.high, centred=True)


def _to_natural(f: Factor, c, log: bool):
    """Natural value of the coded ``c`` (the inverse of :func:`_to_coded`)."""
    if not log:
        return f.to_natural(c)
    return geometric_natural(c, f.low, f.high, centred=True)


def _meeting_move(screenings, responses, movers, by_name, c0, T, w, limits, log: bool):
    """The least coded move ``dc`` from ``c0`` where the first-order models meet the targets
    (rows scaled by ``w_i / |T_i|``, or ``w_i`` in log scale; a vanishing ridge picks the least-norm
    exact solution) inside ``limits``, and its coded bounds ``lo``, ``hi`` per mover."""
    from scipy.optimize import lsq_linear

    B = np.array([[float(screenings[r].coefficients.get(m, 0.0)) for m in movers] for r in responses])
    yb = np.array([_predict(screenings[r], c0) for r in responses])
    row = w if log else w / np.abs(T)
    A = B * row[:, None]
    rhs = ((np.log(T) if log else T) - yb) * row
    lam = 1e-9 * max(float(np.max(np.abs(A))), 1e-300) ** 2
    lo = np.full(len(movers), -np.inf)
    hi = np.full(len(movers), np.inf)
    limits = dict(limits or {})
    stray = [k for k in limits if k not in by_name]
    if stray:
        raise ConfigError(f"limits names '{stray[0]}', which is not a factor; factors: {', '.join(by_name)}.")
    for j, m in enumerate(movers):
        f = by_name[m]
        lo_nat, hi_nat = limits.get(m, (-np.inf, np.inf))
        if f.low > 0:
            lo_nat = max(lo_nat, 0.05 * f.low)
        lo[j] = float(_to_coded(f, lo_nat, log)) - c0[m] if np.isfinite(lo_nat) else -np.inf
        hi[j] = float(_to_coded(f, hi_nat, log)) - c0[m] if np.isfinite(hi_nat) else np.inf
        if lo[j] > 0 or hi[j] < 0:
            raise ConfigError(f"The base value of '{m}' lies outside its limits "
                              f"[{lo_nat:.5g}, {hi_nat:.5g}].")
    sol = lsq_linear(np.vstack([A, np.sqrt(lam) * np.eye(len(movers))]),
                     np.concatenate([rhs, np.zeros(len(movers))]), bounds=(lo, hi))
    dc = pd.Series(sol.x, index=movers)
    if not np.any(dc.to_numpy() != 0):
        raise ConfigError("The first-order models give no move toward the targets from the base point.")
    return dc, lo, hi


def _target_path_notes(screenings, responses, movers, by_name, c0, dc, lo, hi, log, spacing, n_steps,
                       coded) -> list[str]:
    """What :func:`target_path` did: where the models meet the targets, the steps, the bounds."""
    meet = {m: float(_to_natural(by_name[m], c0[m] + dc[m], log)) for m in movers}
    y_meet = np.array([_predict(screenings[r], {**c0.to_dict(), **{m: c0[m] + dc[m] for m in movers}})
                       for r in responses])
    if log:
        y_meet = np.exp(y_meet)
    active = [m for j, m in enumerate(movers) if np.isclose(dc[m], lo[j]) or np.isclose(dc[m], hi[j])]
    notes = ["Direction: toward the point where the first-order models "
             + ("of ln Y in geometrically coded factors (power laws) " if log else "")
             + "meet every target (least coded move, rows weighted "
             + ("w_i" if log else "w_i/|T_i|") + "): "
             + ", ".join(f"{m} = {v:.5g}" for m, v in meet.items())
             + " (predicted " + ", ".join(f"{r} {y_meet[i]:.5g}" for i, r in enumerate(responses)) + ").",
             f"Steps: {spacing:.4g} of that move per step; step {n_steps} is "
             f"{spacing * (n_steps - 1):.3g} of the way."]
    if active:
        notes.append(f"Limited by the bounds of {', '.join(active)}: the models cannot meet every "
                     "target inside them; the path goes as near as the bounds allow.")
    outside = [m for m in movers if (coded[m].abs() > 1 + 1e-9).any()]
    if outside:
        notes.append(f"The path leaves the screened range for {', '.join(outside)}: "
                     "the first-order predictions there are extrapolations.")
    return notes
