"""`monitor.gateway.workers.WorkerPool`, the daemon's analysis processes, with real spawned processes: calls and
their errors come back to the caller, a process that dies is replaced (the call it held is lost, the next
ones are answered), a process that cannot warm up fails the start, close() ends them all."""
from __future__ import annotations

import os
import signal
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from monitor.gateway import workers
from monitor.gateway.workers import WorkerLost, WorkerPool
from simulator.errors import BearingMonitorError
from testkit import wait_for
from worker_analyses import (fail, hang, hang_deaf_to_sigterm, pid_and_sum, scale_in_place, slow, unpicklable_result,
                             warm_up_that_fails, warm_up_unless, where_from)


def _waiting_for_answers(threads) -> bool:
    """Each thread is blocked reading its call's answer from the pipe (`Connection._recv`): its call has
    been sent. The event the tests wait for instead of sleeping "long enough" for the threads to get there."""
    frames = sys._current_frames()
    return all(t.ident in frames and frames[t.ident].f_code.co_name == "_recv" for t in threads)


def _dead(pid: int) -> bool:
    """The process has ended (a zombie until its parent reaps it, or gone): a signal sent was delivered."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError):
        return True


def _in_thread(fn, *args):
    """Start ``fn(*args)`` in a thread; returns (thread, outcome list that gets its result or exception)."""
    outcome = []

    def target():
        try:
            outcome.append(fn(*args))
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            outcome.append(exc)

    t = threading.Thread(target=target, daemon=True)
    t.start()
    return t, outcome


def test_calls_errors_and_slots():
    pool = WorkerPool(2, 4)
    try:
        pids = pool.pids()
        assert len(set(pids)) == 2 and os.getpid() not in pids
        # slot i goes to process i mod 2, and each answers with its own computation
        for slot in range(4):
            pid, total = pool.run(slot, pid_and_sum, np.arange(10.0) + slot)
            assert pid == pids[slot % 2] and total == 45.0 + 10 * slot
        with pytest.raises(ValueError, match="bad window"):  # the worker's exception, raised here
            pool.run(1, fail, "bad window")
        with pytest.raises(RuntimeError, match="could not be sent back"):
            pool.run(2, unpicklable_result)
        assert pool.run(1, pid_and_sum, [1.0, 2.0])[1] == 3.0  # the process survives both
        # slots are used from threads at once (the daemon's analysis threads)
        out = {}
        threads = [threading.Thread(target=lambda s=s: out.__setitem__(s, pool.run(s, pid_and_sum, [s] * 1000)))
                   for s in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        assert {s: v[1] for s, v in out.items()} == {s: 1000.0 * s for s in range(4)}
    finally:
        pool.close()


@pytest.mark.skipif(not workers.SHARED_ARRAYS, reason="no os.memfd_create here: arrays are pickled")
def test_arrays_travel_through_the_slot_s_shared_buffer():
    """Numeric array arguments reach the worker as read-only views of the slot's shared buffer, equal to
    what was sent bit for bit (any dtype, shape or memory layout); the buffer grows past its first 1 MiB
    for a larger call and later calls of any size still read right."""
    rng = np.random.default_rng(7)
    window = rng.normal(size=25_600)  # a 1 s window of the rig channel
    block = rng.integers(-32768, 32767, size=(30, 64), dtype=np.int16)
    strided = rng.normal(size=(40, 30)).astype(np.float32)[::2, ::3]  # not contiguous
    pool = WorkerPool(1, 2)
    try:
        for slot in (0, 1):
            got = pool.run(slot, where_from, window, block, strided)
            for (copy, origin, writeable), sent in zip(got, (window, block, strided)):
                assert origin == "mmap" and not writeable
                assert copy.dtype == sent.dtype and copy.shape == sent.shape
                assert np.array_equal(copy, sent)
        big = rng.normal(size=300_000)  # 2.4 MB: a new, larger buffer, its descriptor sent first
        ((copy, origin, _),) = pool.run(0, where_from, big)
        assert origin == "mmap" and np.array_equal(copy, big)
        for a in (window[:100], big[::-1], window):  # smaller calls after the growth
            ((copy, _, _),) = pool.run(0, where_from, a)
            assert np.array_equal(copy, a)
    finally:
        pool.close()


def test_an_analysis_that_writes_into_its_window_is_told_so():
    """The daemon's copy of a window is not the worker's to change: writing into it raises (through the
    pipe, where arrays are pickled, it would silently change only the worker's copy)."""
    pool = WorkerPool(1, 1)
    try:
        if workers.SHARED_ARRAYS:
            with pytest.raises(ValueError, match="read-only"):
                pool.run(0, scale_in_place, np.ones(1000))
        assert pool.run(0, pid_and_sum, np.ones(1000))[1] == 1000.0  # the process goes on
    finally:
        pool.close()


@pytest.mark.skipif(not workers.SHARED_ARRAYS, reason="no os.memfd_create here: arrays are pickled")
def test_a_system_that_refuses_shared_memory_gets_pickled_arrays(monkeypatch, caplog):
    """memfd_create refused (a seccomp filter, no descriptors left): said once, and the calls go on
    pickled. Before, the OSError read as a dead worker: a process replaced on every window."""
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "memfd_create", refuse)
    restarts = []
    pool = WorkerPool(1, 1, on_restart=restarts.append)
    try:
        a = np.arange(50_000.0)
        for _ in range(3):
            ((copy, origin, _),) = pool.run(0, where_from, a)
            assert origin != "mmap" and np.array_equal(copy, a)
        assert restarts == []
        assert sum("no shared memory" in r.getMessage() for r in caplog.records) == 1
    finally:
        pool.close()


