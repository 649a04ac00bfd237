"""Shared output helpers for the sub-commands: JSON for machines, aligned text for people."""
from __future__ import annotations

import json
import math
import sys
from typing import Any, Iterable, Sequence


def _clean(value: Any) -> Any:
    """Make a value JSON-safe: numpy scalars to Python, non-finite floats to None."""
    if hasattr(value, "item") and callable(value.item) and getattr(value, "ndim", 1) == 0:
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "tolist"):
        return _clean(value.tolist())
    return value


def print_json(obj: Any, *, file=None) -> None:
    """Print one JSON object on one line."""
    print(json.dumps(_clean(obj), separators=(",", ":")), file=file or sys.stdout, flush=True)


def table(rows: Iterable[Sequence[Any]], header: Sequence[str]) -> str:
    """Format rows as a left-aligned text table with a header rule."""
    cells = [[str(h) for h in header]] + [[_fmt(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
