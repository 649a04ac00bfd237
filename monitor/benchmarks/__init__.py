"""Benchmark suites behind `bearing-monitor bench` (never timed tests: DESIGN.md targets as ratios).

A suite is a module of this package with ``NAME`` (str) and ``run(progress) -> dict[str, float]``;
``progress(msg)`` prints a line for people on stderr. Each figure's key is the name DESIGN.md or the issue
uses (``diagnosis_vs_plain_envelope``, ``rig_realtime_factor``, ...); a ratio is measured within one run.

Beside the cli at the top: may import every room (a benchmark drives the code as the commands do); only the
cli (``bench``) imports it. Checked by tests/test_architecture.py.
"""
from __future__ import annotations

# Suites in the order they run; each module is imported only when it runs.
SUITES = [
    "monitor.benchmarks.diagnosis",
    "monitor.benchmarks.fusion",
    "monitor.benchmarks.rig",
    "monitor.benchmarks.streaming",
]
