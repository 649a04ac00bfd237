"""The `bearing-monitor` command line: one entry point, a sub-command per module of this package.

Each command module defines ``add_parser(subparsers)`` and keeps its heavy imports inside the function
that runs it, so ``bearing-monitor freqs`` does not pay for zenoh, numba or scikit-learn.
Conventions: results on stdout (one JSON object with ``--json``, text for people otherwise); errors on
stderr as one line and exit status 2 for bad input; never a traceback for anything a user can cause.

The top of the building: may import every room of `monitor`, `models` and `simulator`; only the benchmarks
import it back (to run ``replay`` as the command does). Checked by tests/test_architecture.py.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from simulator.errors import BearingMonitorError

# Sub-command modules in the order `--help` lists them: analysis, models, service, tools.
COMMAND_MODULES = [
    "monitor.cli.freqs",
    "monitor.cli.diagnose",
    "monitor.cli.validate",
    "monitor.cli.report",
    "monitor.cli.trend",
    "monitor.cli.simulate",
    "monitor.cli.rsm",
    "monitor.cli.train",
    "monitor.cli.evaluate",
    "monitor.cli.run",
    "monitor.cli.rig",
    "monitor.cli.alerts",
    "monitor.cli.status",
    "monitor.cli.state",
    "monitor.cli.replay",
    "monitor.cli.router",
    "monitor.cli.bench",
    "monitor.cli.demo",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bearing-monitor",
        description="Condition monitoring of rolling-element bearings.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BearingMonitorError as exc:
        print(f"bearing-monitor {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `bearing-monitor ... | head`
        return 0
    finally:
        _freeze_for_exit()


def _freeze_for_exit() -> None:
    """In the command-line process itself (``bearing-monitor`` or ``python -c``), move every object to
    gc's permanent generation once the command is done: the finalising interpreter then does not walk
    the whole numpy/scipy/scikit-learn/numba heap in its last collections. Measured with the analysis
    loaded: 0.6-0.8 s from return to exit, 0.05-0.1 s frozen; that is most of a daemon's SIGTERM-to-exit
    time. Exit still runs in full (threads joined, atexit hooks, module teardown): the command has closed
    its sessions, processes and files itself. Never inside another program (a test calling `main`)."""
    import gc
    from pathlib import Path

    if sys.argv and (sys.argv[0] == "-c" or Path(sys.argv[0]).name == "bearing-monitor"):
        gc.freeze()


if __name__ == "__main__":
    sys.exit(main())
