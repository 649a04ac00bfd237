"""Analyses for tests that run the daemon's analysis in worker processes: a spawned worker unpickles the
function by module name, so it must live in a module on sys.path (tests/, see conftest.py), not in a test
file (pytest imports those with --import-mode=importlib)."""
from __future__ import annotations

import numpy as np
from pydantic import BaseModel


class RmsDiagnosis(BaseModel):
    fault: str
    confidence: float
    severity: str
    severity_index: float = 0.0
    shaft_hz: float = 0.0
    evidence: list = []
    reason: str = ""


def rms_analyse(samples, fs, geometry, shaft_hz, *, provenance=None):
    """Deterministic stand-in: loud windows are 'outer_race', quiet ones 'healthy' (confidence from RMS)."""
    rms = float(np.sqrt(np.mean(samples ** 2)))
    if rms > 2.0:
        return RmsDiagnosis(fault="outer_race", confidence=min(0.999, 0.9 + rms / 100), severity="high",
                            severity_index=rms, shaft_hz=shaft_hz, reason=f"rms {rms:.3f}")
    return RmsDiagnosis(fault="healthy", confidence=0.95, severity="none", shaft_hz=shaft_hz, reason=f"rms {rms:.3f}")


# For tests/monitor/gateway/test_workers.py (monitor.gateway.workers.WorkerPool): plain functions a worker can import.
def pid_and_sum(values):
    """(the worker's pid, sum of values): which process answered, and that it computed."""
    import os

    return os.getpid(), float(np.sum(values))


def fail(message):
    raise ValueError(message)


def unpicklable_result():
    return lambda: None


def warm_up_that_fails():
    raise RuntimeError("no models here")


def slow(seconds):
    import time

    time.sleep(seconds)
    return seconds


def hang():
    import time

    time.sleep(3600)


def hang_deaf_to_sigterm(started):
    """A call stuck in code that ignores SIGTERM (as native code holding a signal mask would): only SIGKILL
    ends its process. Creates the file ``started`` once SIGTERM is ignored."""
    import signal
    import time
    from pathlib import Path

    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    Path(started).touch()
    time.sleep(3600)


def warm_up_unless(marker, attempts=None):
    """Warm-up that fails while the file ``marker`` exists (a replacement that cannot start); each warm-up
    (each process the pool starts) adds a line to the file ``attempts`` if given."""
    import os

    if attempts is not None:
        with open(attempts, "a") as f:
            f.write(f"{os.getpid()}\n")
    if os.path.exists(marker):
        raise RuntimeError(f"{marker} exists")


def where_from(*arrays):
    """For each array argument: (a copy of it, what holds its memory in the worker, writeable flag).
    Arrays sent through the slot's shared buffer are views of an ``mmap``; pickled ones are not."""
    out = []
    for a in arrays:
        base = a
        while isinstance(getattr(base, "base", None), np.ndarray):
            base = base.base
        holder = base.base.obj if isinstance(base.base, memoryview) else base.base
        out.append((np.array(a), type(holder).__name__ if holder is not None else "its own", a.flags.writeable))
    return out


def scale_in_place(a):
    """An analysis that (wrongly) writes into its input."""
    a *= 2.0
    return a
