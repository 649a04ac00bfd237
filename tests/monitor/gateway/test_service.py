"""sd_notify over a real AF_UNIX datagram socket, and journald priority prefixes."""
import logging
import socket

from monitor.gateway.service import JournalFormatter, SystemdNotifier
from testkit import wait_for


def test_notify_reaches_the_socket(tmp_path):
    path = str(tmp_path / "notify.sock")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    server.settimeout(5)
    try:
        n = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "90000"})
        n.ready("watching 2 bearings")
        assert server.recv(1024).decode() == "READY=1\nSTATUS=watching 2 bearings"
        n.start_watchdog()
        assert server.recv(1024).decode() == "WATCHDOG=1"  # within 30 ms (a third of 90 ms)
        n.stopping()
        # Watchdog pings may interleave; STOPPING=1 must arrive.
        got = {server.recv(1024).decode() for _ in range(3)}
        assert "STOPPING=1" in got
        n.close()
    finally:
        server.close()


def test_watchdog_stops_when_unhealthy(tmp_path):
    path = str(tmp_path / "n.sock")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    server.setblocking(False)
    n = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "30000"})
    asked = []
    n.start_watchdog(healthy=lambda: asked.append(1) is None and False)
    assert wait_for(lambda: len(asked) >= 3)  # three watchdog periods, each asked and answered unhealthy
    n.close()
    try:
        server.recv(1024)
        raise AssertionError("a watchdog ping was sent although the loop reported itself unhealthy")
    except BlockingIOError:
        pass
    finally:
        server.close()


def test_without_notify_socket_is_a_no_op():
    n = SystemdNotifier({})
    assert not n.enabled
    n.ready()
    n.start_watchdog()
    n.close()


def test_journal_priorities():
    f = JournalFormatter(journal=True)
    rec = logging.LogRecord("x", logging.WARNING, __file__, 1, "disk full\nsecond line", None, None)
    assert f.format(rec) == "<4>disk full\n<4>second line"
    assert not JournalFormatter(journal=False).format(rec).startswith("<")


def test_stop_signal_is_set_by_its_signal_and_restored():
    """`StopSignal` (SIGTERM/SIGINT of the command-line loops): a handler that only stores a flag, never
    `threading.Event.set`, which deadlocks when the signal lands while the main thread is in
    ``Event.wait`` (a daemon that never stopped)."""
    import os
    import signal

    from monitor.gateway.service import StopSignal

    before = signal.getsignal(signal.SIGUSR1)
    stop = StopSignal().install((signal.SIGUSR1,))
    try:
        assert not stop.wait(0.01)
        os.kill(os.getpid(), signal.SIGUSR1)
        assert stop.wait(10.0) and stop.is_set()
    finally:
        stop.restore()
    assert signal.getsignal(signal.SIGUSR1) is before
