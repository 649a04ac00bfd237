"""Designs of experiments: factors, coded ↔ natural units, standard designs and their alias structure.

Coded units map a factor's low level to −1 and its high level to +1, x_c = (x − centre)/half_range
(Myers & Montgomery, *Response Surface Methodology*, 2nd ed., Wiley 2002, §2.8 and ch. 7). Designs hold
their runs in coded units; ``Design.natural`` converts. The designs:

- ``kankar2011_design``: the 8-run one-defect-at-a-time design of the source paper (PAPER.md §4, Table 4);
- ``full_factorial``: 2^k (or L^k with ``levels``), standard (Yates) order, first factor fastest;
- ``fractional_factorial``: 2^(k−p) from generators such as ``"D=ABC"`` (Montgomery, *Design and Analysis
  of Experiments*, ch. 8), with the defining relation and the resolution;
- ``central_composite``: 2^k (or 2^(k−p)) cube + 2k axial points at ±α + centre runs (Box & Wilson 1951),
  α rotatable = n_F^(1/4), orthogonal, or face-centred (α = 1);
- ``box_behnken``: for every pair of factors a 2² at ±1 with the other factors at 0, plus centre runs
  (Box & Behnken 1960; for k = 3, 4, 5 this is the classical design, for k ≥ 6 the classical designs use
  balanced incomplete blocks of 3–4 factors and have fewer runs).

``alias_structure(columns, terms)`` says which terms of a model a set of runs can estimate and writes each
non-estimable term as the linear combination of estimable terms it is confounded with.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from models.terms import INTERCEPT, Term, check_factor_name, model_matrix, parse_terms, sort_terms
from simulator.errors import InputError

# A column whose part orthogonal to the columns before it has a norm below this fraction of its own norm
# is taken as a linear combination of them. Coded design columns are small integers or O(1) reals, so
# exact dependences leave residuals ~1e-15 and real independent columns ≳1e-3; 1e-9 separates them
# with margin on both sides.
RANK_RTOL = 1e-9


@dataclass(frozen=True)
class Factor:
    """A design factor: a name usable in terms, the natural values of its −1 and +1 levels, units, a label."""

    name: str
    low: float
    high: float
    units: str = ""
    label: str = ""

    def __post_init__(self):
        check_factor_name(self.name)
        for v in (self.low, self.high):
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"factor {self.name}: levels must be finite numbers, got {self.low!r}, {self.high!r}")
        if not self.low < self.high:
            raise InputError(f"factor {self.name}: low level ({self.low}) must be below high level ({self.high})")
        object.__setattr__(self, "low", float(self.low))
        object.__setattr__(self, "high", float(self.high))

    @property
    def centre(self) -> float:
        return 0.5 * (self.low + self.high)

    @property
    def half_range(self) -> float:
        return 0.5 * (self.high - self.low)

    def to_coded(self, natural):
        """Natural value(s) → coded: (x − centre)/half_range; low → −1, high → +1."""
        return (np.asarray(natural, dtype=float) - self.centre) / self.half_range

    def to_natural(self, coded):
        """Coded value(s) → natural: centre + x_c·half_range."""
        return self.centre + np.asarray(coded, dtype=float) * self.half_range

    def describe(self) -> str:
        units = f" {self.units}" if self.units else ""
        label = f" ({self.label})" if self.label else ""
        return f"{self.name}{label}: {self.low:g} … {self.high:g}{units}"

    def to_dict(self) -> dict:
        return {"name": self.name, "low": self.low, "high": self.high, "units": self.units, "label": self.label}

    @classmethod
    def from_dict(cls, d: Mapping) -> "Factor":
        try:
            return cls(d["name"], d["low"], d["high"], d.get("units", ""), d.get("label", ""))
        except (KeyError, TypeError) as exc:
            raise InputError(f"bad factor record {d!r}: {exc}") from None

    @classmethod
    def parse(cls, spec: str) -> "Factor":
        """``NAME=LOW:HIGH[:UNITS[:LABEL]]``, e.g. ``D=1000:5000:rpm:rotor speed``."""
        name, eq, rest = spec.partition("=")
        parts = rest.split(":")
        if not eq or len(parts) < 2:
            raise InputError(f"bad factor {spec!r}: write NAME=LOW:HIGH[:UNITS[:LABEL]], e.g. D=1000:5000:rpm")
        try:
            low, high = float(parts[0]), float(parts[1])
        except ValueError:
            raise InputError(f"bad factor {spec!r}: LOW and HIGH must be numbers") from None
        return cls(name.strip(), low, high, parts[2] if len(parts) > 2 else "", ":".join(parts[3:]))


def _check_factors(factors: Sequence[Factor]) -> tuple[Factor, ...]:
    factors = tuple(factors)
    if not factors:
        raise InputError("a design needs at least one factor")
    if not all(isinstance(f, Factor) for f in factors):
        raise InputError("factors must be Factor objects (Factor.parse('D=1000:5000:rpm') builds one)")
    names = [f.name for f in factors]
    if len(set(names)) != len(names):
        raise InputError(f"factor names must be unique: {names}")
    return factors


@dataclass(frozen=True)
class Design:
    """A set of runs: ``coded`` has shape (n_runs, n_factors), columns in ``factors`` order."""

    name: str
    factors: tuple[Factor, ...]
    coded: np.ndarray
    description: str = ""
    # Extra facts of the construction, e.g. the defining relation of a fractional factorial.
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        factors = _check_factors(self.factors)
        coded = np.array(self.coded, dtype=float)
        if coded.ndim != 2 or coded.shape[1] != len(factors):
            raise InputError(f"design {self.name}: coded runs must be (n_runs, {len(factors)}), got {coded.shape}")
        if not np.all(np.isfinite(coded)):
            raise InputError(f"design {self.name}: non-finite coded level")
        coded.setflags(write=False)
        object.__setattr__(self, "factors", factors)
        object.__setattr__(self, "coded", coded)

    @property
    def n_runs(self) -> int:
        return self.coded.shape[0]

    @property
    def factor_names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def natural(self) -> np.ndarray:
        """Runs in natural units, shape (n_runs, n_factors)."""
        return np.column_stack([f.to_natural(self.coded[:, i]) for i, f in enumerate(self.factors)])

    def coded_columns(self) -> dict[str, np.ndarray]:
        return {f.name: self.coded[:, i] for i, f in enumerate(self.factors)}

    def natural_columns(self) -> dict[str, np.ndarray]:
        nat = self.natural
        return {f.name: nat[:, i] for i, f in enumerate(self.factors)}

    @classmethod
    def from_natural(cls, name: str, factors: Sequence[Factor], natural, description: str = "") -> "Design":
        """A design from runs given in natural units, shape (n_runs, n_factors)."""
        factors = _check_factors(factors)
        natural = np.asarray(natural, dtype=float)
        if natural.ndim != 2 or natural.shape[1] != len(factors):
            raise InputError(f"runs must be (n_runs, {len(factors)}), got {natural.shape}")
        coded = np.column_stack([f.to_coded(natural[:, i]) for i, f in enumerate(factors)])
        return cls(name, factors, coded, description)

    def alias_structure(self, terms: str | Sequence[Term] = "2fi") -> "AliasStructure":
        """Which terms of ``terms`` (a spec string or Term list) this design can estimate; see ``alias_structure``."""
        if isinstance(terms, str):
            terms, _ = parse_terms(terms, self.factor_names)
        return alias_structure(self.coded_columns(), terms, self.factor_names)

    def alias_matrix(self, terms: str | Sequence[Term] = "linear", omitted: str | Sequence[Term] = "2fi") -> dict:
        """Biases of the ``terms`` estimates by the ``omitted`` terms; see ``alias_matrix``."""
        if isinstance(terms, str):
            terms, _ = parse_terms(terms, self.factor_names)
        if isinstance(omitted, str):
            omitted, _ = parse_terms(omitted, self.factor_names)
        return alias_matrix(self.coded_columns(), terms, omitted, self.factor_names)

    def to_csv(self, path, *, coded: bool = False, run_column: str = "run") -> None:
        """Write the runs, one row each, with a header ``run,<factor names>`` (natural units by default)."""
        values = self.coded if coded else self.natural
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(",".join([run_column] + self.factor_names) + "\n")
            for i, row in enumerate(values, start=1):
                fh.write(",".join([str(i)] + [f"{v:.12g}" for v in row]) + "\n")


# ----------------------------------------------------------------------------------------- designs

def kankar2011_factors() -> tuple[Factor, ...]:
    """The four factors of the source paper (PAPER.md §4, Table 2): three spalls present/absent and speed."""
    return (
        Factor("A", 0, 1, "present", "outer race spall"),
        Factor("B", 0, 1, "present", "inner race spall"),
        Factor("C", 0, 1, "present", "ball spall"),
        Factor("D", 1000, 5000, "rpm", "rotor speed"),
    )


def kankar2011_design() -> Design:
    """The paper's 8-run design (PAPER.md §4, Table 4): one defect at a time (or none) at 1000 and 5000 rpm."""
    natural = [[0, 0, 0, 1000], [1, 0, 0, 1000], [0, 1, 0, 1000], [0, 0, 1, 1000],
               [0, 0, 0, 5000], [1, 0, 0, 5000], [0, 1, 0, 5000], [0, 0, 1, 5000]]
    return Design.from_natural(
        "kankar2011", kankar2011_factors(), natural,
        "Kankar, Sharma & Harsha 2011, Table 4: healthy and one defect at a time, at two speeds (8 runs); "
        "A*B, A*C, B*C and all squares are not estimable",
    )


