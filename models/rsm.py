"""Response surfaces: least-squares fit of polynomial terms, ANOVA, elimination, prediction, JSON artifacts.

Method (Myers & Montgomery, *Response Surface Methodology*, 2nd ed., Wiley 2002, ch. 2–3; Montgomery,
*Design and Analysis of Experiments*, ch. 10), as the source paper uses it (PAPER.md §5, Eqs. 19–23):

- the model y = β0 + Σ β_t·t(x) + ε over the requested terms t, evaluated on **coded** factors
  (−1/+1 at each factor's low/high level), fitted by least squares through a QR factorisation of the
  model matrix X (never forming (XᵀX)⁻¹ from XᵀX, which squares the condition number);
- a request the runs cannot support (X rank-deficient) is refused, naming each confounded term and the
  combination of estimable terms it equals (``AliasError``);
- ANOVA with partial (type III) sums of squares in coded units: for term j, SS_j = b_j² / [(XᵀX)⁻¹]_jj,
  the increase in residual SS when only that term is dropped. In coded units this is what Tables 6–7 of
  the paper print; in natural units the SS of main effects that also appear in interactions change
  (they then measure the effect at x = 0 of the natural scale, e.g. at 0 rpm) — tests/models checks both;
- model F = (SS_model/df_model)/MSE, R², adjusted R², PRESS = Σ (e_i/(1−h_ii))² and predicted
  R² = 1 − PRESS/SS_total; lack of fit against pure error when the runs contain replicates;
- coefficients in coded units and, by exact polynomial expansion of x_c = (x − centre)/half_range, in
  natural units (the paper's Eqs. 22–23).
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import platform
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from models.doe import Factor, alias_structure
from models.terms import INTERCEPT, Term, model_matrix, parse_terms, sort_terms
from simulator.errors import InputError

SCHEMA = "bearing-monitor.rsm/1"
DATA_DIR = Path(__file__).with_name("data")
PACKAGED_TABLES = {"table4": DATA_DIR / "table4.csv"}
# A leave-one-out prediction needs 1 − h_ii > 0; with h_ii this close to 1 the run is fitted exactly
# by coefficients no other run informs, and e_i/(1 − h_ii) is 0/0 (round-off only).
LEVERAGE_ONE = 1.0 - 1e-9


class AliasError(InputError):
    """The requested terms cannot all be estimated from these runs; the message names the aliases."""


# ------------------------------------------------------------------------------------------ data

def read_table(path) -> dict[str, np.ndarray]:
    """Read a CSV with a header row into columns: float arrays where every cell parses, else str arrays."""
    p = Path(path)
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    except OSError as exc:
        raise InputError(f"cannot read table {p}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"{p} is not a UTF-8 text CSV") from None
    if len(rows) < 2:
        raise InputError(f"{p}: need a header row and at least one data row")
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        raise InputError(f"{p}: duplicated column names in header {header}")
    cols: dict[str, list[str]] = {h: [] for h in header}
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(header):
            raise InputError(f"{p}, line {i}: {len(r)} cells, header has {len(header)}")
        for h, c in zip(header, r):
            cols[h].append(c.strip())
    out = {}
    for h, cells in cols.items():
        try:
            out[h] = np.array([float(c) for c in cells])
        except ValueError:
            out[h] = np.array(cells)
    return out


def resolve_table(path_or_name: str) -> tuple[dict[str, np.ndarray], Path]:
    """A CSV path, or the name of a packaged table (``table4``: PAPER.md Table 4)."""
    p = Path(path_or_name)
    if not p.exists() and path_or_name in PACKAGED_TABLES:
        p = PACKAGED_TABLES[path_or_name]
    if not p.exists():
        raise InputError(f"no such table: {path_or_name} (packaged tables: {', '.join(PACKAGED_TABLES)})")
    return read_table(p), p


def _numeric_column(data: Mapping, name: str, n: int | None) -> np.ndarray:
    if name not in data:
        raise InputError(f"no column {name!r} in the data (columns: {', '.join(map(str, data))})")
    try:
        v = np.asarray(data[name], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"column {name!r} is not numeric") from None
    if v.ndim != 1:
        raise InputError(f"column {name!r} must be 1-D, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        bad = np.flatnonzero(~np.isfinite(v)) + 1
        raise InputError(f"column {name!r} has missing or non-finite values at rows {bad.tolist()}")
    if n is not None and len(v) != n:
        raise InputError(f"column {name!r} has {len(v)} values, expected {n}")
    return v


# ------------------------------------------------------------------------------------------ maths

def _ols(X: np.ndarray, y: np.ndarray) -> dict:
    """Least squares through QR. X (n, p) of full column rank, y (n,).

    Returns b (p,), fitted, residuals, sse, xtx_inv = R⁻¹R⁻ᵀ (p, p) and leverages h = diag(X(XᵀX)⁻¹Xᵀ)
    = row sums of Q² (n,).
    """
    q, r = np.linalg.qr(X, mode="reduced")
    b = np.linalg.solve(r, q.T @ y)
    rinv = np.linalg.solve(r, np.eye(r.shape[0]))
    fitted = X @ b
    resid = y - fitted
    return {"b": b, "fitted": fitted, "resid": resid, "sse": float(resid @ resid),
            "xtx_inv": rinv @ rinv.T, "leverage": np.sum(q * q, axis=1)}


def _f_test(ms: float, mse: float, df1: int, df2: int) -> tuple[float | None, float | None]:
    from scipy import stats

    if df2 <= 0 or df1 <= 0 or not mse > 0:
        return None, None
    f = ms / mse
    return f, float(stats.f.sf(f, df1, df2))


def natural_expansion(coef_coded: Mapping[Term, float], factors: Mapping[str, Factor],
                      factor_order: Sequence[str]) -> dict[Term, float]:
    """Coded-unit polynomial → the same polynomial in natural units, exactly.

    Each coded factor is x_c = (x − c)/h, so a term Π x_c,f^e_f expands binomially into
    Π_f Σ_k C(e_f, k) x_f^k (−c_f)^(e_f − k) / h_f^(e_f). Terms of the result not in the coded model
    appear only when the model is not hierarchical.
    """
    out: dict[tuple, float] = {}
    for term, b in coef_coded.items():
        partial = {(): float(b)}
        for f, e in term.powers:
            c, h = factors[f].centre, factors[f].half_range
            nxt: dict[tuple, float] = {}
            for key, val in partial.items():
                for k in range(e + 1):
                    coef = math.comb(e, k) * (-c) ** (e - k) / h ** e
                    if coef == 0.0:
                        continue
                    nk = key + ((f, k),) if k else key
                    nxt[nk] = nxt.get(nk, 0.0) + val * coef
            partial = nxt
        for key, val in partial.items():
            out[key] = out.get(key, 0.0) + val
    rank = {f: i for i, f in enumerate(factor_order)}
    terms = {Term(tuple(sorted(key, key=lambda fe: rank[fe[0]]))): v for key, v in out.items()}
    return terms


# ------------------------------------------------------------------------------------------ result

@dataclass
class FittedSurface:
    """A fitted response surface: coefficients, ANOVA, fit statistics, the data it came from.

    Build it with ``fit_surface``, or ``FittedSurface.from_dict`` / ``load_surface`` from JSON.
    Coefficient dicts are keyed by term name (``Intercept``, ``A``, ``A*D``, ``A^2``). ANOVA rows are dicts
    with ``SS``, ``df``, ``MS``, ``F``, ``p`` (F and p are None when there is no residual degree of freedom).
    """

    response: str
    factors: tuple[Factor, ...]           # every design factor known (model factors first)
    terms: tuple[Term, ...]               # model terms, intercept excluded
    coef_coded: dict[str, float]
    coef_natural: dict[str, float]
    std_err_coded: dict[str, float | None]
    vif: dict[str, float]
    anova: dict[str, dict]
    r2: float | None
    adj_r2: float | None
    pred_r2: float | None
    press: float | None
    n_runs: int
    df_residual: int
    mse: float
    xtx_inv: np.ndarray                   # (p, p), coded units, intercept first
    data: dict[str, list[float]]          # natural factor columns and the response, as fitted
    warnings: list[str] = field(default_factory=list)
    eliminated: list[dict] = field(default_factory=list)
    requested_terms: tuple[str, ...] = ()
    hierarchical: bool = True
    backward_alpha: float | None = None
    anova_units: str = "coded"
    transform: str = "none"               # "log10": the model is of log10(response)
    model_card: dict = field(default_factory=dict)

    # -- derived
    @property
    def factor_map(self) -> dict[str, Factor]:
        return {f.name: f for f in self.factors}

    @property
    def model_factors(self) -> list[str]:
        used = {f for t in self.terms for f in t.factors}
        return [f.name for f in self.factors if f.name in used]

    @property
    def factor_ranges(self) -> dict[str, tuple[float, float]]:
        """Natural range of each model factor over the fitted runs: where the surface is an interpolation."""
        return {n: (min(self.data[n]), max(self.data[n])) for n in self.model_factors}

    @property
    def model_response(self) -> str:
        """What the polynomial models: the response name, or log10(name)."""
        return f"log10({self.response})" if self.transform == "log10" else self.response

    @property
    def mean_response(self) -> float:
        """Mean of the modelled quantity (log10 of the response if transformed)."""
        y = np.asarray(self.data[self.response], dtype=float)
        return float(np.mean(np.log10(y) if self.transform == "log10" else y))

    @property
    def std_dev(self) -> float | None:
        return math.sqrt(self.mse) if self.df_residual > 0 else None

    # -- prediction
    def _coded(self, points: Mapping[str, object]) -> tuple[dict[str, np.ndarray], int]:
        missing = [n for n in self.model_factors if n not in points]
        if missing:
            raise InputError(f"give a value for every model factor: missing {', '.join(missing)}")
        coded, n = {}, None
        for name in self.model_factors:
            v = np.atleast_1d(np.asarray(points[name], dtype=float))
            if not np.all(np.isfinite(v)):
                raise InputError(f"factor {name}: non-finite value")
            if n is not None and len(v) != n and len(v) != 1 and n != 1:
                raise InputError("factor value arrays must have equal lengths")
            n = max(n or 1, len(v))
            coded[name] = self.factor_map[name].to_coded(v)
        return {k: np.broadcast_to(v, (n,)) for k, v in coded.items()}, n

    def design_matrix(self, points: Mapping[str, object]) -> np.ndarray:
        """The model matrix at natural factor values: coded units, intercept column first, shape (n, p)."""
        coded, _ = self._coded(points)
        return model_matrix(self.terms, coded)

    @property
    def coefficients(self) -> np.ndarray:
        """Coded coefficients in the design matrix's column order (intercept first), shape (p,)."""
        return np.array([self.coef_coded[t.name] for t in (INTERCEPT, *self.terms)])

    @property
    def design_key(self) -> tuple:
        """What fixes `design_matrix`: the terms and the factors' coding. Surfaces with equal keys share
        one design matrix (e.g. several responses fitted on one DOE)."""
        return (tuple(t.name for t in self.terms), tuple((f.name, f.low, f.high) for f in self.factors))

    def predict_model_scale(self, points: Mapping[str, object]) -> np.ndarray:
        """The polynomial itself at natural factor values: the response, or log10 of it if transformed."""
        return self.design_matrix(points) @ self.coefficients

    def predict(self, points: Mapping[str, object]) -> np.ndarray:
        """Predicted response at natural factor values; ``points``: name → scalar or (n,) array. Shape (n,).

        For a log10-transformed model this is 10^(polynomial): the median, not the mean, of the response.
        """
        return self.inverse_transform(self.predict_model_scale(points))

    def inverse_transform(self, v):
        return np.power(10.0, v) if self.transform == "log10" else v

    def predict_interval(self, points: Mapping[str, object], level: float = 0.95) -> dict:
        """Prediction with its standard error, confidence interval of the mean and prediction interval.

        se_mean = √(MSE·x₀ᵀ(XᵀX)⁻¹x₀) (Myers & Montgomery 2002, §2.7); intervals use Student's t on the
        residual df. Entries are None when the model has no residual degree of freedom. With a log10
        transform, ``se_mean`` is in log10 units and the intervals are transformed back (exact for a
        monotone transform).
        """
        from scipy import stats

        if not 0 < level < 1:
            raise InputError(f"confidence level must be in (0, 1), got {level}")
        coded, _ = self._coded(points)
        X = model_matrix(self.terms, coded)
        b = np.array([self.coef_coded[t.name] for t in (INTERCEPT, *self.terms)])
        mean = X @ b
        inv = self.inverse_transform
        out = {"prediction": inv(mean), "se_mean": None, "ci": None, "pi": None, "level": level}
        if self.df_residual > 0:
            var_mean = self.mse * np.einsum("ij,jk,ik->i", X, self.xtx_inv, X)
            t = stats.t.ppf(0.5 + level / 2, self.df_residual)
            se = np.sqrt(var_mean)
            sp = np.sqrt(self.mse + var_mean)
            out.update(se_mean=se, ci=(inv(mean - t * se), inv(mean + t * se)),
                       pi=(inv(mean - t * sp), inv(mean + t * sp)))
        return out

    def outside_range(self, points: Mapping[str, object]) -> list[str]:
        """Messages for factor values outside the fitted runs' range (extrapolation), [] if none."""
        msgs = []
        for name, (lo, hi) in self.factor_ranges.items():
            if name not in points:
                continue
            v = np.atleast_1d(np.asarray(points[name], dtype=float))
            span = hi - lo
            out = v[(v < lo - 1e-9 * span) | (v > hi + 1e-9 * span)]
            if out.size:
                msgs.append(f"{name} = {', '.join(f'{x:g}' for x in out)} is outside the fitted range "
                            f"{lo:g} … {hi:g}: extrapolation, the surface is not supported by data there")
        return msgs

    @property
    def fitted_values(self) -> np.ndarray:
        return self.predict({n: self.data[n] for n in self.model_factors})

    # -- serialisation
    def to_dict(self) -> dict:
        def clean(v):
            return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v

        return {
            "schema": SCHEMA,
            "response": self.response,
            "factors": [f.to_dict() for f in self.factors],
            "model_factors": self.model_factors,
            "terms": [t.name for t in self.terms],
            "requested_terms": list(self.requested_terms),
            "hierarchical": self.hierarchical,
            "backward_alpha": self.backward_alpha,
            "eliminated": self.eliminated,
            "coefficients": self.coef_natural,
            "coefficients_coded": self.coef_coded,
            "std_errors_coded": self.std_err_coded,
            "vif": self.vif,
            "anova": {k: {kk: clean(vv) for kk, vv in row.items()} for k, row in self.anova.items()},
            "anova_type": f"partial (type III) sums of squares, {self.anova_units} units",
            "anova_units": self.anova_units,
            "transform": self.transform,
            "r2": clean(self.r2), "adj_r2": clean(self.adj_r2), "pred_r2": clean(self.pred_r2),
            "press": clean(self.press),
            "std_dev": clean(self.std_dev), "mean": self.mean_response,
            "n_runs": self.n_runs, "df_residual": self.df_residual, "mse": self.mse,
            "xtx_inv_coded": self.xtx_inv.tolist(),
            "factor_ranges": {k: list(v) for k, v in self.factor_ranges.items()},
            "data": self.data,
            "warnings": list(self.warnings),
            "model_card": self.model_card,
        }

    def to_json(self, indent: int | None = 1) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, d: Mapping) -> "FittedSurface":
        """Rebuild from ``to_dict`` output (a loaded JSON artifact); validates the schema, runs no code."""
        if not isinstance(d, Mapping) or d.get("schema") != SCHEMA:
            raise InputError(f"not a response-surface model (expected schema {SCHEMA!r}, "
                             f"got {d.get('schema') if isinstance(d, Mapping) else type(d).__name__!r})")
        try:
            factors = tuple(Factor.from_dict(f) for f in d["factors"])
            names = [f.name for f in factors]
            terms, _ = parse_terms(d["terms"], names)
            coded = {k: float(v) for k, v in d["coefficients_coded"].items()}
            need = ["Intercept"] + [t.name for t in terms]
            if sorted(coded) != sorted(need):
                raise InputError(f"coefficients_coded keys {sorted(coded)} do not match terms {need}")
            xtx = np.array(d["xtx_inv_coded"], dtype=float)
            if xtx.shape != (len(need), len(need)):
                raise InputError(f"xtx_inv_coded has shape {xtx.shape}, expected {(len(need),) * 2}")
            return cls(
                response=str(d["response"]), factors=factors, terms=tuple(terms),
                coef_coded={n: coded[n] for n in need},
                coef_natural={k: float(v) for k, v in d["coefficients"].items()},
                std_err_coded=dict(d.get("std_errors_coded", {})), vif=dict(d.get("vif", {})),
                anova={k: dict(v) for k, v in d["anova"].items()},
                r2=d.get("r2"), adj_r2=d.get("adj_r2"), pred_r2=d.get("pred_r2"), press=d.get("press"),
                n_runs=int(d["n_runs"]), df_residual=int(d["df_residual"]), mse=float(d["mse"]),
                xtx_inv=xtx, data={k: [float(x) for x in v] for k, v in d["data"].items()},
                warnings=list(d.get("warnings", [])), eliminated=list(d.get("eliminated", [])),
                requested_terms=tuple(d.get("requested_terms", ())), hierarchical=bool(d.get("hierarchical", True)),
                backward_alpha=d.get("backward_alpha"), anova_units=str(d.get("anova_units", "coded")),
                transform=_check_transform(str(d.get("transform", "none"))),
                model_card=dict(d.get("model_card", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"malformed response-surface model: {type(exc).__name__}: {exc}") from None

    def save(self, path) -> None:
        Path(path).write_text(self.to_json() + "\n", encoding="utf-8")

    # -- text
    def anova_rows(self) -> list[tuple[str, dict]]:
        order = ["Model"] + [t.name for t in self.terms] + ["Residual", "Lack of fit", "Pure error", "Cor total"]
        return [(k, self.anova[k]) for k in order if k in self.anova]

    def report(self) -> str:
        """The fit as a statistics package prints it: ANOVA, fit statistics, coefficients, equations, warnings."""
        return format_report(self)


def _check_transform(transform: str) -> str:
    if transform not in ("none", "log10"):
        raise InputError(f"transform must be 'none' or 'log10', got {transform!r}")
    return transform


def load_surface(path) -> FittedSurface:
    """Load a fitted surface from its JSON artifact (plain JSON: no code is executed)."""
    p = Path(path)
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read model {p}: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{p} is not JSON: {exc}") from None
    return FittedSurface.from_dict(d)


# ------------------------------------------------------------------------------------------ fit

def _check_estimable(coded: Mapping[str, np.ndarray], terms: Sequence[Term], order: Sequence[str], n: int) -> None:
    aliases = alias_structure(coded, terms, order)
    if aliases.full_rank:
        if n < len(terms) + 1:  # cannot happen with full rank, kept as a guard for the message
            raise AliasError(f"{len(terms) + 1} coefficients need at least as many runs; have {n}")
        return
    eqs = "; ".join(aliases.equation(t) for t in aliases.not_estimable)
    raise AliasError(
        f"these runs cannot estimate {', '.join(aliases.not_estimable)} together with the other terms "
        f"(confounded, coded units: {eqs}); drop them or use a design that separates them")


def _one_fit(coded, y, terms, order, design_factors, natural=None):
    n = len(y)
    _check_estimable(coded, terms, order, n)
    X = model_matrix(terms, coded)
    names = ["Intercept"] + [t.name for t in terms]
    res = _ols(X, y)
    p = X.shape[1]
    dfe = n - p
    sse = res["sse"]
    sst = float(np.sum((y - y.mean()) ** 2))
    mse = sse / dfe if dfe > 0 else float("nan")
    b = res["b"]
    anova: dict[str, dict] = {}
    ss_model = sst - sse
    f, pv = _f_test(ss_model / (p - 1), mse, p - 1, dfe)
    anova["Model"] = {"SS": ss_model, "df": p - 1, "MS": ss_model / (p - 1), "F": f, "p": pv}
    # Partial SS of a 1-df term (extra-SS principle): b_j² / [(XᵀX)⁻¹]_jj on the chosen unit system.
    b_ss, xtx_ss = b, res["xtx_inv"]
    if natural is not None:
        nat_fit = _ols(model_matrix(terms, natural), y)
        b_ss, xtx_ss = nat_fit["b"], nat_fit["xtx_inv"]
    for j, t in enumerate(terms, start=1):
        ss = float(b_ss[j] ** 2 / xtx_ss[j, j])
        f, pv = _f_test(ss, mse, 1, dfe)
        anova[t.name] = {"SS": ss, "df": 1, "MS": ss, "F": f, "p": pv}
    anova["Residual"] = {"SS": sse, "df": dfe, "MS": mse if dfe > 0 else None, "F": None, "p": None}
    # Lack of fit: replicated settings of every design factor give pure error.
    keys = [tuple(np.round(coded[fn][i], 9) for fn in design_factors) for i in range(n)]
    groups: dict[tuple, list[int]] = {}
    for i, k in enumerate(keys):
        groups.setdefault(k, []).append(i)
    df_pe = n - len(groups)
    if df_pe > 0:
        ss_pe = float(sum(np.sum((y[g] - y[g].mean()) ** 2) for g in groups.values()))
        df_lof = dfe - df_pe
        if df_lof > 0:
            ss_lof = sse - ss_pe
            ms_pe = ss_pe / df_pe
            f, pv = _f_test(ss_lof / df_lof, ms_pe, df_lof, df_pe)
            anova["Lack of fit"] = {"SS": ss_lof, "df": df_lof, "MS": ss_lof / df_lof, "F": f, "p": pv}
        anova["Pure error"] = {"SS": ss_pe, "df": df_pe, "MS": ss_pe / df_pe, "F": None, "p": None}
    anova["Cor total"] = {"SS": sst, "df": n - 1, "MS": None, "F": None, "p": None}
    h = res["leverage"]
    press = float(np.sum((res["resid"] / (1 - h)) ** 2)) if np.all(h < LEVERAGE_ONE) else None
    out = {
        "X": X, "names": names, "res": res, "dfe": dfe, "mse": mse, "sse": sse, "sst": sst, "anova": anova,
        "press": press, "leverage": h,
        "r2": 1 - sse / sst if sst > 0 else None,
        "adj_r2": (1 - (sse / dfe) / (sst / (n - 1))) if sst > 0 and dfe > 0 else None,
        "pred_r2": (1 - press / sst) if press is not None and sst > 0 else None,
    }
    return out


def fit_surface(data: Mapping[str, object], response: str, terms: str | Sequence[str],
                factors: Sequence[Factor] | None = None, *, backward_alpha: float | None = None,
                hierarchical: bool = True, anova_units: str = "coded", transform: str = "none",
                data_source: str | None = None) -> FittedSurface:
    """Fit a response surface by least squares and compute its ANOVA.

    Parameters
    ----------
    data : column name → values, each shape (n_runs,); natural units. Must hold the response and every
        factor the terms use (extra columns are ignored).
    response : the response column.
    terms : ``"A,B,D,A*D,B*D"`` (``*`` products, ``^2`` squares; ``linear``/``2fi``/``quadratic`` expand over
        ``factors``) or a sequence of term strings. The intercept is always fitted.
    factors : Factor definitions (coding: low → −1, high → +1). A model factor not listed is coded by its
        data range (min → −1, max → +1), as a statistics package does. Listed factors that no term uses
        still count as design factors: for the aliasing warnings and for finding replicates.
    backward_alpha : if given, backward elimination: repeatedly drop the term with the largest p-value
        above this level (with ``hierarchical``, never a term that a remaining term contains).
    anova_units : ``"coded"`` (default; the paper's Tables 6–7 and the usual RSM convention) or
        ``"natural"``: type III SS of the same model with the factors in natural units. These differ for
        terms contained in an interaction, because a natural-unit main effect is the slope at the other
        factors' natural zero (e.g. at 0 rpm); offered to compare with packages that do not code.
    transform : ``"none"`` or ``"log10"``: fit log10(response) (responses > 0 spanning decades, such as
        vibration amplitudes); ANOVA, R² and coefficients are then on the log10 scale, ``predict`` returns
        10^(polynomial).
    data_source : text for the model card (e.g. the CSV path).

    Raises ``AliasError`` (an InputError) if the runs cannot estimate the terms, InputError on bad data.
    """
    given = {f.name: f for f in (factors or [])}
    if factors is not None and not all(isinstance(f, Factor) for f in factors):
        raise InputError("factors must be Factor objects")
    known = list(given)
    terms_list, order = parse_terms(terms, known or None, allow_new=True)
    requested = tuple(t.name for t in terms_list)
    if response in order:
        raise InputError(f"{response!r} is both the response and a factor")
    y_raw = _numeric_column(data, response, None)
    _check_transform(transform)
    if transform == "log10":
        if np.any(y_raw <= 0):
            raise InputError(f"a log10 transform needs a positive response; {response} has values ≤ 0")
        y = np.log10(y_raw)
    else:
        y = y_raw
    n = len(y)
    if n < 2:
        raise InputError("need at least two runs")
    fmap: dict[str, Factor] = {}
    natural: dict[str, np.ndarray] = {}
    for name in order:
        v = _numeric_column(data, name, n)
        natural[name] = v
        if name in given:
            fmap[name] = given[name]
        else:
            lo, hi = float(v.min()), float(v.max())
            if lo == hi:
                raise InputError(f"factor {name} is constant ({lo:g}) in the data: it cannot be coded or estimated")
            fmap[name] = Factor(name, lo, hi)
    coded = {k: fmap[k].to_coded(v) for k, v in natural.items()}
    if anova_units not in ("coded", "natural"):
        raise InputError(f"anova_units must be 'coded' or 'natural', got {anova_units!r}")
    nat_cols = natural if anova_units == "natural" else None
    if backward_alpha is not None and not (0 < backward_alpha < 1):
        raise InputError(f"backward elimination level must be in (0, 1), got {backward_alpha}")

    warnings: list[str] = []
    eliminated: list[dict] = []
    current = list(terms_list)
    fit = _one_fit(coded, y, current, order, order, nat_cols)
    if backward_alpha is not None:
        while True:
            if fit["dfe"] <= 0:
                warnings.append("backward elimination not possible: no residual degrees of freedom, no p-values")
                break
            if len(current) == 1:
                break
            eligible = [t for t in current if not (hierarchical and any(u.contains(t) for u in current))]
            worst = max(eligible, key=lambda t: fit["anova"][t.name]["p"])
            pw = fit["anova"][worst.name]["p"]
            if pw <= backward_alpha:
                break
            eliminated.append({"term": worst.name, "p": pw, "F": fit["anova"][worst.name]["F"]})
            current.remove(worst)
            fit = _one_fit(coded, y, current, order, order, nat_cols)

    # Natural-unit coefficients by exact expansion of the coded polynomial.
    b = fit["res"]["b"]
    cc = dict(zip((INTERCEPT, *current), map(float, b)))
    nat = natural_expansion(cc, fmap, order)
    model_set = set(current) | {INTERCEPT}
    extra = [t for t, v in nat.items() if t not in model_set and abs(v) > 0]
    nat_terms = [INTERCEPT] + list(current) + sort_terms(extra, order)
    coef_natural = {t.name: float(nat.get(t, 0.0)) for t in nat_terms}
    if extra and anova_units == "natural":
        raise InputError("a natural-unit ANOVA needs a hierarchical model (else the natural-unit model is a "
                         f"different one); add {', '.join(t.name for t in sort_terms(extra, order))}")
    if anova_units == "natural":
        warnings.append("ANOVA in natural units: the partial SS of terms inside an interaction measure their effect "
                        "at the other factors' natural zero; the coded-unit ANOVA is the usual one")
    if extra:
        warnings.append(
            "the model is not hierarchical: in natural units the same surface needs the extra terms "
            f"{', '.join(t.name for t in sort_terms(extra, order))} (shown in the natural-unit coefficients)")

    # Standard errors and VIF in coded units.
    dfe = fit["dfe"]
    xtx = fit["res"]["xtx_inv"]
    names = fit["names"]
    se = {nm: (math.sqrt(fit["mse"] * xtx[j, j]) if dfe > 0 else None) for j, nm in enumerate(names)}
    X = fit["X"]
    vif = {}
    for j, nm in enumerate(names[1:], start=1):
        xc = X[:, j] - X[:, j].mean()
        others = np.delete(X, j, axis=1)
        coef, *_ = np.linalg.lstsq(others, X[:, j], rcond=None)
        rss = float(np.sum((X[:, j] - others @ coef) ** 2))
        vif[nm] = float(xc @ xc / rss) if rss > 0 else float("inf")

    # Caveats the paper's use of RSM needs told (PAPER.md §5).
    if dfe == 0:
        warnings.append("no residual degrees of freedom: the model is saturated (as many coefficients as runs); "
                        "no F-values, p-values, adjusted or predicted R² exist")
    elif dfe == 1:
        warnings.append("only 1 residual degree of freedom: every F- and p-value rests on a single residual "
                        "and carries little weight")
    h = fit["leverage"]
    if fit["press"] is None:
        runs = (np.flatnonzero(h >= LEVERAGE_ONE) + 1).tolist()
        warnings.append(f"run(s) {', '.join(map(str, runs))} have leverage 1: the model fits them exactly with "
                        "coefficients no other run informs, so leave-one-out predictions do not exist and "
                        "PRESS and predicted R² are undefined")
    # Which two-factor interactions the runs cannot estimate at all (the design's alias structure over
    # every design factor, main effects tried first), whether or not the model asked for them.
    from models.terms import standard_terms

    if len(order) >= 2:
        design_aliases = alias_structure(coded, standard_terms("2fi", order), order)
        confounded = [design_aliases.equation(t) for t in design_aliases.not_estimable]
        if confounded:
            warnings.append("the runs cannot estimate the interaction(s) "
                            + ", ".join(design_aliases.not_estimable) + " (confounded, coded units: "
                            + "; ".join(confounded) + "); a real effect of any of them is silently "
                            "absorbed in the coefficients it is confounded with")
    two_level = [f for f in order if len(np.unique(np.round(coded[f], 9))) == 2]
    if two_level:
        warnings.append(f"factor(s) {', '.join(two_level)} have only two levels in the data: "
                        "curvature in them cannot be estimated (each square is aliased with the intercept)")

    # Design factors first, in the order model factors appear, then the listed ones no term uses.
    used = {f for t in current for f in t.factors}
    factor_objs = tuple([fmap[f] for f in order if f in used] + [fmap[f] for f in order if f not in used])
    data_out = {k: natural[k].tolist() for k in order}
    data_out[response] = y_raw.tolist()
    surface = FittedSurface(
        response=response, factors=factor_objs, terms=tuple(current),
        coef_coded={nm: float(v) for nm, v in zip(names, b)}, coef_natural=coef_natural,
        std_err_coded=se, vif=vif, anova=fit["anova"], r2=fit["r2"], adj_r2=fit["adj_r2"],
        pred_r2=fit["pred_r2"], press=fit["press"], n_runs=n, df_residual=dfe,
        mse=fit["mse"] if dfe > 0 else 0.0, xtx_inv=xtx, data=data_out, warnings=warnings,
        eliminated=eliminated, requested_terms=requested, hierarchical=hierarchical,
        backward_alpha=backward_alpha, anova_units=anova_units, transform=transform,
    )
    surface.model_card = model_card(surface, data_source=data_source)
    return surface


def fit_table(table: str, response: str, terms: str | Sequence[str], factors: Sequence[Factor] | None = None,
              **kwargs) -> FittedSurface:
    """``fit_surface`` on a CSV path or packaged table name; the packaged Table 4 brings its factor units."""
    data, path = resolve_table(table)
    if factors is None and path.resolve() == PACKAGED_TABLES["table4"].resolve():
        from models.doe import kankar2011_factors

        factors = kankar2011_factors()
    surface = fit_surface(data, response, terms, factors, data_source=str(path), **kwargs)
    if path.resolve() == PACKAGED_TABLES["table4"].resolve():
        from models.doe import kankar2011_design

        surface.model_card["design"] = kankar2011_design().description
        surface.model_card["notes"] = ("Kankar, Sharma & Harsha 2011, Table 4 (PAPER.md §4); the paper's Table 6 is "
                                       "labelled 'displacement' but is of acceleration (g RMS)")
    return surface


def _versions() -> dict[str, str]:
    from importlib import metadata

    import scipy

    out = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__}
    try:
        out["bearing-monitor"] = metadata.version("bearing-monitor")
    except metadata.PackageNotFoundError:
        out["bearing-monitor"] = "not installed"
    return out


def model_card(surface: FittedSurface, *, data_source: str | None = None, design: str | None = None,
               notes: str | None = None) -> dict:
    """The model card stored with an artifact: what it is, from what data, where it is valid, versions."""
    card = {
        "model": f"polynomial response surface of {surface.model_response}, least squares, coded units",
        "transform": surface.transform,
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "design": design or "as in the data (runs listed under 'data')",
        "data_source": data_source or "in-memory data",
        "terms": [t.name for t in surface.terms],
        "factor_ranges": {k: list(v) for k, v in surface.factor_ranges.items()},
        "valid_inside": "the factor ranges above; outside them predictions are extrapolations",
        "anova_summary": {
            "model_F": surface.anova["Model"]["F"], "model_p": surface.anova["Model"]["p"],
            "r2": surface.r2, "adj_r2": surface.adj_r2, "pred_r2": surface.pred_r2,
            "df_residual": surface.df_residual,
        },
        "caveats": list(surface.warnings),
        "package_versions": _versions(),
    }
    if data_source and Path(data_source).is_file():
        card["data_sha256"] = hashlib.sha256(Path(data_source).read_bytes()).hexdigest()
    if notes:
        card["notes"] = notes
    return card


# ------------------------------------------------------------------------------------------ text

def _g(v, spec=".4g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return format(v, spec)


def _p(v) -> str:
    if v is None:
        return "—"
    return "< 0.0001" if v < 1e-4 else f"{v:.4f}"


def _f(v) -> str:
    if v is None:
        return "—"
    return f"{v:.2f}" if abs(v) < 1e7 else f"{v:.4g}"


def equation_text(response: str, coefs: Mapping[str, float], *, digits: int = 6) -> str:
    """``y = b0 + b1·A − b2·A*D …`` over several lines, ``digits`` significant figures."""
    lines = []
    for i, (name, c) in enumerate(coefs.items()):
        val = f"{abs(c):.{digits}g}" if i else f"{c:.{digits}g}"
        if i == 0:
            lines.append(f"  {response} = {val}")
        else:
            lines.append(f"  {' ' * len(response)}   {'-' if c < 0 else '+'} {val} · {name}")
    return "\n".join(lines)


def _table(rows, header, right=()) -> str:
    cells = [list(header)] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    def fmt(r):
        return "  ".join(c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))).rstrip()
    lines = [fmt(r) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def format_report(s: FittedSurface) -> str:
    out = []
    src = s.model_card.get("data_source", "")
    out.append(f"Response surface for {s.response!r}: {s.n_runs} runs" + (f" from {src}" if src else ""))
    out.append("Factors (coded: low → −1, high → +1):")
    out += [f"  {f.describe()}" + ("" if f.name in s.model_factors else "  [not in the model]") for f in s.factors]
    out.append(f"Terms: {', '.join(t.name for t in s.terms)}")
    if s.transform != "none":
        out.append(f"Response transform: {s.transform} — ANOVA, R² and coefficients are for {s.model_response}")
    if s.eliminated:
        out.append("Backward elimination (α = {:g}{}): removed {}".format(
            s.backward_alpha, ", hierarchical" if s.hierarchical else "",
            ", ".join(f"{e['term']} (p = {_p(e['p'])})" for e in s.eliminated)))
    out.append("")
    out.append(f"ANOVA, partial (type III) sums of squares, {s.anova_units} units")
    rows = [(k, _g(r["SS"]), r["df"], _g(r["MS"]), _f(r["F"]), _p(r["p"])) for k, r in s.anova_rows()]
    out.append(_table(rows, ["Source", "Sum of squares", "df", "Mean square", "F value", "p-value"], right={1, 2, 3, 4, 5}))
    out.append("")
    stats_rows = [
        ("Std. dev.", _g(s.std_dev), "R²", _g(s.r2, ".6f")),
        ("Mean", _g(s.mean_response), "Adjusted R²", _g(s.adj_r2, ".6f")),
        ("C.V. %", _g(100 * s.std_dev / s.mean_response if s.std_dev and s.mean_response and s.transform == "none"
                      else None),
         "Predicted R²", _g(s.pred_r2, ".6f")),
        ("PRESS", _g(s.press), "Residual df", str(s.df_residual)),
    ]
    out += [f"{a:<10} {b:>12}    {c:<13} {d:>10}" for a, b, c, d in stats_rows]
    out.append("")
    out.append("Coefficients, coded units")
    from scipy import stats as sst

    t = sst.t.ppf(0.975, s.df_residual) if s.df_residual > 0 else None
    crow = []
    for name, b in s.coef_coded.items():
        se = s.std_err_coded.get(name)
        lo = b - t * se if t is not None and se is not None else None
        hi = b + t * se if t is not None and se is not None else None
        crow.append((name, _g(b, ".6g"), _g(se), _g(lo), _g(hi), _g(s.vif.get(name), ".3g") if name in s.vif else ""))
    out.append(_table(crow, ["Term", "Estimate", "Std. error", "95% CI low", "95% CI high", "VIF"], right={1, 2, 3, 4, 5}))
    out.append("")
    out.append("Equation in natural units" + (" (" + ", ".join(
        f"{f.name} in {f.units}" for f in s.factors if f.units and f.name in s.model_factors) + ")" if any(
        f.units for f in s.factors) else "") + ":")
    out.append(equation_text(s.model_response, s.coef_natural))
    out.append("Equation in coded units:")
    out.append(equation_text(s.model_response, s.coef_coded))
    if s.warnings:
        out.append("")
        out.append("Warnings:")
        out += [f"  ! {w}" for w in s.warnings]
    return "\n".join(out)
