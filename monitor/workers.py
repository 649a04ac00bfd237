"""The daemon's analysis processes: spawned, warmed up, and fed through one duplex pipe per analysis thread.

Each analysis thread of the daemon owns a *slot*: a pipe to one worker process (slot i → process i mod N).
`WorkerPool.run(slot, fn, *args)` sends the call down the pipe and waits for its answer, in the calling
thread; a process serves the pipes of its slots in the order their calls arrive (two slots per process
keep it busy while one thread publishes the previous result).

Why not `concurrent.futures.ProcessPoolExecutor`: every call goes through its manager thread and its
queue-feeder thread (a selector built per wait, wake-up pipes, futures), all in the daemon's process,
whose GIL the ingest needs. Sampled with ``py-spy --gil`` during a replay, that machinery held 63 % of
the daemon process's GIL time. Here a call is one pickle and one ``send`` in the calling thread, and one
``recv``. And a process that dies costs only its own slots: the executor broke as a whole.

A process that dies (killed, out of memory, a crash in native code), or hangs over a call longer than
``call_timeout_s`` (then it is killed), makes `run` raise `WorkerLost` for the calls it held; the first
slot to notice starts a new process for that slot group (warmed up like the first), calls ``on_restart``
once, and later calls go to the new process.
"""
from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from multiprocessing.connection import wait
from typing import Any, Callable

from simulator.errors import BearingMonitorError


class WorkerLost(BearingMonitorError):
    """The analysis process died while it held this call (the call's result is lost)."""


def _serve(conns: list, initializer: Callable | None, initargs: tuple) -> None:
    """A worker process: warm up, say ready on every pipe, then answer calls until every pipe closes."""
    # Ctrl-C reaches the whole process group: the daemon handles it and ends its workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)
    for c in conns:
        c.send(("ready", os.getpid()))
    while conns:
        for c in wait(conns):
            try:
                fn, args = c.recv()
            except (EOFError, OSError):  # the daemon is gone (or dropped this pipe)
                conns.remove(c)
                continue
            try:
                answer = ("ok", fn(*args))
            except BaseException as exc:  # the caller gets it raised, as a pool's future would
                answer = ("err", exc)
            try:
                c.send(answer)
            except (EOFError, OSError):
                conns.remove(c)
            except Exception as exc:  # an exception or result that does not pickle: say what it was
                c.send(("err", RuntimeError(f"analysis result could not be sent back: {exc!r}")))


class _Process:
    """One worker process and the daemon's ends of its slots' pipes.

    The pipes are never closed explicitly: another analysis thread may be about to use one, and a closed
    descriptor number can be reused by the next pipe opened. They close when the last reference goes; a
    thread that uses one of a dead process gets EOF.
    """

    def __init__(self, ctx, n_slots: int, initializer, initargs) -> None:
        ours, theirs = zip(*(ctx.Pipe(duplex=True) for _ in range(n_slots)))
        self.conns = list(ours)
        # spawn, not fork: forking a process that runs zenoh's threads can inherit a held lock.
        self.process = ctx.Process(target=_serve, args=(list(theirs), initializer, initargs), daemon=True,
                                   name="bearing-monitor-analysis")
        self.process.start()
        for c in theirs:
            c.close()  # the child has its own copies

    def wait_ready(self, deadline: float) -> None:
        """Wait for the process's warm-up (fail fast: a process that cannot warm up is a start-up error)."""
        for c in self.conns:
            ready = c.poll(max(0.0, deadline - time.monotonic()))
            try:
                if ready:
                    c.recv()
            except (EOFError, OSError):
                ready = False
            if not ready:
                self.end(0.0)
                raise BearingMonitorError(f"analysis process did not start in time (exit code "
                                          f"{self.process.exitcode})")

    def end(self, timeout_s: float) -> None:
        """Terminate the process (the calls it holds get EOF) and reap it."""
        if self.process.is_alive():
            self.process.terminate()
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(1.0)


