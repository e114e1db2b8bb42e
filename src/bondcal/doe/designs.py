"""Experimental designs over bond-parameter factors, in natural and coded units.

A :class:`Design` holds the same runs twice: ``natural`` (the factor values a simulation uses, in
the factor's unit) and ``coded`` (``-1`` at ``low``, ``+1`` at ``high``, linear in between). Both
are DataFrames with a ``run`` column (1-based standard order), the factor columns and, for a
Plackett-Burman design, the unused columns ``D1..Dm`` kept as dummies (``+-1``, error estimate).
A seeded randomisation adds a ``run_order`` column and sorts the rows by it, as Design-Expert's
"Run" column does; ``run`` keeps the standard order.

Sources: Plackett-Burman from the published generator (paper's method, written here because the
libraries build PB from Hadamard matrices, whose run order differs); full factorial by
:func:`itertools.product`-style grids; Latin hypercube and Sobol from :mod:`scipy.stats.qmc`;
central composite and Box-Behnken from pyDOE.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from bondcal.core.errors import ConfigError, check_number

#: Plackett & Burman (1946) generator row for N = 12; each next run is the previous one shifted
#: cyclically one place to the right, and run 12 is all minus.
PB12_GENERATOR = (1, 1, -1, 1, 1, 1, -1, -1, -1, 1, -1)

#: Published cyclic generators (Plackett & Burman 1946) for the run counts bondcal offers.
PB_GENERATORS: dict[int, tuple[int, ...]] = {
    12: PB12_GENERATOR,
    20: (1, 1, -1, -1, 1, 1, 1, 1, -1, 1, -1, 1, -1, -1, -1, -1, 1, 1, -1),
    24: (1, 1, 1, 1, 1, -1, 1, -1, 1, 1, -1, -1, 1, 1, -1, -1, 1, -1, 1, -1, -1, -1, -1),
}


MAX_FACTOR_MAGNITUDE = 1e150  # far above any DEM parameter, far below float overflow
MIN_RELATIVE_RANGE = 1e-9  # narrower, and levels written with 10 significant digits round together


@dataclass(frozen=True)
class Factor:
    """A design factor: a model parameter varied between ``low`` and ``high``.

    Parameters
    ----------
    name : str
        Column name (``X1`` or a parameter key such as ``bond.radius``).
    low, high : float
        Natural values coded as -1 and +1, in ``unit``; finite, ``low < high``.
    unit : str
        Unit of the natural values (SI recommended), for tables and plots.
    """

    name: str
    low: float
    high: float
    unit: str = ""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError(f"A factor needs a non-empty name. Got {self.name!r} instead.")
        bad = [c for c in self.name if c == "," or not c.isprintable()]
        if bad or self.name != self.name.strip():
            why = f"{bad[0]!r} in it" if bad else "spaces at its ends"
            raise ConfigError(f"Factor name {self.name!r} has {why}: the commands list factors "
                              "comma-separated (--factors X1,X2), so a name is one printable word "
                              "or key without commas.")
        for what in ("low", "high"):
            v = getattr(self, what)
            try:
                fv = float(v)
            except (TypeError, ValueError):
                fv = math.nan
            if not math.isfinite(fv):
                raise ConfigError(
                    f"The '{what}' value of factor '{self.name}' must be a finite number. "
                    f"Got {v!r} instead."
                )
            object.__setattr__(self, what, fv)
        if not self.low < self.high:
            raise ConfigError(
                f"Factor '{self.name}' needs LOW < HIGH. Got LOW={self.low:g}, HIGH={self.high:g}."
            )
        # Coding takes HIGH - LOW; a range wider than a float holds gives inf levels silently.
        if max(abs(self.low), abs(self.high)) > MAX_FACTOR_MAGNITUDE:
            raise ConfigError(
                f"Factor '{self.name}': LOW and HIGH must lie within +-{MAX_FACTOR_MAGNITUDE:g} "
                f"(the design's levels are computed from HIGH - LOW). "
                f"Got LOW={self.low:g}, HIGH={self.high:g}."
            )
        if not self.high - self.low > MIN_RELATIVE_RANGE * max(abs(self.low), abs(self.high), 1e-300):
            raise ConfigError(
                f"Factor '{self.name}': the range LOW={self.low!r} to HIGH={self.high!r} is too narrow "
                f"for its levels to differ in a design's 10 significant digits (HIGH - LOW must exceed "
                f"{MIN_RELATIVE_RANGE:g} of the larger magnitude)."
            )

    @property
    def center(self) -> float:
        """Natural value at coded 0."""
        return 0.5 * (self.low + self.high)

    @property
    def half_range(self) -> float:
        """Natural change for one coded unit."""
        return 0.5 * (self.high - self.low)

    def to_coded(self, x):
        """Natural value(s) -> coded units."""
        return (np.asarray(x, dtype=float) - self.center) / self.half_range

    def to_natural(self, c):
        """Coded value(s) -> natural units (exactly LOW and HIGH at -1 and +1)."""
        c = np.asarray(c, dtype=float)
        x = self.center + c * self.half_range
        return np.where(c == -1.0, self.low, np.where(c == 1.0, self.high, x))

    @classmethod
    def parse(cls, text: str, unit: str = "") -> Factor:
        """Parse ``NAME=LOW:HIGH`` (the CLI's ``--factor``)."""
        name, sep, rng = text.partition("=")
        lo, sep2, hi = rng.partition(":")
        if not sep or not sep2 or not name.strip():
            raise ConfigError(f"--factor must read NAME=LOW:HIGH, e.g. X1=6.4e9:9.6e9. Got {text!r}.")

        def num(s: str, what: str) -> float:
            try:
                return float(s)
            except ValueError:
                raise ConfigError(
                    f"The {what} value of --factor {text!r} must be a number. Got {s!r}."
                ) from None

        return cls(name.strip(), num(lo, "LOW"), num(hi, "HIGH"), unit)


@dataclass
class Design:
    """Runs of an experimental design.

    Attributes
    ----------
    factors : list of Factor
        The varied factors, in column order.
    natural, coded : DataFrame
        ``run`` (1-based standard order), optional ``run_order``, one column per factor and, for
        Plackett-Burman, dummy columns ``D1..Dm`` (``+-1`` in both frames).
    kind : str
        ``pb``, ``factorial``, ``lhs``, ``sobol``, ``ccd`` or ``bbd``.
    dummies : list of str
        Names of the dummy columns (empty unless ``kind == "pb"``).
    notes : list of str
        What was chosen on the user's behalf (levels, alpha, extrapolation...).
    """

    factors: list[Factor]
    natural: pd.DataFrame
    coded: pd.DataFrame
    kind: str
    dummies: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def factor_names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def n_runs(self) -> int:
        return len(self.natural)

    def points(self) -> list[dict[str, float]]:
        """Natural factor values of each run, in row order (for an engine's ``evaluate``)."""
        return self.natural[self.factor_names].to_dict("records")

    def table(self) -> pd.DataFrame:
        """One frame: run columns, natural factor values, dummies, then ``<name>_coded``."""
        lead = [c for c in ("run", "run_order") if c in self.natural]
        out = self.natural[lead + self.factor_names + self.dummies].copy()
        for f in self.factor_names:
            out[f"{f}_coded"] = self.coded[f].to_numpy()
        return out

    def to_csv(self, path) -> None:
        """Write :meth:`table` as CSV (natural and coded values, full float precision), atomically."""
        from bondcal.atomic import atomic_write_csv

        atomic_write_csv(path, self.table(), index=False, float_format="%.10g")


# --------------------------------------------------------------------------------------------
def _check_factors(factors: Sequence[Factor], owner: str, min_k: int = 1) -> list[Factor]:
    factors = list(factors)
    if not all(isinstance(f, Factor) for f in factors):
        raise ConfigError(f"{owner} takes Factor objects (name, low, high).")
    if len(factors) < min_k:
        raise ConfigError(f"{owner} needs at least {min_k} factor(s). Got {len(factors)}.")
    names = [f.name for f in factors]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{owner}: factor '{dup[0]}' is given more than once.")
    return factors


def _build(
    factors: list[Factor],
    coded: np.ndarray,
    kind: str,
    *,
    natural: np.ndarray | None = None,
    dummies: np.ndarray | None = None,
    seed=None,
    randomize: bool = False,
    notes: list[str] | None = None,
) -> Design:
    names = [f.name for f in factors]
    n = coded.shape[0]
    if natural is None:
        natural = np.column_stack([f.to_natural(coded[:, j]) for j, f in enumerate(factors)])
    cdf = pd.DataFrame(coded, columns=names)
    ndf = pd.DataFrame(natural, columns=names)
    dnames: list[str] = []
    if dummies is not None and dummies.shape[1]:
        dnames = [f"D{i + 1}" for i in range(dummies.shape[1])]
        for frame in (cdf, ndf):
            for i, d in enumerate(dnames):
                frame[d] = dummies[:, i].astype(float)
    _check_column_names(names, dnames, kind)
    for frame in (cdf, ndf):
        frame.insert(0, "run", np.arange(1, n + 1))
    notes = list(notes or [])
    if randomize:
        order = np.random.default_rng(seed).permutation(n) + 1
        for frame in (cdf, ndf):
            frame.insert(1, "run_order", order)
        cdf = cdf.sort_values("run_order", kind="stable").reset_index(drop=True)
        ndf = ndf.sort_values("run_order", kind="stable").reset_index(drop=True)
        notes.append(f"Run order randomised with seed {seed!r}; 'run' keeps the standard order.")
    return Design(factors, ndf, cdf, kind, dnames, notes)


def _check_column_names(names: list[str], dummies: list[str], kind: str) -> None:
    """A factor may not be named as a column the design writes itself (``run``, ``run_order``, a
    dummy, another factor's ``<name>_coded``): the CSV would hold two columns of one name, and
    the one read back would be the wrong one."""
    own = {"run": "the run number", "run_order": "the randomised order"}
    own.update({d: "a dummy column of the Plackett-Burman design" for d in dummies})
    own.update({f"{nm}_coded": f"factor '{nm}' in coded units" for nm in names})
    for nm in names:
        if nm in own:
            raise ConfigError(f"Factor name '{nm}' is the name of a column the {kind} design writes "
                              f"itself ({own[nm]}); rename the factor.")


def plackett_burman_matrix(n_runs: int = 12) -> np.ndarray:
    """Standard-order Plackett-Burman matrix, shape ``(n_runs, n_runs - 1)``, entries +-1.

    Row 1 is the published generator, row ``i + 1`` is row ``i`` shifted cyclically one place
    right, the last row is all -1. Columns are mutually orthogonal.
    """
    if n_runs not in PB_GENERATORS:
        raise ConfigError(
            f"Plackett-Burman designs are offered with {sorted(PB_GENERATORS)} runs. Got {n_runs!r}."
        )
    g = np.array(PB_GENERATORS[n_runs], dtype=int)
    rows = [np.roll(g, i) for i in range(n_runs - 1)]
    rows.append(-np.ones(n_runs - 1, dtype=int))
    return np.array(rows)


def plackett_burman(
    factors: Sequence[Factor], n_runs: int = 12, seed=None, randomize: bool | None = None
) -> Design:
    """Plackett-Burman screening design (paper: 12 runs, 5 factors, 6 dummies).

    Factors take the first columns of :func:`plackett_burman_matrix`, the rest become dummy
    columns ``D1..`` used by :func:`bondcal.doe.anova.screening_anova` as the error estimate.

    Parameters
    ----------
    factors : sequence of Factor
        At most ``n_runs - 2`` factors (at least one column must be left for error).
    n_runs : {12, 20, 24}
    seed : int, optional
        Seed of the randomised run order; giving one randomises unless ``randomize=False``.
    randomize : bool, optional
        Randomise the run order (default: only when ``seed`` is given).
    """
    factors = _check_factors(factors, "plackett_burman")
    M = plackett_burman_matrix(n_runs)
    k = len(factors)
    if k > n_runs - 2:
        raise ConfigError(
            f"A {n_runs}-run Plackett-Burman design takes at most {n_runs - 2} factors "
            f"(one column is kept for error). Got {k}."
        )
    if randomize is None:
        randomize = seed is not None
    notes = [
        f"Plackett-Burman N={n_runs}: generator {' '.join('+' if v > 0 else '-' for v in PB_GENERATORS[n_runs])} "
        f"cycled, last run all minus; columns {k + 1}..{n_runs - 1} kept as dummies D1..D{n_runs - 1 - k}."
    ]
    return _build(
        factors, M[:, :k].astype(float), "pb", dummies=M[:, k:], seed=seed,
        randomize=randomize, notes=notes,
    )


def full_factorial(
    factors: Sequence[Factor],
    levels: int | Sequence[int] | Sequence[Sequence[float]] | Mapping[str, Sequence[float]] = 4,
    seed=None,
    randomize: bool | None = None,
) -> Design:
    """Full factorial grid (paper: 4 factors x 4 levels = 256 runs).

    Parameters
    ----------
    factors : sequence of Factor
    levels : int, list of int, list of value lists, or {name: values}
        An int ``L >= 2``: ``L`` equally spaced levels from ``low`` to ``high`` inclusive for
        every factor; a list of ints: one count per factor; value lists: the natural levels
        (e.g. the steepest-ascent steps, paper Table 5), in any order, distinct.
    seed, randomize
        As for :func:`plackett_burman`.

    The first factor varies slowest (row-major order, Design-Expert's standard order).
    """
    factors = _check_factors(factors, "full_factorial")
    k = len(factors)
    if isinstance(levels, Mapping):
        missing = [f.name for f in factors if f.name not in levels]
        if missing:
            raise ConfigError(f"full_factorial: no levels given for factor '{missing[0]}'.")
        levels = [levels[f.name] for f in factors]
    if isinstance(levels, (int, np.integer)) and not isinstance(levels, bool):
        levels = [int(levels)] * k
    levels = list(levels)
    if len(levels) != k:
        raise ConfigError(f"full_factorial needs levels for {k} factors. Got {len(levels)}.")
    counts_ = [int(lev) if isinstance(lev, (int, np.integer)) and not isinstance(lev, bool) else len(lev)
               for lev in levels]
    _check_runs(math.prod(counts_), f"runs of the full factorial ({' x '.join(map(str, counts_))} levels)",
                "full_factorial", "use fewer levels or factors", k)
    grids = []
    for f, lev in zip(factors, levels):
        if isinstance(lev, (int, np.integer)) and not isinstance(lev, bool):
            if lev < 2:
                raise ConfigError(f"Factor '{f.name}' needs at least 2 levels. Got {lev}.")
            grids.append(np.linspace(f.low, f.high, int(lev)))
        else:
            vals = np.asarray(lev, dtype=float).ravel()
            if vals.size < 2 or not np.all(np.isfinite(vals)) or np.unique(vals).size != vals.size:
                raise ConfigError(
                    f"The levels of factor '{f.name}' must be at least 2 distinct finite numbers. "
                    f"Got {vals.tolist()}."
                )
            grids.append(vals)
    mesh = np.meshgrid(*grids, indexing="ij")
    natural = np.column_stack([m.ravel() for m in mesh])
    coded = np.column_stack([f.to_coded(natural[:, j]) for j, f in enumerate(factors)])
    if randomize is None:
        randomize = seed is not None
    counts = "x".join(str(len(g)) for g in grids)
    notes = [f"Full factorial {counts} = {natural.shape[0]} runs; first factor varies slowest."]
    out = [f.name for f, g in zip(factors, grids) if g.min() < f.low or g.max() > f.high]
    if out:
        notes.append(f"Levels of {', '.join(out)} lie outside LOW..HIGH (coded beyond +-1).")
    return _build(factors, coded, "factorial", natural=natural, seed=seed,
                  randomize=randomize, notes=notes)


def _pydoe(name: str):
    """pyDOE's design function ``name``; a one-line error when pyDOE is not installed."""
    try:
        import pydoe
    except ModuleNotFoundError:
        raise ConfigError(f"This design needs pyDOE ({name}): pip install 'pyDOE>=1.6'.") from None
    return getattr(pydoe, name)


def _check_n(n, owner: str, k: int) -> int:
    from bondcal.core.errors import check_number

    n = int(check_number(n, "n", owner, lo=2, lo_closed=True, integer=True))
    _check_runs(n, "runs", owner, "ask for fewer points", k)
    return n


#: Bytes a design holds per cell of its table (natural and coded floats, the table's copy, its CSV).
BYTES_PER_CELL = 48


def _check_runs(n: float, what: str, owner: str, advice: str, k: int) -> None:
    """Refuse a design of more runs than :mod:`bondcal.limits` allows, or whose table of ``n`` runs
    of ``k`` factors (natural and coded columns) outgrows ``BONDCAL_MAX_MEMORY``, before building it
    (100000 LHS runs of 300 factors ran for minutes towards 3 GiB)."""
    from bondcal.limits import Limits, check_count, limits

    check_count(n, what, owner, "max_runs", advice)
    need = float(n) * (2 * k + 2) * BYTES_PER_CELL
    lim = limits().max_memory
    if not need <= lim:
        raise ConfigError(f"{owner}: {int(n)} runs x {k} factors need about {need / 2**30:.3g} GiB for the design's "
                          f"table, above the memory limit of {lim / 2**30:.3g} GiB ({Limits.variable('max_memory')}); "
                          f"ask for fewer runs or factors.")


def latin_hypercube(factors: Sequence[Factor], n: int, seed=None) -> Design:
    """Latin hypercube sample of ``n`` runs over the factor box (scipy.stats.qmc)."""
    from scipy.stats import qmc

    factors = _check_factors(factors, "latin_hypercube")
    n = _check_n(n, "latin_hypercube", len(factors))
    u = qmc.LatinHypercube(d=len(factors), seed=np.random.default_rng(seed)).random(n)
    return _build(factors, 2.0 * u - 1.0, "lhs",
                  notes=[f"Latin hypercube, {n} runs, seed {seed!r}."])


def sobol(factors: Sequence[Factor], n: int, seed=None) -> Design:
    """Scrambled Sobol sample of ``n`` runs over the factor box (scipy.stats.qmc).

    A power of two keeps the sequence balanced; other ``n`` are allowed and noted.
    """
    import warnings

    from scipy.stats import qmc

    factors = _check_factors(factors, "sobol")
    n = _check_n(n, "sobol", len(factors))
    eng = qmc.Sobol(d=len(factors), scramble=True, seed=np.random.default_rng(seed))
    notes = [f"Scrambled Sobol sequence, {n} runs, seed {seed!r}."]
    if n & (n - 1):
        notes.append(f"{n} is not a power of 2: the Sobol points lose some balance.")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the balance warning, noted above
        u = eng.random(n)
    return _build(factors, 2.0 * u - 1.0, "sobol", notes=notes)


def central_composite(
    factors: Sequence[Factor],
    alpha: str | float = "rotatable",
    center: int | tuple[int, int] = (4, 4),
    face: str = "circumscribed",
    seed=None,
    randomize: bool | None = None,
) -> Design:
    """Central composite design (pyDOE ``ccdesign``): 2^k corners at +-1, 2k axial points, centres.

    Parameters
    ----------
    alpha : {"rotatable", "orthogonal"} or float
        Axial distance in coded units; a number is used as given (1.0 = face-centred).
    center : int or (int, int)
        Centre points in the factorial and axial blocks (an int: all in the factorial block).
    face : {"circumscribed", "inscribed", "faced"}
        pyDOE's face option; with a numeric ``alpha`` the axial points are placed at +-alpha.

    Circumscribed axial points lie outside LOW..HIGH; check that those values are physical.
    """
    ccdesign = _pydoe("ccdesign")
    factors = _check_factors(factors, "central_composite", min_k=2)
    k = len(factors)
    if isinstance(center, (int, np.integer)):
        center = (int(center), 0)
    c = tuple(int(v) for v in center)
    if len(c) != 2 or min(c) < 0:
        raise ConfigError(f"central_composite: center must be an int or two ints >= 0. Got {center!r}.")
    _check_runs(2.0**k + 2 * k + sum(c), f"runs of the central composite design of {k} factors",
                "central_composite", "use fewer factors or centre points", k)
    if isinstance(alpha, str):
        key = {"rotatable": "r", "r": "r", "orthogonal": "o", "o": "o"}.get(alpha.lower())
        if key is None:
            raise ConfigError(f"central_composite: alpha must be 'rotatable', 'orthogonal' or a number. Got {alpha!r}.")
        coded = ccdesign(k, center=c, alpha=key, face=face)
        a = float(np.abs(coded).max()) if face == "circumscribed" else 1.0
    else:
        a = float(alpha)
        if not 0 < a <= 100:
            raise ConfigError(f"central_composite: alpha must be > 0 and <= 100 (coded units). Got {alpha!r}.")
        coded = ccdesign(k, center=c, alpha="r", face="circumscribed")
        axial = np.isclose(np.abs(coded).sum(axis=1), np.abs(coded).max()) & (
            np.count_nonzero(coded, axis=1) == 1
        )
        coded[axial] = np.sign(coded[axial]) * a
    if randomize is None:
        randomize = seed is not None
    notes = [f"Central composite, k={k}, alpha={a:.4g}, centre points {c}, {coded.shape[0]} runs."]
    if a > 1 and face == "circumscribed":
        notes.append("Axial points at +-alpha lie outside LOW..HIGH.")
    return _build(factors, coded, "ccd", seed=seed, randomize=randomize, notes=notes)


def box_behnken(factors: Sequence[Factor], center: int | None = None, seed=None,
                randomize: bool | None = None) -> Design:
    """Box-Behnken design (pyDOE ``bbdesign``), 3 or more factors, every point inside the box."""
    bbdesign = _pydoe("bbdesign")
    factors = _check_factors(factors, "box_behnken", min_k=3)
    k = len(factors)
    if center is not None:  # a negative count reached numpy: "negative dimensions are not allowed", a traceback
        center = int(check_number(center, "center", "box_behnken", lo=0, lo_closed=True, integer=True))
    _check_runs(2 * k * (k - 1) + (center or 0), f"runs of the Box-Behnken design of {k} factors", "box_behnken",
                "use fewer factors or centre points", k)
    coded = bbdesign(len(factors), center=center)
    if randomize is None:
        randomize = seed is not None
    notes = [f"Box-Behnken, k={len(factors)}, {coded.shape[0]} runs."]
    return _build(factors, coded, "bbd", seed=seed, randomize=randomize, notes=notes)


# -- the builders of the design registry (bondcal.doe.registry.DESIGNS), all called the same way --
def build_plackett_burman(factors: Sequence[Factor], *, runs: int | None = None, seed=None, randomize: bool = False,
                          **_: object) -> Design:
    """Plackett-Burman design of ``runs`` runs (default 12)."""
    return plackett_burman(factors, n_runs=12 if runs is None else runs, seed=seed, randomize=randomize)  # 0 is no default


def build_full_factorial(factors: Sequence[Factor], *, levels=4, seed=None, randomize: bool = False,
                         **_: object) -> Design:
    """Full factorial of ``levels`` levels per factor."""
    return full_factorial(factors, levels=levels, seed=seed, randomize=randomize)


def _points(kind: str, runs: int | None) -> int:
    """``runs`` checked under its own name (``--runs``, ``screening.runs``), not the inner ``n``."""
    from bondcal.core.errors import check_number

    if runs is None:
        raise ConfigError(f"design {kind} needs --runs N (the number of points).")
    return int(check_number(runs, "runs", f"design {kind} (--runs)", lo=2, lo_closed=True, integer=True))


def build_latin_hypercube(factors: Sequence[Factor], *, runs: int | None = None, seed=None, **_: object) -> Design:
    """Latin hypercube of ``runs`` points."""
    return latin_hypercube(factors, _points("lhs", runs), seed=seed)


def build_sobol(factors: Sequence[Factor], *, runs: int | None = None, seed=None, **_: object) -> Design:
    """Scrambled Sobol sequence of ``runs`` points."""
    return sobol(factors, _points("sobol", runs), seed=seed)


def build_central_composite(factors: Sequence[Factor], *, center=None, alpha="rotatable", seed=None,
                            randomize: bool = False, **_: object) -> Design:
    """Central composite; ``alpha`` "rotatable", "orthogonal" or a number (also as text); centre points
    (4, 4) unless ``center``."""
    try:
        alpha = float(alpha)
    except (TypeError, ValueError):
        pass
    center = (4, 4) if center is None else center
    return central_composite(factors, alpha=alpha, center=center, seed=seed, randomize=randomize)


def build_box_behnken(factors: Sequence[Factor], *, center=None, seed=None, randomize: bool = False,
                      **_: object) -> Design:
    """Box-Behnken (3 or more factors)."""
    return box_behnken(factors, center=center, seed=seed, randomize=randomize)


def __getattr__(name: str):
    if name == "KINDS":  # the design kinds: the registry's names
        from .registry import DESIGNS

        return tuple(DESIGNS)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
