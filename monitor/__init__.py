"""The service and the analysis of bearing-monitor, one subpackage (room) per role.

==============  ===============================================================================================
``dsp/``        signal processing as pure array functions, and the `Block` type
``analysis/``   one window of one channel → one `Diagnosis`: envelope diagnosis, fusion, order domain, pipeline
``condition/``  each bearing over time: fault alerts, limits per operating state, trends, sensor health
``io/``         files: readers by file format, MCAP recording / reading / salvage
``transports/`` zenoh, CAN, virtual, MCAP replay behind one interface (and zenoh's TLS / access control)
``gateway/``    the daemon, its analysis processes, config, state file, systemd, live page, the rig publisher
``report/``     figures and HTML reports for people, the rig studies
``cli/``        the ``bearing-monitor`` command, one module per sub-command
``benchmarks/`` ``bearing-monitor bench``
``samples/``    the CWRU excerpts shipped with the package
``keys.py``     zenoh key expressions, built and parsed in one place      } the shared vocabulary, at the top
``wire.py``     the raw-block wire format (zenoh, MCAP, CAN-FD)          } as python-can keeps its core there
==============  ===============================================================================================

Which room may import which, besides `simulator` (each room's ``__init__`` says it; tests/test_architecture.py
checks it against its table, `MAY_IMPORT`):

==============  ===============================================================================================
``dsp``         nothing else of ours (and `models` builds on it: DESIGN.md's direction)
``keys, wire``  dsp
``condition``   dsp, keys/wire
``analysis``    dsp, models, condition — never the gateway, io, transports or report
``io``          dsp, keys/wire — a reader never imports the daemon
``transports``  keys/wire, io
``gateway``     dsp, keys/wire, condition, analysis, io, transports
``report``      dsp, keys/wire, condition, analysis, io
``cli``         any room; ``benchmarks`` too; no other room imports these two
==============  ===============================================================================================

Kept free of imports of ours on purpose: `models` imports `monitor.dsp`, which runs this file first, and the
rest of `monitor` sits above `models` in the import direction (DESIGN.md).
"""


def lazy_exports(package: str, exports: dict[str, tuple[str, ...]]):
    """``__getattr__`` and ``__dir__`` (PEP 562) for a room that exports its modules' names without importing
    them: ``from monitor.analysis import analyse_window`` imports `monitor.analysis.pipeline` then, and importing
    one module of a room never imports the others (the CLI's start-up stays as cheap as before).

    ``exports``: module of ``package`` → the names it defines that the room exports."""
    where = {name: module for module, names in exports.items() for name in names}

    def __getattr__(name: str):
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        import importlib
        import sys

        value = getattr(importlib.import_module(f"{package}.{where[name]}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        import sys

        return sorted(set(vars(sys.modules[package])) | set(where))

    return __getattr__, __dir__
