"""Running as a service: systemd readiness/watchdog notifications and journald-friendly logging.

`Type=notify` needs only datagrams to ``$NOTIFY_SOCKET`` (sd_notify(3)): ``READY=1`` once serving,
``WATCHDOG=1`` at least every ``$WATCHDOG_USEC`` (we send at a third of it), ``STOPPING=1`` on shutdown,
``STATUS=...`` for `systemctl status`. Without ``NOTIFY_SOCKET`` every call is a no-op, so the daemon runs
the same by hand. Logs go to stderr; when ``$JOURNAL_STREAM`` is set (stderr is journald's stream) each line
carries a ``<N>`` syslog priority prefix that journald maps to the entry's priority (sd-daemon(3)).
"""
from __future__ import annotations

import logging
import os
import signal
import socket
import sys
import threading
import time

#: How often `StopSignal.wait` looks at its flag: the latency of a SIGTERM/SIGINT stop.
_STOP_POLL_S = 0.05


class StopSignal:
    """Set by SIGTERM/SIGINT (`install`): what the command-line loops wait on, in the main thread.

    Not a `threading.Event`: ``Event.wait`` holds the event's lock while it wakes up, and a signal
    handler runs in the main thread between two bytecodes, so a handler calling ``Event.set`` there
    waits for a lock its own thread holds, for ever (issue 16: a daemon that never ended after SIGTERM;
    the stack showed ``on_signal -> Event.set`` inside ``Event.wait``). A handler here only stores a
    flag, and `wait` sleeps in slices of `_STOP_POLL_S` (50 ms) until it is set.
    Duck-compatible with the ``stop`` event `monitor.gateway.rigsource.publish_rig` takes.
    """

    def __init__(self) -> None:
        self._set = False
        self._old: dict = {}

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float | None = None) -> bool:
        """Sleep until set or ``timeout`` s (None: no limit) have passed; True if set."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._set:
            remaining = _STOP_POLL_S if deadline is None else deadline - time.monotonic()
            if remaining <= 0:
                break
            time.sleep(min(_STOP_POLL_S, remaining))
        return self._set

    def install(self, signals=(signal.SIGTERM, signal.SIGINT)) -> "StopSignal":
        """Set this on each of ``signals`` (main thread only); `restore` puts the old handlers back."""
        for s in signals:
            self._old[s] = signal.signal(s, lambda *_: self.set())
        return self

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()


class SystemdNotifier:
    """Sends sd_notify messages; a no-op when not started by systemd with ``Type=notify``."""

    def __init__(self, environ: dict[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        self.address = env.get("NOTIFY_SOCKET") or None
        usec = env.get("WATCHDOG_USEC")
        self.watchdog_interval_s = int(usec) / 1e6 / 3 if usec and usec.isdigit() and int(usec) > 0 else None
        self._sock: socket.socket | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def notify(self, message: str) -> None:
        if not self.address:
            return
        if self._sock is None:
            # Non-blocking: if systemd stops reading, a notification is lost, the daemon never stalls.
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC | socket.SOCK_NONBLOCK)
        # A leading '@' names a socket in the abstract namespace (sd_notify(3)).
        addr = "\0" + self.address[1:] if self.address.startswith("@") else self.address
        try:
            self._sock.sendto(message.encode(), addr)
        except OSError as exc:  # systemd gone: nothing to tell, nothing to die of
            logging.getLogger("bearing_monitor.service").debug("sd_notify failed: %s", exc)

    def ready(self, status: str = "") -> None:
        self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def status(self, status: str) -> None:
        self.notify(f"STATUS={status}")

    def stopping(self) -> None:
        self.notify("STOPPING=1")

    def start_watchdog(self, healthy=lambda: True) -> None:
        """Ping the watchdog from a daemon thread while ``healthy()`` is true (a hung loop stops the pings)."""
        if not (self.enabled and self.watchdog_interval_s):
            return

        def loop() -> None:
            while not self._stop.wait(self.watchdog_interval_s):
                if healthy():
                    self.notify("WATCHDOG=1")

        self._thread = threading.Thread(target=loop, name="sd-watchdog", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._sock is not None:
            self._sock.close()
            self._sock = None


_PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3, logging.CRITICAL: 2}


class JournalFormatter(logging.Formatter):
    """``<N>message`` for journald (which adds its own timestamp), or a timestamped line for a terminal."""

    def __init__(self, journal: bool) -> None:
        super().__init__("%(message)s" if journal else "%(asctime)s %(levelname)-7s %(name)s: %(message)s")
        self.journal = journal

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        if not self.journal:
            return text
        prio = _PRIORITY.get(record.levelno, 6)
        return "\n".join(f"<{prio}>{line}" for line in text.splitlines() or [""])


def setup_logging(level: str | int = "INFO", environ: dict[str, str] | None = None) -> None:
    """Log to stderr, in journald's format when stderr is connected to the journal."""
    env = os.environ if environ is None else environ
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JournalFormatter(journal=bool(env.get("JOURNAL_STREAM"))))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level if isinstance(level, int) else level.upper())
