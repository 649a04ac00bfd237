"""`bearing-monitor bench`: run the benchmark suites and print their figures (ratios measured in one run)."""
from __future__ import annotations

import argparse
import importlib
import platform
import sys
import time

from monitor.cli._output import print_json, table


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="performance figures against the DESIGN.md targets")
    p.add_argument("--only", action="append", default=None, help="run only this suite (repeatable)")
    p.add_argument("--json", action="store_true", help="print one JSON object of all figures")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from monitor.benchmarks import SUITES
    from simulator import InputError

    names = args.only or [s.rsplit(".", 1)[-1] for s in SUITES]
    unknown = set(names) - {s.rsplit(".", 1)[-1] for s in SUITES}
    if unknown:
        raise InputError(f"unknown suite(s) {sorted(unknown)}; known: {[s.rsplit('.', 1)[-1] for s in SUITES]}")
    figures: dict[str, float] = {}
    for module_name in SUITES:
        short = module_name.rsplit(".", 1)[-1]
        if short not in names:
            continue
        module = importlib.import_module(module_name)
        print(f"[bench] {module.NAME} ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        figures.update(module.run(lambda msg: print(f"[bench]   {msg}", file=sys.stderr, flush=True)))
        print(f"[bench] {module.NAME} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    figures["machine"] = f"{platform.machine()} {platform.python_implementation()} {platform.python_version()}"
    if args.json:
        print_json(figures)
    else:
        print(table([(k, v) for k, v in figures.items()], ["figure", "value"]))
    return 0