def _two_level_grid(k: int) -> np.ndarray:
    """2^k runs at ±1 in standard (Yates) order: column 0 alternates fastest."""
    return np.array([[1.0 if (i >> j) & 1 else -1.0 for j in range(k)] for i in range(2 ** k)])


def full_factorial(factors: Sequence[Factor], levels: int = 2, *, centre_points: int = 0) -> Design:
    """Every combination of ``levels`` equally spaced coded levels in [−1, 1] (2^k for levels = 2).

    Runs in standard order, the first factor changing fastest; ``centre_points`` runs at 0 appended.
    """
    factors = _check_factors(factors)
    if not isinstance(levels, int) or levels < 2:
        raise InputError(f"levels must be an integer ≥ 2, got {levels!r}")
    _check_count("centre_points", centre_points)
    k = len(factors)
    if levels == 2:
        coded = _two_level_grid(k)
    else:
        grid = np.linspace(-1.0, 1.0, levels)
        coded = np.array([row[::-1] for row in itertools.product(grid, repeat=k)])
    coded = np.vstack([coded, np.zeros((centre_points, k))])
    return Design(f"full_factorial_{levels}^{k}", factors, coded,
                  f"{levels}^{k} full factorial" + (f" + {centre_points} centre runs" if centre_points else ""))