class WorkerPool:
    """``processes`` spawned worker processes with ``slots`` pipes in all (slot i → process i mod N).

    Parameters
    ----------
    processes : int, ≥ 1
    slots : int, ≥ processes — one per thread that will call `run`.
    initializer, initargs : run in each process before it takes a call (the daemon's warm-up).
    on_restart : called (with the dead process's exit code) once each time a dead process is replaced.
    start_timeout_s : how long a process may take to start and warm up.
    call_timeout_s : a call that takes longer is lost: its process is killed and replaced (a hung analysis
        would otherwise hold its process, and every slot of it, for good). None: no limit.
    """

    def __init__(self, processes: int, slots: int, *, initializer: Callable | None = None, initargs: tuple = (),
                 on_restart: Callable[[Any], None] | None = None, start_timeout_s: float = 60.0,
                 call_timeout_s: float | None = None) -> None:
        if not 1 <= processes <= slots:
            raise ValueError(f"need 1 <= processes <= slots, got {processes} and {slots}")
        self._ctx = multiprocessing.get_context("spawn")
        self._initializer, self._initargs, self._start_timeout_s = initializer, initargs, start_timeout_s
        self._on_restart = on_restart
        self._call_timeout_s = call_timeout_s
        self._slot_of = [(i % processes, i // processes) for i in range(slots)]  # slot → (process, its pipe)
        self._n_slots = [sum(1 for p, _ in self._slot_of if p == k) for k in range(processes)]
        self._locks = [threading.Lock() for _ in range(processes)]
        # A replacement that fails to start (its warm-up raises, say) is retried with back-off, not on
        # every window: (time of the next attempt, current back-off in s) per process.
        self._retry = [(0.0, 0.0)] * processes
        self._closed = False
        self._procs: list[_Process] = []
        try:  # all start at once, then warm up side by side
            self._procs = [self._spawn(k) for k in range(processes)]
            deadline = time.monotonic() + start_timeout_s
            for p in self._procs:
                p.wait_ready(deadline)
        except BaseException:
            self.close()
            raise

    def _spawn(self, k: int) -> _Process:
        return _Process(self._ctx, self._n_slots[k], self._initializer, self._initargs)

    def pids(self) -> list[int]:
        """The worker processes' ids (status, tests)."""
        return [p.process.pid for p in self._procs]

    def run(self, slot: int, fn: Callable, *args: Any) -> Any:
        """``fn(*args)`` in the slot's process; its result, or its exception raised here. `WorkerLost` if
        the process died during the call (it is replaced before this returns); a process found dead before
        the call is replaced first, and the call goes to its successor."""
        k, j = self._slot_of[slot]
        proc = self._procs[k]
        if not proc.process.is_alive():  # died while idle (or its replacement failed): no window lost to it
            self._replace(k, proc)
            proc = self._procs[k]
        try:
            conn = proc.conns[j]
            conn.send((fn, args))
            if self._call_timeout_s is not None and not conn.poll(self._call_timeout_s):
                self._replace(k, proc)
                raise WorkerLost(f"the analysis process took more than {self._call_timeout_s:g} s over this "
                                 f"window: killed and replaced")
            tag, value = conn.recv()
        except (EOFError, OSError):
            self._replace(k, proc)
            raise WorkerLost("the analysis process died while analysing this window") from None
        if tag == "err":
            raise value
        return value

    def _replace(self, k: int, dead: _Process) -> None:
        """Start a process in place of ``dead`` (once, whichever of its slots asks first); if the new one
        cannot start, raise, and let the next attempt wait 1, 2, 4 … 60 s."""
        with self._locks[k]:
            if self._procs[k] is not dead or self._closed:  # another slot of it did it already, or stopping
                return
            dead.end(1.0)
            at, backoff = self._retry[k]
            if time.monotonic() < at:
                raise WorkerLost(f"no analysis process: restarting it failed, next attempt in "
                                 f"{at - time.monotonic():.0f} s")
            new = self._spawn(k)
            try:
                new.wait_ready(time.monotonic() + self._start_timeout_s)
            except BearingMonitorError:
                backoff = min(60.0, max(1.0, 2 * backoff))
                self._retry[k] = (time.monotonic() + backoff, backoff)
                raise
            self._retry[k] = (0.0, 0.0)
            self._procs[k] = new
            if self._closed:  # close() ran during the start: this one must not outlive it
                new.end(1.0)
        if self._on_restart is not None:
            self._on_restart(dead.process.exitcode)

    def close(self, timeout_s: float = 0.5) -> None:
        """End every process (idempotent), within ``timeout_s`` in all before they are killed."""
        self._closed = True
        for p in list(self._procs):
            if p.process.is_alive():
                p.process.terminate()
        deadline = time.monotonic() + timeout_s
        for p in list(self._procs):
            p.end(max(0.0, deadline - time.monotonic()))
