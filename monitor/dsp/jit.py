"""Numba kernels compiled (or loaded from numba's disk cache) on first use, with a numpy fallback.

numba is a dependency, but it can still fail where the project runs: a read-only install with no writable
cache directory makes ``njit(cache=True)`` raise RuntimeError. Each kernel of the project therefore has a
numpy form that computes the same numbers, only slower, and `LazyKernel` is the one rule for choosing:
compile on the first call, and if that fails use the numpy form from then on.
"""
from __future__ import annotations

from typing import Any, Callable


class LazyKernel:
    """What ``compile()`` returns (a compiled function, or a namespace of several), built on the first
    `get`; False from then on if it raised. ``value`` is None until then (tests set it to False to take
    the numpy form)."""

    def __init__(self, compile: Callable[[], Any]) -> None:
        self._compile = compile
        self.value: Any = None

    def get(self) -> Any:
        if self.value is None:
            try:
                self.value = self._compile()
            except Exception:  # numba cannot compile or cache here: the callers take their numpy forms
                self.value = False
        return self.value