def _check_count(name: str, value) -> None:
    if not isinstance(value, int) or value < 0:
        raise InputError(f"{name} must be a non-negative integer, got {value!r}")


def _parse_word(word: str, names: Sequence[str]) -> tuple[int, list[str]]:
    """``-ABC`` or ``A*B*C`` → (sign, [factors]); single-letter names may be run together."""
    word = word.strip()
    sign = 1
    if word[:1] in "+-":
        sign, word = (-1 if word[0] == "-" else 1), word[1:].strip()
    if "*" in word:
        parts = [p.strip() for p in word.split("*")]
    elif word in names:
        parts = [word]
    elif all(len(n) == 1 for n in names):
        parts = list(word)
    else:
        raise InputError(f"generator word {word!r}: join multi-letter factor names with '*'")
    unknown = [p for p in parts if p not in names]
    if unknown or len(set(parts)) != len(parts) or not parts:
        raise InputError(f"generator word {word!r}: unknown or repeated factors {unknown or parts}")
    return sign, parts


def fractional_factorial(factors: Sequence[Factor], generators: Sequence[str] | Mapping[str, str],
                         *, centre_points: int = 0) -> Design:
    """A 2^(k−p) fractional factorial: the factors not generated form a full 2^(k−p); each generated factor
    is the (signed) product of base columns, e.g. ``["D=ABC"]`` for the 2^(4−1) of resolution IV.

    ``info`` holds ``defining_relation`` (e.g. ``["I = ABCD"]``) and ``resolution`` (shortest word length).
    """
    factors = _check_factors(factors)
    names = [f.name for f in factors]
    items = list(generators.items()) if isinstance(generators, Mapping) else []
    if not isinstance(generators, Mapping):
        for g in ([generators] if isinstance(generators, str) else generators):
            lhs, eq, rhs = str(g).partition("=")
            if not eq:
                raise InputError(f"bad generator {g!r}: write e.g. D=ABC or E=-A*B*D")
            items.append((lhs.strip(), rhs))
    if not items:
        raise InputError("a fractional factorial needs at least one generator, e.g. D=ABC")
    generated = {}
    for lhs, rhs in items:
        if lhs not in names:
            raise InputError(f"generator {lhs}={rhs}: {lhs!r} is not a factor")
        if lhs in generated:
            raise InputError(f"factor {lhs} is generated twice")
        generated[lhs] = _parse_word(rhs, names)
    base = [n for n in names if n not in generated]
    for lhs, (_, parts) in generated.items():
        if any(p in generated for p in parts):
            raise InputError(f"generator of {lhs} must use base factors only ({', '.join(base)})")
        if len(parts) < 2:
            raise InputError(f"generator of {lhs}: a single factor would make two identical columns")
    grid = _two_level_grid(len(base))
    cols = {n: grid[:, i] for i, n in enumerate(base)}
    for lhs, (sign, parts) in generated.items():
        cols[lhs] = sign * np.prod([cols[p] for p in parts], axis=0)
    coded = np.column_stack([cols[n] for n in names])
    coded = np.vstack([coded, np.zeros((centre_points, len(names)))])
    # Defining relation: every product of generator words I = ±(generated · parts).
    words = [(sign, frozenset(parts) | {lhs}) for lhs, (sign, parts) in generated.items()]
    relation = []
    for r in range(1, len(words) + 1):
        for combo in itertools.combinations(words, r):
            s, w = 1, frozenset()
            for cs, cw in combo:
                s, w = s * cs, w ^ cw
            relation.append((s, w))
    order = {n: i for i, n in enumerate(names)}
    rel_text = [("I = " + ("-" if s < 0 else "") + "*".join(sorted(w, key=order.get))) for s, w in relation]
    resolution = min(len(w) for _, w in relation)
    k, p = len(names), len(generated)
    roman = {1: "I", 2: "II", 3: "III", 4: "IV", 5: "V", 6: "VI", 7: "VII", 8: "VIII"}.get(resolution, str(resolution))
    return Design(f"fractional_2^({k}-{p})", factors, coded,
                  f"2^({k}-{p}) fractional factorial, generators {', '.join(f'{l}={r}' for l, r in items)}, "
                  f"resolution {roman}",
                  {"defining_relation": rel_text, "resolution": resolution,
                   "generators": [f"{l}={r.strip()}" for l, r in items]})


