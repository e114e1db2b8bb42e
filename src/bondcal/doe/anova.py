"""ANOVA of a two-level screening design, laid out as Design-Expert prints it.

The model is first order in the coded factors, fitted by ordinary least squares (statsmodels);
the columns left out of the model (a Plackett-Burman design's dummies, and anything else) are
pooled as the residual. For each factor the sum of squares is the partial (type III) one,
``SS_j = t_j^2 * MS_residual``; in an orthogonal +-1 design it equals ``(sum x_j y)^2 / N`` and the
effect ``mean(+) - mean(-)`` is twice the coded coefficient.

Table columns (identifier-safe): ``sum_sq, df, mean_sq, F, p_value, significant``; rows
``Model``, each factor, ``Residual``, ``Cor Total``.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from bondcal.core.errors import ConfigError

from .designs import Design, Factor

COLUMNS = ["sum_sq", "df", "mean_sq", "F", "p_value", "significant"]


def _num(v) -> float | str:
    """A float for JSON: itself when finite, else its text (``"nan"``, ``"inf"``, ``"-inf"``)."""
    v = float(v)
    return v if math.isfinite(v) else str(v)


@dataclass
class ScreeningResult:
    """The screening ANOVA of one response.

    Attributes
    ----------
    response_name : str
    factors : list of str
        Model terms (coded factor columns), in order.
    table : DataFrame
        Index ``source`` (``Model``, factors, ``Residual``, ``Cor Total``); columns
        :data:`COLUMNS`. ``F``/``p_value`` are NaN on the residual and total rows.
    effects : Series
        ``mean(+) - mean(-)`` per factor = 2 x coded coefficient (response units).
    coefficients : Series
        Coded-unit coefficients, ``Intercept`` first (response units per coded unit).
    t_values : Series
        Coefficient t values per factor (df = residual df).
    significant_factors : list of str
        Factors with ``p_value < alpha``, in factor order.
    fit_statistics : dict
        ``std_dev, mean, cv_pct, r_squared, adj_r_squared, pred_r_squared, press, n_runs``.
    notes : list of str
        Numbered diagnostics (printed under the table).
    factor_ranges : dict
        Factor -> (LOW, HIGH) natural values coded as -1, +1, where known.
    dummy_sum_sq : dict
        Dummy column -> its sum of squares (projection of the residuals), pooled in the residual.
    """

    response_name: str
    factors: list[str]
    table: pd.DataFrame
    effects: pd.Series
    coefficients: pd.Series
    t_values: pd.Series
    significant_factors: list[str]
    alpha: float
    df_resid: int
    fit_statistics: dict
    notes: list[str] = field(default_factory=list)
    factor_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    dummy_sum_sq: dict[str, float] = field(default_factory=dict)

    # -- critical values for the Pareto chart ---------------------------------------------
    def t_critical(self, bonferroni: bool = False) -> float:
        """Two-sided t limit at ``alpha`` (Bonferroni: ``alpha / n_factors``), residual df."""
        from scipy.stats import t

        a = self.alpha / (len(self.factors) if bonferroni else 1)
        return float(t.ppf(1 - a / 2, self.df_resid))

    # -- renderings -----------------------------------------------------------------------
    @staticmethod
    def _fmt_p(p: float) -> str:
        if not np.isfinite(p):
            return ""
        return "< 0.0001" if p < 1e-4 else f"{p:.4f}"

    def _rows(self) -> list[list[str]]:
        rows = []
        for src, r in self.table.iterrows():
            rows.append([
                str(src),
                f"{r.sum_sq:.6g}",
                f"{int(r.df)}",
                f"{r.mean_sq:.6g}" if np.isfinite(r.mean_sq) else "",
                ("inf" if np.isinf(r.F) else "" if not np.isfinite(r.F)
                 else f"{r.F:.2f}" if r.F < 1e6 else f"{r.F:.4g}"),
                self._fmt_p(r.p_value),
                "significant" if r.significant else ("not significant" if not np.isnan(r.F) else ""),
            ])
        return rows

    def numbered_notes(self) -> list[str]:
        return [f"{i}. {n}" for i, n in enumerate(self.notes, 1)]

    def to_text(self) -> str:
        """Plain-text table in Design-Expert's layout, with coefficients and numbered notes."""
        head = ["Source", "Sum of Squares", "df", "Mean Square", "F Value", "p-value", ""]
        rows = self._rows()
        w = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
        line = lambda cells: "  ".join(c.ljust(w[i]) if i in (0, 6) else c.rjust(w[i])  # noqa: E731
                                       for i, c in enumerate(cells)).rstrip()
        out = [f"ANOVA for {self.response_name} (first-order model, coded factors)",
               line(head), "-" * (sum(w) + 12)]
        out += [line(r) for r in rows]
        fs = self.fit_statistics
        out += ["", f"Std. Dev. {fs['std_dev']:.4g}   Mean {fs['mean']:.4g}   C.V. % {fs['cv_pct']:.2f}   "
                f"R-Squared {fs['r_squared']:.4f}   Adj R-Squared {fs['adj_r_squared']:.4f}   "
                f"Pred R-Squared {fs['pred_r_squared']:.4f}", ""]
        out.append(f"{'Term':<12}{'Coefficient':>14}{'Effect':>14}{'t value':>10}")
        out.append(f"{'Intercept':<12}{self.coefficients['Intercept']:>14.6g}")
        for f in self.factors:
            out.append(f"{f:<12}{self.coefficients[f]:>14.6g}{self.effects[f]:>14.6g}"
                       f"{self.t_values[f]:>10.4g}")
        out += [""] + self.numbered_notes()
        return "\n".join(out)

    def to_html(self) -> str:
        """HTML table (escaped) with the notes as an ordered list, for the report."""
        head = ["Source", "Sum of Squares", "df", "Mean Square", "F Value", "p-value", ""]
        e = html.escape
        parts = [f'<table class="anova"><caption>ANOVA for {e(self.response_name)}</caption>',
                 "<thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in head) + "</tr></thead><tbody>"]
        for r in self._rows():
            parts.append("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>")
        parts.append("</tbody></table>")
        parts.append("<ol class=\"notes\">" + "".join(f"<li>{e(n)}</li>" for n in self.notes) + "</ol>")
        return "\n".join(parts)

    def frame(self) -> pd.DataFrame:
        """The table with a ``response`` column and ``source`` as a column (for CSV)."""
        t = self.table.reset_index()
        t.insert(0, "response", self.response_name)
        t["coefficient"] = t["source"].map(self.coefficients.to_dict())
        t["effect"] = t["source"].map(self.effects.to_dict())
        t["t_value"] = t["source"].map(self.t_values.to_dict())
        return t

    def to_csv(self, path) -> None:
        """Write :meth:`frame` as CSV, atomically."""
        from bondcal.atomic import atomic_write_csv

        atomic_write_csv(path, self.frame(), index=False, float_format="%.10g")

    def summary(self) -> dict:
        """What ``bondcal anova --json`` prints: the table by source, NaN as null (for people and
        scripts; not read back, and not exact: :meth:`to_dict` is the serialisation)."""
        def clean(v):
            if isinstance(v, (float, np.floating)):
                return None if not np.isfinite(v) else float(v)
            if isinstance(v, (np.integer,)):
                return int(v)
            if isinstance(v, (np.bool_,)):
                return bool(v)
            return v

        table = {src: {c: clean(r[c]) for c in COLUMNS} for src, r in self.table.iterrows()}
        return {
            "response": self.response_name,
            "factors": list(self.factors),
            "alpha": self.alpha,
            "table": table,
            "coefficients": {k: clean(v) for k, v in self.coefficients.items()},
            "effects": {k: clean(v) for k, v in self.effects.items()},
            "t_values": {k: clean(v) for k, v in self.t_values.items()},
            "significant_factors": list(self.significant_factors),
            "fit_statistics": {k: clean(v) for k, v in self.fit_statistics.items()},
            "factor_ranges": {k: [float(a), float(b)] for k, (a, b) in self.factor_ranges.items()},
            "dummy_sum_sq": {k: float(v) for k, v in self.dummy_sum_sq.items()},
            "notes": list(self.notes),
        }

    # -- the one serialisation: every field, JSON-ready and exact -----------------------------
    def to_dict(self) -> dict:
        """Every field, JSON-ready and exact (floats by repr; NaN and infinities as text).

        :meth:`from_dict` reads it back to an equal result; a study stores it (``anova.json``).
        """
        t = self.table
        return {"response_name": self.response_name, "factors": list(self.factors),
                "table": {"index": [str(i) for i in t.index], "index_name": t.index.name,
                          "columns": {c: ([bool(v) for v in t[c]] if t[c].dtype == bool else
                                          [int(v) for v in t[c]] if t[c].dtype.kind in "iu" else
                                          [_num(v) for v in t[c]])
                                      for c in t.columns}},
                "effects": {k: _num(v) for k, v in self.effects.items()},
                "coefficients": {k: _num(v) for k, v in self.coefficients.items()},
                "t_values": {k: _num(v) for k, v in self.t_values.items()},
                "significant_factors": list(self.significant_factors), "alpha": self.alpha,
                "df_resid": int(self.df_resid),
                "fit_statistics": {k: (int(v) if isinstance(v, int) else _num(v))
                                   for k, v in self.fit_statistics.items()},
                "notes": list(self.notes),
                "factor_ranges": {k: [_num(a), _num(b)] for k, (a, b) in self.factor_ranges.items()},
                "dummy_sum_sq": {k: _num(v) for k, v in self.dummy_sum_sq.items()}}

    @classmethod
    def from_dict(cls, d: dict) -> "ScreeningResult":
        """The result written by :meth:`to_dict`.

        Raises
        ------
        KeyError, TypeError, ValueError, AttributeError
            ``d`` is not such a document.
        """
        def series(m: dict) -> pd.Series:
            return pd.Series({k: float(v) for k, v in m.items()}, dtype=float)

        t = d["table"]
        cols = {c: (pd.Series(v, dtype=bool) if v and isinstance(v[0], bool) else
                    pd.Series(v, dtype="int64") if v and isinstance(v[0], int) else pd.Series([float(x) for x in v]))
                for c, v in t["columns"].items()}
        table = pd.DataFrame({c: s.to_numpy() for c, s in cols.items()},
                             index=pd.Index(t["index"], name=t["index_name"]))
        return cls(
            response_name=d["response_name"], factors=list(d["factors"]), table=table, effects=series(d["effects"]),
            coefficients=series(d["coefficients"]), t_values=series(d["t_values"]),
            significant_factors=list(d["significant_factors"]), alpha=float(d["alpha"]), df_resid=int(d["df_resid"]),
            fit_statistics={k: (v if isinstance(v, int) else float(v)) for k, v in d["fit_statistics"].items()},
            notes=list(d["notes"]), factor_ranges={k: (float(a), float(b)) for k, (a, b) in d["factor_ranges"].items()},
            dummy_sum_sq={k: float(v) for k, v in d["dummy_sum_sq"].items()})

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON text."""
        return json.dumps(self.to_dict(), indent=2)


# ----------------------------------------------------------------------------------------------
def code_factors(df: pd.DataFrame, factors: Sequence[str | Factor], where: str = "the table"
                 ) -> tuple[pd.DataFrame, list[Factor]]:
    """Code natural factor columns to +-1 from LOW/HIGH (given Factors) or each column's min/max.

    Raises
    ------
    ConfigError
        A missing or constant factor column.
    """
    coded = pd.DataFrame(index=df.index)
    out: list[Factor] = []
    for f in factors:
        name = f.name if isinstance(f, Factor) else str(f)
        if name not in df.columns:
            from bondcal.core.errors import suggest

            raise ConfigError(f"Factor column '{name}' is missing from {where}.{suggest(name, map(str, df.columns))}")
        col = df[name].astype(float)
        if isinstance(f, Factor):
            fac = f
        else:
            lo, hi = float(col.min()), float(col.max())
            if not hi > lo:
                raise ConfigError(
                    f"Factor '{name}' is constant in {where} (every run at {lo:g}): "
                    "it has no effect to estimate."
                )
            fac = Factor(name, lo, hi)
        coded[name] = fac.to_coded(col.to_numpy())
        out.append(fac)
    return coded, out


def screening_anova(
    design_or_coded_df: Design | pd.DataFrame,
    response,
    *,
    factors: Sequence[str | Factor] | None = None,
    dummies: Sequence[str] | None = None,
    alpha: float = 0.05,
    response_name: str | None = None,
    where: str = "the design",
) -> ScreeningResult:
    """First-order ANOVA of a screening design (Design-Expert's table, paper Table 3).

    Parameters
    ----------
    design_or_coded_df : Design or DataFrame
        A :class:`Design` (its coded frame is used) or a DataFrame. Factor columns named by a
        string are taken as coded when symmetric about zero (min = -max) and are otherwise coded
        from their min/max (noted); :class:`Factor` objects code with their LOW/HIGH.
    response : str or array_like
        A column of the DataFrame, or the response values in row order (length = runs).
    factors : sequence of str or Factor, optional
        The model terms; default the design's factors.
    dummies : sequence of str, optional
        Dummy columns (default: the design's). Not in the model; their sums of squares are
        reported in the notes and pooled into the residual.
    alpha : float
        Significance level of the ``significant`` mark (Design-Expert: 0.05).
    response_name : str, optional
        Name shown in the table; default the column name or ``"response"``.

    Returns
    -------
    ScreeningResult

    Raises
    ------
    ConfigError
        Missing or constant factor, non-finite responses, or too few runs (residual df < 1).
    """
    from bondcal.core.errors import check_number

    alpha = check_number(alpha, "alpha", "screening_anova", lo=0, hi=1)
    frame, X, names, ranges, pre_notes, dummies = _model_columns(design_or_coded_df, factors, dummies, where)
    y, response_name = _response_values(frame, response, response_name, where)
    f = _Fit(X, y, names, response_name, where)
    k, n = len(names), len(y)
    rows = [("Model", f.ss_model, k, f.ss_model / k, f.f_model, f.p_model)]
    for j, nm in enumerate(names):
        rows.append((nm, f.ss_f[j], 1, f.ss_f[j], f.f_terms[j], f.pvals[j]))
    rows.append(("Residual", f.ss_res, f.df_resid, f.mse, np.nan, np.nan))
    rows.append(("Cor Total", f.ss_tot, n - 1, np.nan, np.nan, np.nan))
    table = pd.DataFrame(rows, columns=["source", *COLUMNS[:-1]]).set_index("source")
    table["df"] = table["df"].astype(int)
    table["significant"] = table["p_value"] < alpha
    table.loc[["Residual", "Cor Total"], "significant"] = False

    coefs = pd.Series(np.asarray(f.fit.params), index=["Intercept", *names])
    tser = pd.Series(f.tvals, index=names)
    sig = [nm for nm in names if bool(table.loc[nm, "significant"])]
    stats = f.statistics()
    notes, dummy_ss = _notes(f, table, stats, X, frame, names, sig, list(dummies or []), alpha, pre_notes, where)
    return ScreeningResult(
        response_name=response_name,
        factors=names,
        table=table,
        effects=2.0 * coefs[names],
        coefficients=coefs,
        t_values=tser,
        significant_factors=sig,
        alpha=float(alpha),
        df_resid=f.df_resid,
        fit_statistics=stats,
        notes=notes,
        factor_ranges=ranges,
        dummy_sum_sq=dummy_ss,
    )


def _model_columns(design_or_coded_df, factors, dummies, where: str):
    """The frame, the coded factor columns and their names, the ranges they were coded from,
    notes on the coding, and the dummy columns."""
    if isinstance(design_or_coded_df, Design):
        d = design_or_coded_df
        frame = d.coded
        if factors is None:
            factors = d.factor_names
        if dummies is None:
            dummies = d.dummies
        ranges = {f.name: (f.low, f.high) for f in d.factors}
    else:
        frame = design_or_coded_df
        ranges = {}
        if factors is None:
            raise ConfigError("screening_anova needs factors= when given a DataFrame.")
    factors = list(factors)
    pre_notes: list[str] = []
    if not factors:
        raise ConfigError("screening_anova needs at least one factor.")
    if isinstance(design_or_coded_df, Design) and not any(isinstance(f, Factor) for f in factors):
        names = [str(f) for f in factors]
        code_factors(frame, names, where)  # checks presence and constancy
        X = frame[names].astype(float)  # the design's own coding
    elif any(isinstance(f, Factor) for f in factors):
        X, facs = code_factors(frame, factors, where)
        ranges.update({f.name: (f.low, f.high) for f in facs})
        names = [f.name for f in facs]
    else:
        names = [str(f) for f in factors]
        X, facs = code_factors(frame, names, where)  # min/max coding; checks presence, constancy
        raw = frame[names].astype(float)
        # a column symmetric about 0 is taken as coded; any other is coded from its min/max
        uncoded = [nm for nm in names
                   if not np.isclose(raw[nm].min(), -raw[nm].max(), rtol=1e-9, atol=1e-12)]
        if uncoded:  # natural columns: keep the min/max coding, and say so
            ranges.update({f.name: (f.low, f.high) for f in facs if f.name in uncoded})
            pre_notes.append(f"Columns {', '.join(uncoded)} are not in coded units: coded from "
                             "their min/max (pass Factor objects to give LOW/HIGH).")
            X = pd.DataFrame({nm: (X[nm] if nm in uncoded else raw[nm]) for nm in names})
        else:
            X = raw
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"screening_anova: factor '{dup[0]}' is given more than once.")
    nonfinite = np.argwhere(~np.isfinite(X.to_numpy(dtype=float)))
    if nonfinite.size:
        i, j = nonfinite[0]
        raise ConfigError(f"Factor '{names[j]}' is missing or not finite in run {i + 1} of {where}.")
    return frame, X, names, ranges, pre_notes, dummies


def _response_values(frame, response, response_name, where: str) -> tuple[np.ndarray, str]:
    """The response of every run (finite), and its name."""
    if isinstance(response, str):
        if response not in frame.columns:
            raise ConfigError(f"Response column '{response}' is missing from {where}.")
        y = frame[response].to_numpy(dtype=float)
        response_name = response_name or response
    else:
        y = np.asarray(response, dtype=float).ravel()
        response_name = response_name or getattr(response, "name", None) or "response"
    if y.size != len(frame):
        raise ConfigError(f"{response_name}: {y.size} response values for {len(frame)} runs in {where}.")
    bad = np.flatnonzero(~np.isfinite(y))
    if bad.size:
        raise ConfigError(f"{response_name} is missing or not finite in run {bad[0] + 1} of {where}.")
    big = np.flatnonzero(np.abs(y) > MAX_RESPONSE)
    if big.size:  # its square overflows the sums of squares: a wrong F and "fits exactly", not a test
        raise ConfigError(f"{response_name} = {y[big[0]]:.4g} in run {big[0] + 1} of {where} is larger than "
                          f"{MAX_RESPONSE:.0e} in size, whose squares the ANOVA cannot add; is the value (its "
                          f"unit) right?")
    if np.ptp(y) <= 1e-12 * np.abs(y).max():  # else round-off reads as an effect (SS -1e-31, F -0.96)
        raise ConfigError(f"{response_name} is the same in every run of {where} ({y[0]:.6g}): no factor moves "
                          f"it, so there is no effect to test.")
    return y, response_name


#: Largest response magnitude the ANOVA takes: the sums of squares of up to 1e5 runs stay finite.
MAX_RESPONSE = 1e150


class _Fit:
    """The least-squares fit of the first-order model, with Design-Expert's partial sums of squares
    and F tests (an exact fit reports F infinite where a term explains something)."""

    def __init__(self, X: pd.DataFrame, y: np.ndarray, names: list[str], response_name: str, where: str) -> None:
        from statsmodels.regression.linear_model import OLS  # lighter than statsmodels.api

        n, k = len(y), len(names)
        if n - k - 1 < 1:
            raise ConfigError(
                f"Too few runs for the model in {where}: {n} runs, {k} factors + intercept leave "
                f"{n - k - 1} residual df (need >= 1)."
            )
        self.Xc = Xc = np.column_stack([np.ones(n), X.to_numpy(dtype=float)])
        if np.linalg.matrix_rank(Xc) < k + 1:
            raise ConfigError(f"The factor columns of {where} are linearly dependent (aliased); "
                              "the effects cannot be separated.")
        self.y = y
        self.fit = fit = OLS(y, Xc).fit()
        self.df_resid = int(round(fit.df_resid))
        self.mse = float(fit.mse_resid)
        self.tvals = np.asarray(fit.tvalues)[1:]
        self.pvals = np.asarray(fit.pvalues)[1:]
        params = np.asarray(fit.params)
        # partial (type III) SS of a 1-df term: b_j^2 / [(X'X)^-1]_jj  (= t_j^2 * MS_residual)
        self.ss_f = params[1:] ** 2 / np.diag(np.asarray(fit.normalized_cov_params))[1:]
        self.ss_model, self.ss_res, self.ss_tot = float(fit.ess), float(fit.ssr), float(fit.centered_tss)
        tiny = 1e-20 * self.ss_tot  # rounding noise of an exact fit
        if self.ss_res > tiny:
            self.f_model, self.p_model = float(fit.fvalue), float(fit.f_pvalue)
            self.f_terms = self.ss_f / self.mse
        else:  # an exact fit: F is infinite where a term explains something, undefined elsewhere
            self.ss_res, self.mse = 0.0, 0.0
            ss_f = self.ss_f = np.where(self.ss_f > tiny, self.ss_f, 0.0)
            self.f_model, self.p_model = np.inf, 0.0
            self.f_terms = np.where(ss_f > 0, np.inf, np.nan)
            self.tvals = np.where(ss_f > 0, np.copysign(np.inf, params[1:]), np.nan)  # no 0 * inf
            self.pvals = np.where(ss_f > 0, 0.0, np.nan)

    def statistics(self) -> dict[str, float]:
        """Design-Expert's fit statistics; PRESS from the hat matrix (leave-one-out residuals)."""
        fit, mse, ss_tot, y = self.fit, self.mse, self.ss_tot, self.y
        q, _ = np.linalg.qr(self.Xc)
        h = np.sum(q**2, axis=1)  # leverages: diagonal of the hat matrix
        with np.errstate(divide="ignore", invalid="ignore"):
            press = float(np.sum((fit.resid / (1.0 - h)) ** 2))
            pred_r2 = 1.0 - press / ss_tot if ss_tot > 0 else np.nan
        mean = float(np.mean(y))
        return {
            "std_dev": float(np.sqrt(mse)),
            "mean": mean,
            "cv_pct": float(100 * np.sqrt(mse) / abs(mean)) if mean else np.nan,
            "r_squared": float(fit.rsquared),
            "adj_r_squared": float(fit.rsquared_adj),
            "pred_r_squared": float(pred_r2),
            "press": press,
            "n_runs": len(y),
        }


def _dummy_columns(frame, dummies, names, G, where: str) -> np.ndarray:
    """The dummy columns coded to +-1, each checked: present, not a model term, at two levels
    in every run, and orthogonal to the mean and to every model column (as a Plackett-Burman
    design's unused columns are). Only then is ``(d . r)^2 / d . d`` a part of the residual SS."""
    dup = sorted({d for d in dummies if list(dummies).count(d) > 1})
    if dup:
        raise ConfigError(f"Dummy column '{dup[0]}' is given more than once.")
    for dm in dummies:
        if dm in names:
            raise ConfigError(f"'{dm}' is given both as a factor and as a dummy column.")
        if dm not in frame.columns:
            raise ConfigError(f"Dummy column '{dm}' is missing from {where}.")
    cols = []
    for dm in dummies:
        v = pd.to_numeric(frame[dm], errors="coerce").to_numpy(dtype=float)
        lv = np.unique(v[np.isfinite(v)])
        if not np.isfinite(v).all() or lv.size != 2:
            raise ConfigError(
                f"Dummy column '{dm}' of {where} is not at two levels in every run "
                f"({lv.size} distinct finite values{', some missing' if not np.isfinite(v).all() else ''}); "
                "a dummy is an unused two-level column of the screening design (-1/+1).")
        d = np.where(v == lv[1], 1.0, -1.0)
        Gc = np.column_stack([np.ones(len(d)), G])
        corr = np.abs(Gc.T @ d) / np.sqrt(np.sum(Gc**2, axis=0) * len(d))
        if np.max(corr) > 1e-6:
            j = 0 if corr[0] > 1e-6 else int(np.argmax(corr))  # the mean first: the plainer cause
            other = "the mean (unequal counts of its two levels)" if j == 0 else f"factor '{names[j - 1]}'"
            raise ConfigError(
                f"Dummy column '{dm}' of {where} is not orthogonal to {other} (|r| = {corr[j]:.3g}): "
                "its sum of squares would not be a part of the residual; a dummy is an unused "
                "column of the two-level design.")
        cols.append(d)
    return np.column_stack(cols)


def _notes(f: _Fit, table, stats, X, frame, names, sig, dummies, alpha, pre_notes, where: str):
    """What the table says, in words (Design-Expert's remarks), and the dummy columns' sums of squares."""
    k, df_resid, ss_res, ss_tot = len(names), f.df_resid, f.ss_res, f.ss_tot
    pred_r2 = stats["pred_r_squared"]
    notes: list[str] = list(pre_notes)
    if f.mse == 0.0:
        notes.append("The model fits the responses exactly (residual 0): F values are infinite "
                     "and p is 0 for every term that has an effect; the test says nothing.")
    mp = float(table.loc["Model", "p_value"])
    if np.isfinite(mp):
        notes.append(
            f"Model F = {table.loc['Model', 'F']:.4g} on ({k}, {df_resid}) df, p "
            f"{'< 0.0001' if mp < 1e-4 else f'= {mp:.4f}'}: "
            + ("the model is significant" if mp < alpha else "the model is not significant")
            + f" at alpha = {alpha:g}."
        )
    notes.append("Significant terms (p < alpha): " + (", ".join(sig) if sig else "none") + ".")
    G = X.to_numpy(dtype=float)
    Gc = G - G.mean(axis=0)
    off = Gc.T @ Gc
    if k > 1 and np.max(np.abs(off - np.diag(np.diag(off)))) > 1e-8 * np.max(np.abs(np.diag(off))):
        notes.append("The factor columns are not orthogonal: factor sums of squares are partial "
                     "(type III) and do not add up to the model sum of squares.")
    levels = {nm: np.unique(np.round(G[:, j], 9)) for j, nm in enumerate(names)}
    not2 = [nm for nm, v in levels.items() if not (v.size == 2 and np.allclose(np.abs(v), 1))]
    if not not2:
        notes.append("Effect = mean(+1) - mean(-1) = 2 x coded coefficient.")
    else:
        notes.append(f"Not at two levels +-1: {', '.join(not2)}; 'effect' is 2 x coefficient, "
                     "the change over LOW..HIGH under the first-order model.")
    dummy_ss: dict[str, float] = {}
    if dummies:
        D = _dummy_columns(frame, dummies, names, G, where)
        r = np.asarray(f.fit.resid)
        ssd = (D.T @ r) ** 2 / np.sum(D**2, axis=0)
        lof = ss_res - ssd.sum()
        dummy_ss = {dm: float(v) for dm, v in zip(dummies, ssd)}
        notes.append(
            f"Residual ({df_resid} df) pools the dummy columns {', '.join(dummies)}: SS "
            + ", ".join(f"{v:.4g}" for v in ssd)
            + (f"; {lof:.4g} left beyond them." if abs(lof) > 1e-9 * max(ss_tot, 1e-300) else ".")
        )
    else:
        notes.append(f"Residual ({df_resid} df) pools every column outside the model.")
    if pred_r2 is not None and np.isfinite(pred_r2) and pred_r2 < 0:
        notes.append("Negative Pred R-Squared: the overall mean predicts better than this model.")
    elif np.isfinite(pred_r2) and stats["adj_r_squared"] - pred_r2 > 0.2:
        notes.append("Pred R-Squared is more than 0.2 below Adj R-Squared: check for outliers "
                     "or a missing term.")
    if df_resid < 3:
        notes.append(f"Only {df_resid} residual df: F tests have little power.")
    return notes, dummy_ss
