"""Exit-path stress (`make exit-stress`, not part of `make test`): every command that opens a zenoh session,
started and stopped many times on a loaded machine, and how each process ended.

Issue 16: ``replay --publish`` finished its work and then died with SIGABRT ("FATAL: exception not
rethrown", exit -6) in 1 to 2 of 20 runs when two replays ran side by side with an ``alerts`` subscriber
listening: a thread inside zenoh's native code while the interpreter finalised (monitor.transports.zenohbus
says why and how it is closed now). An abort at exit is rare and load-dependent, so one run proves
nothing; this runs the exit path ``EXIT_STRESS_ROUNDS`` times (default 15) under load and counts.

Processes (real ones, loopback only):

* for the whole run: an ``alerts`` subscriber that the replays publish to, and a gateway daemon (``run
  --config``, analysis in its own threads) for ``status`` to ask and the rotating ``rig`` to feed;
* each round, side by side: two ``replay RECORDING --publish`` (default analysis processes: one per core;
  the load, as in the issue's reproduction), a ``status`` asking the gateway, and one of ``run --embedded
  --duration``, ``run --config`` ended by SIGTERM, ``rig --duration``, ``alerts --current --duration``,
  ``router --duration`` in turn;
* at the end the gateway and the subscriber get SIGTERM.

The load is that of the reproduction on purpose: with a rig and an analysing gateway on top (tried
first), every process ran ~4 times slower and the old code's abort did not show in 30 replays.

Every process must exit 0. Exit status 1 if any aborted (SIGABRT, or "exception not rethrown" on its
stderr) or failed otherwise; the report (JSON) goes to the work directory it prints.

    make exit-stress                        # 20 rounds: 40 replay --publish exits, 83 exits in all
                                            # (4.3 min on the 2-core machine, 12-13 min when shared at load ~8)
    make exit-stress EXIT_STRESS_ROUNDS=40
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = [sys.executable, "-c", "import sys; from monitor.cli import main; sys.exit(main(sys.argv[1:]))"]
SITE = "stress"
ABORT_TEXT = "exception not rethrown"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ep(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def gateway_toml(tmp: Path, name: str, port: int, extra: bool = False) -> Path:
    """A gateway of two rig bearings (and ``extra``, the channel the rotating ``rig`` runs feed)."""
    from monitor.gateway.config import config_toml

    bearings = [{"id": b, "machine": "rig", "geometry": "kankar2011", "axes": ["x"], "fs_hz": 25600,
                 "speed": {"source": "fixed", "rpm": 1800 if b == "extra" else 5000}}
                for b in ("spalled", "healthy") + (("extra",) if extra else ())]
    p = tmp / f"{name}.toml"
    p.write_text(config_toml({"gateway": {"site": SITE, "id": name},
                              "transport": {"kind": "zenoh", "zenoh": {"mode": "peer", "listen": [ep(port)]}},
                              "bearings": bearings, "windows": {"length_s": 1.0, "overlap": 0.5},
                              "recording": {"directory": str(tmp / name)}}))
    return p


class Runs:
    """Started processes, their logs, and how each one ended."""

    def __init__(self, tmp: Path) -> None:
        self.tmp, self.n, self.ended = tmp, 0, []

    def start(self, name: str, args: list[str]) -> tuple[str, subprocess.Popen, Path]:
        self.n += 1
        log = self.tmp / "logs" / f"{self.n:04d}-{name}.log"
        log.parent.mkdir(exist_ok=True)
        with open(log, "wb") as f:
            p = subprocess.Popen(BIN + args, cwd=self.tmp, stdout=f, stderr=subprocess.STDOUT)
        return name, p, log

    def finish(self, run: tuple[str, subprocess.Popen, Path], timeout: float = 120.0) -> dict:
        name, p, log = run
        try:
            rc = p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            rc = p.wait()
            rc = "hung"
        text = log.read_text(errors="replace")
        aborted = rc in (-signal.SIGABRT, 128 + signal.SIGABRT) or ABORT_TEXT in text
        out = {"command": name, "exit": rc, "aborted": aborted, "log": str(log),
               "tail": text.strip().splitlines()[-3:] if rc != 0 else []}
        self.ended.append(out)
        return out

    def stop(self, run, sig=signal.SIGTERM) -> dict:
        run[1].send_signal(sig)
        return self.finish(run, timeout=30.0)


def wait_for(path: Path, text: str, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        time.sleep(0.1)
    return False


def main() -> int:
    rounds = int(os.environ.get("EXIT_STRESS_ROUNDS", "20"))
    tmp = Path(tempfile.mkdtemp(prefix="bearing-monitor-exit-stress-"))
    print(f"exit stress: {rounds} rounds, work directory {tmp}", flush=True)
    runs = Runs(tmp)
    t_start = time.monotonic()

    # The recording every replay plays: the embedded default for 4 s (itself one `run` exit).
    first = runs.finish(runs.start("run --embedded", ["run", "--embedded", "--duration", "4", "--quiet",
                                                      "--endpoint", ep(free_port()), "--live-port", "-1",
                                                      "--recordings", str(tmp / "recording")]))
    if first["exit"] != 0 or not list((tmp / "recording").glob("*.mcap")):
        print(f"exit stress: could not record the replay input: {first}", file=sys.stderr)
        return 1

    sub_port, gw_port = free_port(), free_port()
    background = [runs.start("alerts", ["alerts", "--listen", ep(sub_port), "--connect", ep(free_port())])]
    gw = runs.start("run --config", ["run", "--config", str(gateway_toml(tmp, "gw", gw_port, extra=True)),
                                         "--quiet"])
    background.append(gw)
    if not wait_for(gw[2], "ingesting", 60.0):
        print("exit stress: the gateway daemon did not start", file=sys.stderr)

    rotating = ["run --embedded", "run --config +SIGTERM", "rig", "alerts", "router"]
    for i in range(rounds):
        this = [runs.start("replay --publish", ["replay", str(tmp / "recording"), "--publish", "--connect",
                                                ep(sub_port), "--quiet"]) for _ in range(2)]
        this.append(runs.start("status", ["status", "--connect", ep(gw_port), "--json", "--timeout", "5"]))
        kind = rotating[i % len(rotating)]
        sigterm = None
        if kind == "run --embedded":
            this.append(runs.start(kind, ["run", "--embedded", "--duration", "3", "--quiet", "--endpoint",
                                          ep(free_port()), "--live-port", "-1", "--recordings",
                                          str(tmp / f"embedded{i}")]))
        elif kind == "run --config +SIGTERM":
            sigterm = runs.start(kind, ["run", "--config", str(gateway_toml(tmp, f"gw{i}", free_port())),
                                        "--quiet"])
        elif kind == "rig":
            this.append(runs.start(kind, ["rig", "--connect", ep(gw_port), "--site", SITE, "--bearing-id",
                                          "extra", "--defect", "outer", "--rpm", "1800", "--axes", "x",
                                          "--duration", "2"]))
        elif kind == "alerts":
            this.append(runs.start(kind, ["alerts", "--connect", ep(gw_port), "--current", "--duration", "2"]))
        else:
            this.append(runs.start(kind, ["router", "--listen", ep(free_port()), "--duration", "2"]))
        if sigterm is not None:
            wait_for(sigterm[2], "ingesting", 60.0)
            time.sleep(1.0)
            runs.stop(sigterm)
        for r in this:
            runs.finish(r)
        bad = [e for e in runs.ended if e["exit"] != 0]
        print(f"round {i + 1}/{rounds}: {len(runs.ended)} exits, {sum(e['aborted'] for e in runs.ended)} "
              f"aborted, {len(bad)} not 0", flush=True)
    for r in reversed(background):
        runs.stop(r)

    by: dict[str, dict] = {}
    for e in runs.ended:
        c = by.setdefault(e["command"], {"runs": 0, "exit_0": 0, "aborted": 0, "other_failures": 0})
        c["runs"] += 1
        c["exit_0"] += e["exit"] == 0
        c["aborted"] += e["aborted"]
        c["other_failures"] += e["exit"] != 0 and not e["aborted"]
    report = {"rounds": rounds, "duration_s": round(time.monotonic() - t_start, 1), "by_command": by,
              "failures": [e for e in runs.ended if e["exit"] != 0 or e["aborted"]]}
    (tmp / "exit_stress_report.json").write_text(json.dumps(report, indent=2))
    print(f"\n{'command':<24} {'runs':>5} {'exit 0':>7} {'aborted':>8} {'other':>6}")
    for name, c in by.items():
        print(f"{name:<24} {c['runs']:>5} {c['exit_0']:>7} {c['aborted']:>8} {c['other_failures']:>6}")
    for f in report["failures"]:
        print(f"FAILED {f['command']} exit {f['exit']}: {' | '.join(f['tail'])} ({f['log']})")
    total = len(runs.ended)
    aborted = sum(e["aborted"] for e in runs.ended)
    ok = not report["failures"]
    print(f"\n{'PASS' if ok else 'FAIL'}: {total} exits, {aborted} aborted, {len(report['failures'])} not clean, "
          f"{report['duration_s']} s; report {tmp / 'exit_stress_report.json'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