def ccd_alpha(kind: str | float, n_factorial: int, k: int, n_centre: int) -> float:
    """Axial distance α of a central composite design (Myers & Montgomery 2002, §7.4).

    ``rotatable``: α = n_F^(1/4), so the prediction variance depends only on the distance from the centre.
    ``orthogonal``: α = [n_F (√N − √n_F)² / 4]^(1/4), N = n_F + 2k + n_c, so the centred square columns are
    orthogonal to each other. ``face``: α = 1 (three levels, stays inside the cube). A number: that α.
    """
    if isinstance(kind, (int, float)) and not isinstance(kind, bool):
        if not math.isfinite(kind) or kind <= 0:
            raise InputError(f"alpha must be positive, got {kind}")
        return float(kind)
    if kind == "rotatable":
        return n_factorial ** 0.25
    if kind == "orthogonal":
        n_total = n_factorial + 2 * k + n_centre
        return (n_factorial * (math.sqrt(n_total) - math.sqrt(n_factorial)) ** 2 / 4.0) ** 0.25
    if kind in ("face", "face-centred", "face-centered"):
        return 1.0
    raise InputError(f"alpha must be 'rotatable', 'orthogonal', 'face' or a number, got {kind!r}")


def central_composite(factors: Sequence[Factor], alpha: str | float = "rotatable", *, centre_points: int = 4,
                      generators: Sequence[str] | None = None) -> Design:
    """Central composite design: 2^k cube (or 2^(k−p) with ``generators``), 2k axial runs at ±α, centre runs.

    Coded levels: cube ±1 (the factors' low/high), axial ±α — beyond the low/high levels unless α = 1, so
    choose low/high such that centre ± α·half_range is a feasible setting. Makes pure quadratic terms
    estimable (a two-level design aliases every square with the intercept).
    """
    factors = _check_factors(factors)
    _check_count("centre_points", centre_points)
    k = len(factors)
    if k < 2:
        raise InputError("a central composite design needs at least 2 factors")
    cube = (fractional_factorial(factors, generators).coded if generators else _two_level_grid(k))
    a = ccd_alpha(alpha, len(cube), k, centre_points)
    axial = np.zeros((2 * k, k))
    for i in range(k):
        axial[2 * i, i], axial[2 * i + 1, i] = -a, a
    coded = np.vstack([cube, axial, np.zeros((centre_points, k))])
    kind = alpha if isinstance(alpha, str) else "given"
    return Design(f"ccd_{k}", factors, coded,
                  f"central composite, {len(cube)} cube + {2 * k} axial (α = {a:.4g}, {kind}) + {centre_points} centre runs",
                  {"alpha": a, "n_factorial": len(cube), "n_axial": 2 * k, "n_centre": centre_points})


