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

Arrays travel through shared memory: each slot has a buffer (an anonymous ``memfd``, its descriptor
passed once down the slot's socket) into which `run` copies the numpy array arguments, and the worker
reads them in place, as read-only views. Through the pipe, a 200 KB window cost ~0.3 ms of CPU in the
daemon's process (pickling, and the kernel copying it through the socket's 64 KB buffer in pieces) and
~0.2 ms in the worker; through the buffer, ~20 µs and ~10 µs (measured with a spawned worker echoing
3000 windows). Only one call per slot is in flight, so a buffer is written only while its worker is
not reading it. An anonymous memfd has no name to leak: it is freed when the last process mapping it
ends, however it ends. Where ``os.memfd_create`` does not exist (not Linux), arrays are pickled.

A process that dies (killed, out of memory, a crash in native code), or hangs over a call longer than
``call_timeout_s`` (then it is killed), makes `run` raise `WorkerLost` for the calls it held; the first
slot to notice starts a new process for that slot group (warmed up like the first), calls ``on_restart``
once, and later calls go to the new process.
"""
from __future__ import annotations

import logging
import mmap
import multiprocessing
import os
import signal
import threading
import time
from multiprocessing.connection import wait
from multiprocessing.reduction import recv_handle, send_handle
from typing import Any, Callable

import numpy as np

from simulator.errors import BearingMonitorError

log = logging.getLogger("bearing_monitor.workers")

#: Whether arrays go through shared memory (`os.memfd_create` is Linux's; elsewhere they are pickled).
SHARED_ARRAYS = hasattr(os, "memfd_create")
#: A slot's first buffer; it grows (doubling) to fit the largest call (a 1 s window at 51.2 kHz: 400 KB).
_FIRST_BUFFER_BYTES = 1 << 20
_ALIGN = 64  # each array starts on a cache line (and at a multiple of every dtype's alignment)


class WorkerLost(BearingMonitorError):
    """The analysis process died while it held this call (the call's result is lost)."""


class _SharedArray:
    """Stands in a call's arguments for an array that was copied into the slot's buffer."""

    __slots__ = ("offset", "shape", "dtype")

    def __init__(self, offset: int, shape: tuple, dtype: str) -> None:
        self.offset, self.shape, self.dtype = offset, shape, dtype

    def view(self, buffer: mmap.mmap) -> np.ndarray:
        a = np.frombuffer(buffer, dtype=self.dtype, count=int(np.prod(self.shape)), offset=self.offset)
        a.flags.writeable = False  # the daemon's copy: an analysis that wrote to its input would fail here
        return a.reshape(self.shape)


class _SlotBuffer:
    """The daemon's side of one slot's shared buffer: an anonymous memfd mapped here, and its size."""

    def __init__(self, nbytes: int) -> None:
        self.nbytes = nbytes
        self.fd = os.memfd_create("bearing-monitor-window", os.MFD_CLOEXEC)
        try:
            os.ftruncate(self.fd, nbytes)
            self.map = mmap.mmap(self.fd, nbytes)
        except BaseException:
            os.close(self.fd)
            raise

    def close_fd(self) -> None:
        """Once the worker has its own descriptor (the mapping keeps the memory)."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _share_arrays(args: tuple, buffer: _SlotBuffer | None) -> tuple[tuple, _SlotBuffer | None]:
    """Copy ``args``' numeric numpy arrays into ``buffer`` (a new, larger one if they do not fit),
    replacing them by `_SharedArray`s. Returns the args to send and the buffer (new or the same)."""
    where, end = [], 0
    for a in args:
        if isinstance(a, np.ndarray) and a.dtype.kind in "biufc":
            where.append(end)
            end += -(-a.nbytes // _ALIGN) * _ALIGN
        else:
            where.append(None)
    if end == 0:
        return args, buffer
    if buffer is None or buffer.nbytes < end:
        buffer = _SlotBuffer(max(end, _FIRST_BUFFER_BYTES, 2 * buffer.nbytes if buffer else 0))
    out = []
    for a, offset in zip(args, where):
        if offset is None:
            out.append(a)
            continue
        np.frombuffer(buffer.map, dtype=a.dtype, count=a.size, offset=offset).reshape(a.shape)[...] = a
        out.append(_SharedArray(offset, a.shape, a.dtype.str))
    return tuple(out), buffer


def _serve(conns: list, initializer: Callable | None, initargs: tuple) -> None:
    """A worker process: warm up, say ready on every pipe, then answer calls until every pipe closes."""
    # Ctrl-C reaches the whole process group: the daemon handles it and ends its workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)
    for c in conns:
        c.send(("ready", os.getpid()))
    buffers: dict[Any, mmap.mmap] = {}  # pipe → its slot's shared buffer, mapped here
    while conns:
        for c in wait(conns):
            try:
                fn, args, new_buffer = c.recv()
            except (EOFError, OSError):  # the daemon is gone (or dropped this pipe)
                conns.remove(c)
                buffers.pop(c, None)
                continue
            if new_buffer:  # the daemon grew (or first made) the slot's buffer: its descriptor follows
                # Not caught: a process that cannot map its buffer ends, and the pool replaces it (a
                # pipe left without its buffer would fail every later window).
                fd = recv_handle(c)
                try:
                    buffers[c] = mmap.mmap(fd, new_buffer)  # the old one goes with its last view
                finally:
                    os.close(fd)
            try:
                args = tuple(a.view(buffers[c]) if isinstance(a, _SharedArray) else a for a in args)
                answer = ("ok", fn(*args))
            except BaseException as exc:  # the caller gets it raised, as a pool's future would
                answer = ("err", exc)
            try:
                c.send(answer)
            except (EOFError, OSError):
                conns.remove(c)
            except Exception as exc:  # an exception or result that does not pickle: say what it was
                c.send(("err", RuntimeError(f"analysis result could not be sent back: {exc!r}")))
            del args, answer  # no view of the buffer outlives its call


class _Process:
    """One worker process and the daemon's ends of its slots' pipes.

    The pipes are never closed explicitly: another analysis thread may be about to use one, and a closed
    descriptor number can be reused by the next pipe opened. They close when the last reference goes; a
    thread that uses one of a dead process gets EOF.
    """

    def __init__(self, ctx, n_slots: int, initializer, initargs) -> None:
        ours, theirs = zip(*(ctx.Pipe(duplex=True) for _ in range(n_slots)))
        self.conns = list(ours)
        # Each pipe's shared buffer, made at its first call with arrays; a new process gets new ones.
        self.buffers: list[_SlotBuffer | None] = [None] * n_slots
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
        self._share = SHARED_ARRAYS  # off for good if this system refuses a memfd (then arrays are pickled)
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
        old = buffer = proc.buffers[j]
        if self._share:
            try:
                args, buffer = _share_arrays(args, old)
            except OSError as exc:  # memfd_create or mmap refused (a seccomp filter, out of descriptors)
                self._share = False
                log.warning("no shared memory for the analysis windows (%s): pickling them instead", exc)
        try:
            conn = proc.conns[j]
            grown = buffer is not old  # a new (first or larger) buffer: its descriptor goes after the call
            conn.send((fn, args, buffer.nbytes if grown else 0))
            if grown:
                proc.buffers[j] = buffer
                try:
                    send_handle(conn, buffer.fd, proc.process.pid)
                finally:
                    buffer.close_fd()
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