def test_without_shared_memory_arrays_are_pickled(monkeypatch):
    monkeypatch.setattr(workers, "SHARED_ARRAYS", False)
    pool = WorkerPool(1, 1)
    try:
        a = np.arange(50_000.0)
        ((copy, origin, _),) = pool.run(0, where_from, a)
        assert origin != "mmap" and np.array_equal(copy, a)
    finally:
        pool.close()


def test_a_dead_process_is_replaced_once_and_the_other_goes_on():
    """Both slots of a process hold a call when it is killed: both calls are lost (WorkerLost), one new
    process replaces it, later calls on either slot go to it; the other process is untouched."""
    restarts = []
    pool = WorkerPool(2, 4, on_restart=restarts.append)
    try:
        first, second = pool.pids()
        calls = [_in_thread(pool.run, s, hang) for s in (0, 2)]  # slots 0 and 2: process 0
        # both calls sent (one running, one waiting in its pipe) before the kill: a call sent after it
        # would find the process dead and go to its successor
        assert wait_for(lambda: _waiting_for_answers([t for t, _ in calls]), 30)
        os.kill(first, signal.SIGKILL)
        for t, _ in calls:
            t.join(30)
        assert [type(out[0]) for _, out in calls] == [WorkerLost, WorkerLost] and restarts == [-signal.SIGKILL]
        new = pool.pids()[0]
        assert new not in (first, second) and pool.pids()[1] == second
        assert pool.run(0, pid_and_sum, [2.0]) == (new, 2.0)
        assert pool.run(2, pid_and_sum, [3.0]) == (new, 3.0)
        assert pool.run(2, pid_and_sum, np.full(30_000, 0.5)) == (new, 15_000.0)  # its own new buffer
        assert pool.run(1, pid_and_sum, [4.0]) == (second, 4.0)
    finally:
        pool.close()


def test_a_hung_call_is_cut_off_and_its_process_replaced():
    """An analysis that never returns (a hang in native code): after ``call_timeout_s`` the call is lost,
    the process killed and replaced; without it the slot, and every slot of that process, hung for good."""
    restarts = []
    pool = WorkerPool(1, 2, on_restart=restarts.append, call_timeout_s=3.0)
    try:
        (old,) = pool.pids()
        # a call inside its limit is answered (0.3 s of the 3 s: room for a loaded machine's scheduling)
        assert pool.run(0, slow, 0.3) == 0.3 and restarts == []
        call, outcome = _in_thread(pool.run, 0, hang)
        call.join(60)  # the hang is an hour: at this deadline only a call that was cut off has returned
        assert not call.is_alive() and isinstance(outcome[0], WorkerLost) and "more than 3 s" in str(outcome[0])
        assert restarts == [-signal.SIGTERM] and pool.pids() != [old]
        assert pool.run(1, pid_and_sum, [5.0]) == (pool.pids()[0], 5.0)  # the other slot works again
    finally:
        pool.close()


def test_a_replacement_that_cannot_start_is_retried_with_back_off(tmp_path):
    """The process dies and its replacement cannot warm up: that call fails, the next ones fail at once
    (no new process per window) until the back-off has passed, then a replacement starts and answers."""
    marker, attempts = tmp_path / "broken", tmp_path / "warm-ups"
    restarts = []
    pool = WorkerPool(1, 1, initializer=warm_up_unless, initargs=(str(marker), str(attempts)),
                      on_restart=restarts.append)

    def warm_ups():  # processes started so far, each one warm-up
        return len(attempts.read_text().splitlines())

    try:
        marker.touch()
        (pid,) = pool.pids()
        os.kill(pid, signal.SIGKILL)
        assert wait_for(lambda: _dead(pid), 30)
        with pytest.raises(BearingMonitorError, match="did not start"):  # found dead: the restart fails
            pool.run(0, pid_and_sum, [1.0])
        assert warm_ups() == 2  # the first process and the replacement that failed
        for _ in range(3):  # during the back-off: refused at once, no new process per window
            with pytest.raises(WorkerLost, match="next attempt"):
                pool.run(0, pid_and_sum, [1.0])
        assert warm_ups() == 2 and restarts == []
        marker.unlink()

        def answered():  # refused until the first back-off (1 s) has passed, then replaced and answered
            try:
                return pool.run(0, pid_and_sum, [1.0])[1] == 1.0
            except WorkerLost:
                return False

        assert wait_for(answered, 30)
        assert warm_ups() == 3 and len(restarts) == 1  # one replacement, started on the first call after it
    finally:
        pool.close()


def test_a_process_that_cannot_warm_up_fails_the_start():
    with pytest.raises(BearingMonitorError, match="did not start"):
        WorkerPool(1, 2, initializer=warm_up_that_fails, start_timeout_s=30)


def test_close_ends_every_process_even_one_stuck_in_a_call(tmp_path):
    """close() does not wait for a call to finish: an idle process ends on SIGTERM, one stuck in a call that
    ignores SIGTERM is killed when close's time is up, and both are reaped; the stuck call is lost."""
    pool = WorkerPool(2, 2)
    pids = pool.pids()
    started = tmp_path / "started"
    try:
        call, outcome = _in_thread(pool.run, 0, hang_deaf_to_sigterm, str(started))
        assert wait_for(started.exists, 30)
        closing, _ = _in_thread(pool.close)
        closing.join(60)  # the call would hold its process for an hour: close has returned only if it killed it
        call.join(30)
        assert not closing.is_alive() and not call.is_alive() and isinstance(outcome[0], WorkerLost)
        for pid in pids:
            with pytest.raises(ProcessLookupError):  # reaped, not a zombie
                os.kill(pid, 0)
        pool.close()  # idempotent
    finally:  # if close failed to: the interpreter's exit would wait an hour on a SIGTERM-deaf child
        for pid in pids:
            if not _dead(pid):
                os.kill(pid, signal.SIGKILL)