def box_behnken(factors: Sequence[Factor], *, centre_points: int = 3) -> Design:
    """Box–Behnken design: for each pair of factors the 2² at ±1 with the others at 0, then centre runs.

    Three levels per factor, no run at a cube corner (useful when all factors at an extreme at once is
    infeasible or dangerous); 4·k(k−1)/2 + n_c runs.
    """
    factors = _check_factors(factors)
    _check_count("centre_points", centre_points)
    k = len(factors)
    if k < 3:
        raise InputError("a Box–Behnken design needs at least 3 factors")
    rows = []
    for i, j in itertools.combinations(range(k), 2):
        for a, b in ((-1, -1), (1, -1), (-1, 1), (1, 1)):
            r = np.zeros(k)
            r[i], r[j] = a, b
            rows.append(r)
    coded = np.vstack([np.array(rows), np.zeros((centre_points, k))])
    return Design(f"bbd_{k}", factors, coded,
                  f"Box–Behnken, {len(rows)} edge-midpoint runs + {centre_points} centre runs")


DESIGNS = ("kankar2011", "full", "fractional", "ccd", "bbd")


def make_design(name: str, factors: Sequence[Factor] | None = None, **options) -> Design:
    """A design by name (``DESIGNS``), for the CLI and the rig DOE. Options pass to the constructor."""
    if name == "kankar2011":
        if factors:
            raise InputError("the kankar2011 design has fixed factors A, B, C, D; do not give --factor")
        return kankar2011_design()
    if not factors:
        raise InputError(f"design {name!r} needs factors, e.g. --factor A=0:1 --factor D=1000:5000:rpm")
    if name == "full":
        return full_factorial(factors, options.get("levels", 2), centre_points=options.get("centre_points", 0))
    if name == "fractional":
        return fractional_factorial(factors, options.get("generators") or [], centre_points=options.get("centre_points", 0))
    if name == "ccd":
        kw = {k: v for k, v in options.items() if k in ("centre_points", "generators")}
        return central_composite(factors, options.get("alpha", "rotatable"), **kw)
    if name == "bbd":
        return box_behnken(factors, **{k: v for k, v in options.items() if k == "centre_points"})
    raise InputError(f"unknown design {name!r}; choose one of {', '.join(DESIGNS)}")


# ----------------------------------------------------------------------------------------- aliases

@dataclass(frozen=True)
class AliasStructure:
    """Result of ``alias_structure``.

    ``estimable``: the terms that can be estimated together (intercept first), in the order tried.
    ``aliases``: for each term that cannot, {estimable term name: coefficient} such that its coded column
    equals Σ coefficient · column — it is confounded with exactly that combination.
    """

    estimable: tuple[Term, ...]
    aliases: dict[str, dict[str, float]]
    n_runs: int

    @property
    def not_estimable(self) -> list[str]:
        return list(self.aliases)

    @property
    def full_rank(self) -> bool:
        return not self.aliases

    def equation(self, name: str) -> str:
        """``A*B = -1·Intercept - 1·A - 1·B`` (coded units)."""
        return f"{name} = {combination_text(self.aliases[name])}"

    def describe(self) -> str:
        lines = [f"{self.n_runs} runs; estimable together: " + ", ".join(t.name for t in self.estimable)]
        if self.aliases:
            lines.append("not estimable (confounded, coded units):")
            lines += [f"  {self.equation(n)}" for n in self.aliases]
        else:
            lines.append("every requested term is estimable")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"n_runs": self.n_runs, "estimable": [t.name for t in self.estimable],
                "not_estimable": {n: {"aliases": c, "equation": self.equation(n)} for n, c in self.aliases.items()}}


def combination_text(coefs: Mapping[str, float]) -> str:
    if not coefs:
        return "0 (the column is zero on these runs)"
    out = []
    for i, (n, c) in enumerate(coefs.items()):
        sign = "-" if c < 0 else ("+" if i else "")
        out.append(f"{sign}{' ' if i else ''}{abs(c):.4g}·{n}".strip())
    return " ".join(out)


