"""Polynomial model terms of a response surface: parsing, ordering and model matrices.

A term is a product of factors raised to powers: ``A`` (main effect), ``A*D`` (two-factor interaction),
``A^2`` (pure quadratic), ``A*B*C``. The intercept is the empty product and is always in a model.
Terms are evaluated on **coded** factor values (−1/+1 at the factor's low/high level), which is how
response-surface texts (Myers & Montgomery, *Response Surface Methodology*, 2nd ed., Wiley 2002, ch. 2–3)
define the model and what the ANOVA of the source paper (PAPER.md §5) uses.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from simulator.errors import InputError

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
# Shorthands a researcher types instead of listing every term of a standard model.
_SHORTHANDS = ("linear", "2fi", "interaction", "quadratic")
RESERVED_NAMES = frozenset({"Intercept", "intercept", "Model", "Residual"} | set(_SHORTHANDS))


def check_factor_name(name: str) -> str:
    """Return ``name`` if it can name a factor (an identifier, not a reserved word); raise otherwise."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise InputError(f"factor name {name!r} must be an identifier (letters, digits, _; not starting with a digit)")
    if name in RESERVED_NAMES:
        raise InputError(f"{name!r} is reserved and cannot name a factor")
    return name


@dataclass(frozen=True)
class Term:
    """One polynomial term: ``powers`` is ((factor, exponent ≥ 1), ...) in factor order; () is the intercept."""

    powers: tuple[tuple[str, int], ...] = ()

    @property
    def name(self) -> str:
        """Canonical spelling: ``Intercept``, ``A``, ``A*D``, ``A^2``, ``A^2*B``."""
        if not self.powers:
            return "Intercept"
        return "*".join(f if e == 1 else f"{f}^{e}" for f, e in self.powers)

    @property
    def degree(self) -> int:
        return sum(e for _, e in self.powers)

    @property
    def factors(self) -> tuple[str, ...]:
        return tuple(f for f, _ in self.powers)

    def exponent(self, factor: str) -> int:
        return dict(self.powers).get(factor, 0)

    def contains(self, other: "Term") -> bool:
        """True if ``other`` divides this term (``A`` and ``D`` divide ``A*D``): the hierarchy relation."""
        mine = dict(self.powers)
        return other != self and all(mine.get(f, 0) >= e for f, e in other.powers)

    def column(self, coded: Mapping[str, np.ndarray], n: int | None = None) -> np.ndarray:
        """The term evaluated on coded factor columns; shape (n_runs,)."""
        if not self.powers:
            size = n if n is not None else len(next(iter(coded.values())))
            return np.ones(size)
        out = None
        for f, e in self.powers:
            v = np.asarray(coded[f], dtype=float) ** e
            out = v if out is None else out * v
        return out

    def __str__(self) -> str:
        return self.name


INTERCEPT = Term(())


def _make(exps: dict[str, int], order: Sequence[str]) -> Term:
    rank = {f: i for i, f in enumerate(order)}
    return Term(tuple(sorted(((f, e) for f, e in exps.items() if e), key=lambda fe: rank[fe[0]])))


def sort_key(term: Term, factor_order: Sequence[str]) -> tuple:
    """Order of a statistics package: intercept, main effects, interactions by degree, then squares."""
    rank = {f: i for i, f in enumerate(factor_order)}
    pure_products = all(e == 1 for _, e in term.powers)
    return (0 if pure_products else 1, term.degree, tuple(rank[f] for f in term.factors),
            tuple(e for _, e in term.powers))


def sort_terms(terms: Sequence[Term], factor_order: Sequence[str]) -> list[Term]:
    return sorted(terms, key=lambda t: sort_key(t, factor_order))


def standard_terms(kind: str, factors: Sequence[str]) -> list[Term]:
    """Every term of a standard model over ``factors``: ``linear``, ``2fi`` (= ``interaction``), ``quadratic``."""
    if kind not in _SHORTHANDS:
        raise InputError(f"unknown model {kind!r}; choose one of {', '.join(_SHORTHANDS)}")
    out = [_make({f: 1}, factors) for f in factors]
    if kind in ("2fi", "interaction", "quadratic"):
        out += [_make({a: 1, b: 1}, factors) for i, a in enumerate(factors) for b in factors[i + 1:]]
    if kind == "quadratic":
        out += [_make({f: 2}, factors) for f in factors]
    return out


def parse_terms(spec: str | Sequence[str], factors: Sequence[str] | None = None, *,
                allow_new: bool = False) -> tuple[list[Term], list[str]]:
    """Parse ``"A,B,D,A*D,B*D"`` (``*`` products, ``^k`` powers) into canonical terms, intercept excluded.

    Parameters
    ----------
    spec : comma-separated string or a sequence of term strings. ``linear``, ``2fi`` and ``quadratic``
        expand to every such term over ``factors`` (which must then be given). ``Intercept`` and ``1``
        are accepted and ignored: the intercept is always fitted.
    factors : known factor names, in their display order. If given, every name in ``spec`` must be one
        of them (unless ``allow_new``: then other names are appended); if None, factors are taken in
        order of first appearance.

    Returns
    -------
    (terms, factor_order): the terms sorted as a statistics package lists them, and the factor order.
    Raises InputError on a malformed or duplicated term.
    """
    tokens = [t.strip() for t in (spec.split(",") if isinstance(spec, str) else spec)]
    tokens = [t for t in tokens if t]
    if not tokens:
        raise InputError("no terms given: e.g. --terms \"A,B,D,A*D,B*D\"")
    order: list[str] = list(factors) if factors is not None else []
    for f in order:
        check_factor_name(f)
    raw: list[dict[str, int]] = []
    for tok in tokens:
        if tok in ("Intercept", "intercept", "1"):
            continue
        if tok.lower() in _SHORTHANDS:
            if not order:
                raise InputError(f"the shorthand {tok!r} needs the factor list (e.g. --factors A,B,C)")
            raw += [dict(t.powers) for t in standard_terms(tok.lower(), order)]
            continue
        exps: dict[str, int] = {}
        for part in tok.split("*"):
            part = part.strip()
            name, _, power = part.partition("^")
            name = name.strip()
            try:
                e = int(power) if power else 1
            except ValueError:
                raise InputError(f"bad power in term {tok!r}: {power!r} is not an integer") from None
            if e < 1:
                raise InputError(f"bad power in term {tok!r}: must be ≥ 1")
            if not _NAME.match(name):
                raise InputError(f"bad term {tok!r}: {name!r} is not a factor name")
            if factors is not None and name not in factors and not allow_new:
                raise InputError(f"term {tok!r} uses {name!r}, which is not a factor (factors: {', '.join(order)})")
            check_factor_name(name)
            if name not in order:
                order.append(name)
            exps[name] = exps.get(name, 0) + e
        raw.append(exps)
    terms: list[Term] = []
    for exps in raw:
        t = _make(exps, order)
        if t in terms:
            raise InputError(f"term {t.name} is given twice")
        terms.append(t)
    if not terms:
        raise InputError("no terms besides the intercept: give at least one factor term")
    return sort_terms(terms, order), order


def model_matrix(terms: Sequence[Term], coded: Mapping[str, np.ndarray], *, intercept: bool = True) -> np.ndarray:
    """Model matrix in coded units, shape (n_runs, len(terms) + intercept); intercept column first."""
    n = len(np.asarray(next(iter(coded.values()))))
    cols = ([np.ones(n)] if intercept else []) + [t.column(coded, n) for t in terms]
    return np.column_stack(cols) if cols else np.empty((n, 0))
