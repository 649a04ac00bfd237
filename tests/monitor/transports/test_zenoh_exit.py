"""The zenoh transport's exit path (issue 16): when `shutdown` returns, no thread of ours is inside zenoh.

zenoh-python runs a Python callback on a thread of its own (``Thread-N (pyo3-closure)``) that inherits the
daemon flag of the thread that declared it and is never joined; one still waking up in native code while
the interpreter finalised aborted the process ("FATAL: exception not rethrown"). The transport hands zenoh
no Python callback: its own receiving threads take items off zenoh channels and are joined by `shutdown`.
The abort itself is a race (1 to 2 in 20 exits under load: ``make exit-stress`` counts it); what is
checked here is the deterministic part: which threads exist, and that they are gone after `shutdown`.
"""
from __future__ import annotations

import subprocess
import sys
import threading

from transport_helpers import free_port

from monitor.transports import make_transport


def _zenoh_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.is_alive() and ("pyo3-closure" in t.name or t.name.startswith("zenoh-rx"))]


def test_declared_from_a_daemon_thread_nothing_is_left_running_after_shutdown():
    ep = f"tcp/127.0.0.1:{free_port()}"
    got = {}

    def declare():  # as the daemon does: from its ingest thread, a daemon thread
        t = make_transport("zenoh", mode="peer", listen=[ep])
        t.subscribe("plant/s1/m/b/accel/x")
        t.declare_queryable("plant/s1/gw1/bearing-monitor/status", lambda: b'{"state": "running"}')
        t.declare_token("plant/s1/gw1/bearing-monitor/alive")
        got["t"] = t

    th = threading.Thread(target=declare, daemon=True)
    th.start()
    th.join()
    t = got["t"]
    with make_transport("zenoh", mode="client", connect=[ep]) as asker:
        assert asker.query("plant/s1/gw1/bearing-monitor/status", timeout=5.0) == [
            ("plant/s1/gw1/bearing-monitor/status", b'{"state": "running"}')]
        assert asker.alive("plant/s1/**/alive", timeout=5.0) == ["plant/s1/gw1/bearing-monitor/alive"]
    rx = _zenoh_threads()
    # One receiving thread of ours per subscriber and queryable, none of zenoh-python's callback threads.
    assert sorted(x.name for x in rx) == ["zenoh-rx plant/s1/gw1/bearing-monitor/status",
                                          "zenoh-rx plant/s1/m/b/accel/x"]
    t.shutdown()
    assert _zenoh_threads() == []
    t.shutdown()  # idempotent


def test_a_transport_left_open_is_closed_before_the_interpreter_finalises(tmp_path):
    """The ``atexit`` hook runs before finalisation: the process exits 0 (no hang on a non-daemon
    callback thread, no abort), with the transport's receiving threads joined by then."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    code = f"""
import atexit, threading
from monitor.transports import make_transport
holder = {{}}
# Registered before the transport's own hook, so it runs after it (atexit runs in reverse order).
atexit.register(lambda: print("left:", sorted(x.name for x in threading.enumerate()
                                              if x.name.startswith("zenoh-rx") and x.is_alive()), flush=True))
def declare():
    t = make_transport("zenoh", mode="peer", listen=["{ep}"])
    t.subscribe("plant/**")
    t.declare_queryable("plant/s1/gw1/bearing-monitor/status", lambda: b"{{}}")
    holder["t"] = t
th = threading.Thread(target=declare, daemon=True); th.start(); th.join()
print("open", holder["t"].closed, sorted(x.name for x in threading.enumerate() if x.name.startswith("zenoh-rx")),
      flush=True)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["open False ['zenoh-rx plant/**', 'zenoh-rx plant/s1/gw1/bearing-monitor/status']",
                                       "left: []"]