def alias_structure(coded: Mapping[str, np.ndarray], terms: Sequence[Term],
                    factor_order: Sequence[str] | None = None) -> AliasStructure:
    """Which of ``terms`` (plus the intercept) the runs in ``coded`` can estimate, and the aliases of the rest.

    Terms are tried in statistics-package order (intercept, main effects, interactions, squares); a term
    whose coded column is a linear combination of the columns already accepted is not estimable, and the
    combination (least squares, exact up to RANK_RTOL) is what it is confounded with. Because lower-order
    terms are tried first, a confounded interaction is reported, not the main effect it shares a column with.

    Parameters
    ----------
    coded : factor name → coded values, each shape (n_runs,).
    terms : the model terms (the intercept is added).
    """
    order = list(factor_order) if factor_order is not None else list(coded)
    todo = [t for t in sort_terms([t for t in terms if t != INTERCEPT], order)]
    n = len(np.asarray(next(iter(coded.values()))))
    accepted: list[Term] = [INTERCEPT]
    basis = [np.ones(n) / math.sqrt(n)]
    cols = [np.ones(n)]
    aliases: dict[str, dict[str, float]] = {}
    for t in todo:
        x = t.column(coded, n)
        r = x.copy()
        for _ in range(2):  # Gram–Schmidt twice: orthogonal to working precision
            for q in basis:
                r -= (q @ r) * q
        scale = float(np.linalg.norm(x))
        if scale > 0 and np.linalg.norm(r) > RANK_RTOL * scale:
            basis.append(r / np.linalg.norm(r))
            accepted.append(t)
            cols.append(x)
            continue
        coef, *_ = np.linalg.lstsq(np.column_stack(cols), x, rcond=None)
        tol = 1e-9 * max(1.0, float(np.max(np.abs(coef))) if coef.size else 1.0)
        aliases[t.name] = {a.name: float(round(c, 12)) for a, c in zip(accepted, coef) if abs(c) > tol}
    return AliasStructure(tuple(accepted), aliases, n)


def alias_matrix(coded: Mapping[str, np.ndarray], model_terms: Sequence[Term], omitted_terms: Sequence[Term],
                 factor_order: Sequence[str] | None = None) -> dict[str, dict[str, float]]:
    """The alias (bias) matrix A = (X₁ᵀX₁)⁻¹X₁ᵀX₂ of an estimable model X₁ against omitted terms X₂.

    If the omitted terms have effects β₂, the fitted coefficients estimate β₁ + Aβ₂ (Montgomery, *Design
    and Analysis of Experiments*, §8.7; Myers & Montgomery 2002, §4.4). Returns, for each fitted term
    (intercept first), the omitted terms with a non-zero entry: ``{"A": {"B*D": 1.0, "C*E": 1.0}}``
    reads [A] = A + B·D + C·E.
    """
    order = list(factor_order) if factor_order is not None else list(coded)
    model = sort_terms([t for t in model_terms if t != INTERCEPT], order)
    al = alias_structure(coded, model, order)
    if not al.full_rank:
        raise InputError("the model itself is not estimable: " + "; ".join(al.equation(t) for t in al.not_estimable))
    omitted = [t for t in sort_terms(omitted_terms, order) if t not in model and t != INTERCEPT]
    X1 = model_matrix(model, coded)
    out: dict[str, dict[str, float]] = {t.name: {} for t in (INTERCEPT, *model)}
    if not omitted:
        return out
    X2 = model_matrix(omitted, coded, intercept=False)
    A, *_ = np.linalg.lstsq(X1, X2, rcond=None)
    for i, t in enumerate((INTERCEPT, *model)):
        for j, o in enumerate(omitted):
            if abs(A[i, j]) > 1e-9:
                out[t.name][o.name] = float(round(A[i, j], 12))
    return out


def alias_text(matrix: Mapping[str, Mapping[str, float]]) -> list[str]:
    """``[A] = A + 1·B*D + 1·C*E`` lines for the fitted terms that carry aliases."""
    lines = []
    for name, row in matrix.items():
        if row:
            parts = " ".join(f"{'-' if c < 0 else '+'} {abs(c):.4g}·{o}" for o, c in row.items())
            lines.append(f"[{name}] = {name} {parts}")
    return lines
