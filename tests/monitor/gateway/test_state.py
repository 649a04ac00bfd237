"""What the daemon keeps across a restart (monitor.gateway.statefile, issue 16), with the real analysis of the
virtual rig's spalled bearing: a first daemon learns an overall-RMS limit and raises the outer-race
alarm, stops, and a second daemon on the same recording directory goes on from there. Real files, a real
SIGKILL of a process in the middle of a state write, the ``state`` command as a process.
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from monitor.gateway.config import config_toml, load_config
from monitor.gateway.daemon import Daemon
from monitor.gateway.rigsource import load_rig_config, publish_rig
from monitor.gateway.statefile import FORMAT, StateFile
from monitor.transports import make_transport
from testkit import wait_file, wait_for

BIN = [sys.executable, "-c", "import sys; from monitor.cli import main; sys.exit(main(sys.argv[1:]))"]
SITE, GW = "st", "gw1"
BP = f"plant/{SITE}/rig/spalled"
KEY = f"{BP}/accel/x"
LIMIT = "run/overall_rms"
WINDOWS_1, WINDOWS_2 = 11, 7  # 0.5 s windows every 0.25 s: in 3 s of blocks, then in the next 2 s


def config_data(directory: Path, channel: str, **changes) -> dict:
    limit = {"learn": True, "baseline_windows": 5, **changes.pop("limit", {})}
    bearing = {"id": "spalled", "machine": "rig", "geometry": "kankar2011", "axes": ["x"], "fs_hz": 25600,
               "speed": {"source": "fixed", "rpm": 5000},
               "operating_states": [{"name": "run", "rpm_min": 1000, "limits": {"overall_rms": limit}}],
               **changes.pop("bearing", {})}
    return {"gateway": {"site": SITE, "id": GW}, "transport": {"kind": "virtual", "virtual": {"channel": channel}},
            "bearings": [bearing], "windows": {"length_s": 0.5, "overlap": 0.5},
            "recording": {"directory": str(directory), "flush_interval_s": 0.2},
            "alerting": {"raise_windows": 3, "clear_windows": 3, **changes.pop("alerting", {})}, **changes}


def config(directory: Path, channel: str, **changes):
    return load_config(data=config_data(directory, channel, **changes), environ={})


def run_daemon(cfg, blocks, n_windows: int) -> tuple[Daemon, list[dict], dict]:
    """Start a daemon, feed ``blocks`` over the virtual transport, wait for ``n_windows``, stop it.
    Returns the daemon, the alerts it published and its status just after start-up (before any window)."""
    alerts: list[dict] = []
    d = Daemon(cfg, on_event=lambda kind, m: alerts.append(m) if kind == "alert" else None).start()
    try:
        at_start = d.status()
        assert d.wait_ready()
        with make_transport("virtual", channel=cfg.transport.virtual["channel"]) as tx:
            for key, payload in blocks:
                tx.send(key, payload)
            assert wait_for(lambda: d.counters["windows_analysed"] + d.counters["analysis_errors"] >= n_windows, 120), \
                d.status()["counters"]
    finally:
        d.stop()
    assert d.counters["windows_analysed"] == n_windows, (d.counters, d.last_error)
    return d, alerts, at_start


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    """The first daemon's life: 3 s of the spalled bearing (alarm after 3 windows, the limit learned from 5),
    then a clean stop. Also the next 2 s of blocks, for the daemon after the restart."""
    tmp = tmp_path_factory.mktemp("state-first")
    rig = load_rig_config(data={"site": SITE, "block_s": 0.1, "bearings": [
        {"id": "spalled", "machine": "rig", "defects": "outer", "rpm": 5000, "axes": ["x"]}]})
    blocks: list[tuple[str, bytes]] = []
    with make_transport("virtual", channel="state-rig-nobody") as sink:
        publish_rig(rig, sink, duration_s=5.0, realtime=False, on_block=lambda k, p: blocks.append((k, p)))
    assert len(blocks) == 50
    cfg = config(tmp / "rec", "state-first")
    d, alerts, _ = run_daemon(cfg, blocks[:30], WINDOWS_1)
    status = d.status()
    return {"dir": tmp / "rec", "status": status, "alerts": alerts, "later": blocks[30:],
            "trend": d.conditions.trend(BP), "machine": d.engine.machines[BP].snapshot()}


def copy_state(first, tmp_path: Path) -> Path:
    """A recording directory of this test's own holding the first daemon's state file."""
    rec = tmp_path / "rec"
    rec.mkdir(parents=True)
    shutil.copy(first["dir"] / "bearing-monitor-state.json", rec)
    return rec


def test_first_run_learned_the_limit_alarmed_and_saved_it(first):
    s = first["status"]
    assert [(a["fault"], a["state"]) for a in first["alerts"]] == [("outer_race", "alarm")]
    lim = s["operating_limits"][BP]["limits"][LIMIT]
    assert lim["origin"] == "learned" and lim["baseline"]["windows"] == 5 and lim["learned"]
    assert s["state_file"]["saves"] >= 1 and s["state_file"]["write_errors"] == 0
    doc = json.loads((first["dir"] / "bearing-monitor-state.json").read_text())
    assert doc["format"] == FORMAT and doc["bearings"][BP]["alert"]["state"] == "alarm"


def test_after_a_restart_the_limit_holds_at_once_no_second_alarm_and_history_goes_on(first, tmp_path):
    rec = copy_state(first, tmp_path)
    before = first["status"]["operating_limits"][BP]["limits"][LIMIT]
    d, alerts, at_start = run_daemon(config(rec, "state-restart"), first["later"], WINDOWS_2)

    # Right after start-up, before any window: the learned limit is in force, nothing is being learned.
    lim = at_start["operating_limits"][BP]
    assert lim["learning"] == {}
    resumed = lim["limits"][LIMIT]
    assert resumed["origin"] == "resumed" and resumed["resumed_from"]["file"] == str(rec / "bearing-monitor-state.json")
    assert (resumed["warning"], resumed["alarm"], resumed["learned"]) == (before["warning"], before["alarm"],
                                                                          before["learned"])
    (alert_state,) = at_start["alerts"]
    assert (alert_state["state"], alert_state["fault"]) == ("alarm", "outer_race")
    assert alert_state["since_ns"] == first["machine"].since_ns
    assert at_start["state_file"]["resumed"] == [BP]

    # The bearing still alarms: nothing is published again; it keeps its since, counters and last alert.
    assert [a for a in alerts if a["bearing"] == "spalled"] == []
    m = d.engine.machines[BP].snapshot()
    assert (m.state, m.since_ns, m.windows) == ("alarm", first["machine"].since_ns, WINDOWS_1 + WINDOWS_2)
    assert m.last_alert == first["machine"].last_alert
    assert d.status()["operating_limits"][BP]["limits"][LIMIT]["origin"] == "resumed"  # not learned again
    assert d.recent_alerts[0]["state"] == "alarm" and d.recent_alerts[0]["bearing"] == "spalled"

    # The trend goes on from the first daemon's points.
    t1 = first["trend"]["quantities"]["overall_rms"]["t_ns"]
    t2 = d.conditions.trend(BP)["quantities"]["overall_rms"]["t_ns"]
    assert len(t1) == WINDOWS_1 and t2[:WINDOWS_1] == t1 and len(t2) == WINDOWS_1 + WINDOWS_2
    assert all(b > a for a, b in zip(t2, t2[1:]))


def test_what_changed_is_not_resumed_and_the_log_says_so(first, tmp_path, caplog):
    rec = copy_state(first, tmp_path)
    cfg = config(rec, "state-changed", limit={"k_alarm": 8.0})
    caplog.set_level(logging.INFO, logger="bearing_monitor.state")
    d = Daemon(cfg).start()
    try:
        s = d.status()
    finally:
        d.stop()
    lim = s["operating_limits"][BP]
    assert lim["limits"] == {} and LIMIT in lim["learning"]  # learning again
    assert s["alerts"][0]["state"] == "alarm"  # the alert policy did not change: resumed
    text = caplog.text
    assert "limit run/overall_rms changed (k_alarm 6.0 -> 8.0): learned state not resumed, learning again" in text

    rec2 = copy_state(first, tmp_path / "geometry")
    caplog.clear()
    d = Daemon(config(rec2, "state-geometry", bearing={"geometry": "6205"})).start()
    try:
        s = d.status()
    finally:
        d.stop()
    assert s["alerts"][0]["state"] == "ok" and s["operating_limits"][BP]["limits"] == {}
    assert "rig/spalled changed since its state was saved (geometry 'kankar2011' -> '6205'" in caplog.text
    assert "nothing of it resumed" in caplog.text


@pytest.mark.parametrize("content, kind", [
    (b"{\"format\": \"bearing-monitor-state\", \"vers", "corrupt"),   # a torn write of an older kind of writer
    (b"\x00\xff garbage", "corrupt"),
    (json.dumps({"some": "other program's file"}).encode(), "foreign"),
    (None, "foreign"),  # the first daemon's file, but of another gateway: site changed below
])
def test_a_corrupt_or_foreign_state_file_is_set_aside_named_in_the_log_and_skipped(first, tmp_path, caplog,
                                                                                   content, kind):
    rec = tmp_path / "rec"
    rec.mkdir()
    path = rec / "bearing-monitor-state.json"
    if content is None:
        doc = json.loads((first["dir"] / path.name).read_text())
        doc["gateway"]["site"] = "elsewhere"
        content = json.dumps(doc).encode()
    path.write_bytes(content)
    caplog.set_level(logging.INFO, logger="bearing_monitor.state")
    d = Daemon(config(rec, f"state-{kind}")).start()
    try:
        s = d.status()
    finally:
        d.stop()
    (aside,) = rec.glob(f"bearing-monitor-state.json.{kind}-*")
    assert aside.read_bytes() == content  # kept as it was, for whoever wants to look at it
    assert f"is {kind}" in caplog.text and str(aside) in caplog.text
    assert s["alerts"][0]["state"] == "ok" and s["state_file"]["resumed"] == []
    assert json.loads(path.read_text())["format"] == FORMAT  # a fresh state file was written at stop


_KILLED_WRITER = """
import json, os, sys, time
from monitor.gateway.statefile import StateFile
path, marker = sys.argv[1], sys.argv[2]
doc = json.loads(open(path).read())
doc["bearings"]["plant/st/rig/spalled"]["alert"]["state"] = "ok"   # what the killed write would have said
doc["padding"] = "x" * 20_000_000                                # a write that takes a while
def fsync_then_hang(fd):   # the data is written, not yet on disk, not yet renamed: be killed here
    open(marker, "w").close()
    time.sleep(600)
os.fsync = fsync_then_hang
StateFile(path).write(doc)
"""


def test_a_sigkill_during_a_state_write_leaves_the_last_good_file(first, tmp_path, caplog):
    rec = copy_state(first, tmp_path)
    path = rec / "bearing-monitor-state.json"
    good = path.read_bytes()
    marker = tmp_path / "in-write"
    p = subprocess.Popen([*BIN[:1], "-c", _KILLED_WRITER, str(path), str(marker)], stderr=subprocess.PIPE)
    try:
        assert wait_file(marker, "", 60), p.stderr.read().decode() if p.poll() is not None else "no marker"
        (tmp,) = rec.glob(".bearing-monitor-state.json.*.tmp")  # the half-done write, under another name
        assert tmp.stat().st_size > len(good)
        os.kill(p.pid, signal.SIGKILL)
    finally:
        if p.poll() is None:
            p.kill()
        p.wait()
    assert p.returncode == -signal.SIGKILL
    assert path.read_bytes() == good
    assert StateFile(path).read(SITE, GW)["bearings"][BP]["alert"]["state"] == "alarm"  # loadable, the old one
    assert list(rec.glob(".*.tmp")) == []  # the leftover was removed by the read
    caplog.set_level(logging.INFO, logger="bearing_monitor.state")
    d = Daemon(config(rec, "state-killed")).start()
    try:
        assert d.status()["alerts"][0]["state"] == "alarm"
    finally:
        d.stop()


def test_state_reset_forgets_a_bearing_and_refuses_while_the_daemon_runs(first, tmp_path):
    rec = copy_state(first, tmp_path)
    toml = tmp_path / "gateway.toml"
    data = config_data(rec, "state-reset")
    toml.write_text(config_toml(data))
    assert load_config(toml, environ={}) == config(rec, "state-reset")  # the TOML says what the dict says

    d = Daemon(config(rec, "state-reset")).start()  # holds the state file's lock
    try:
        busy = subprocess.run(BIN + ["state", "reset", "--config", str(toml), "rig/spalled"], capture_output=True,
                              text=True, timeout=60)
        shown = subprocess.run(BIN + ["state", "show", "--config", str(toml)], capture_output=True, text=True,
                               timeout=60)
    finally:
        d.stop()
    assert busy.returncode == 2 and len(busy.stderr.strip().splitlines()) == 1
    assert "stop the daemon first" in busy.stderr
    assert shown.returncode == 0 and "rig/spalled  alarm (outer_race)  run/overall_rms" in shown.stdout

    out = subprocess.run(BIN + ["state", "reset", "--config", str(toml), "spalled"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert "rig/spalled: learned limits, alert state and trend forgotten" in out.stdout
    d = Daemon(config(rec, "state-reset")).start()
    try:
        s = d.status()
    finally:
        d.stop()
    assert s["alerts"][0]["state"] == "ok" and s["operating_limits"][BP]["learning"] == {LIMIT: 0}

    bad = subprocess.run(BIN + ["state", "reset", "--config", str(toml), "nosuch"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "bearing 'nosuch' is not known" in bad.stderr


def test_status_says_where_each_limit_came_from(first, tmp_path):
    from monitor.cli.status import limit_origin

    learned = first["status"]["operating_limits"][BP]["limits"][LIMIT]
    assert limit_origin(learned).startswith(f"learned {learned['learned']} from 5 windows (median ")
    rec = copy_state(first, tmp_path)
    d = Daemon(config(rec, "state-origin")).start()
    try:
        resumed = d.status()["operating_limits"][BP]["limits"][LIMIT]
    finally:
        d.stop()
    written = json.loads((first["dir"] / "bearing-monitor-state.json").read_text())["written"]
    assert limit_origin(resumed) == f"resumed at start-up (state of {written}): " + limit_origin(learned)
    assert limit_origin({"origin": "set"}) == "set in the configuration"


# What a damaged or hand-edited field may hold instead of its value.
_AWKWARD = [None, -1, 2 ** 70, -(2 ** 70), 1.5, float("nan"), float("inf"), "", "alarm", [], [1, 2, 3], {},
            {"a": 1}, True]


def _paths(node, path=()):
    yield path
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, path + (i,))


def test_any_damage_inside_a_state_file_is_logged_never_raised(first, tmp_path):
    """Every field of a bearing's saved state (lists cut to 2 entries) replaced by each awkward value in
    turn (a disk error, a hand edit): the restore logs what it skips and never raises, and the daemon's
    status, its trend answer and its next window work on what it resumed."""
    import copy

    from monitor.cli.status import limit_origin
    from monitor.condition.alerts import WindowVerdict
    from monitor.gateway import statefile

    base = json.loads((first["dir"] / "bearing-monitor-state.json").read_text())
    b = base["bearings"][BP]
    b["trend"] = b["trend"][:2]
    b["alert"]["recent"] = b["alert"]["recent"][:2]
    for m in b["machines"].values():
        m["recent"] = m["recent"][:2]
    cfg = config(tmp_path / "rec", "state-damage")
    paths = [p for p in _paths(base["bearings"]) if p]
    assert len(paths) > 100
    tried = 0
    for path in paths:
        for value in _AWKWARD:
            doc = copy.deepcopy(base)
            node = doc["bearings"]
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value
            d = Daemon(cfg)  # not started: the restore, and what reads its result
            try:
                statefile.restore(cfg, d.engine, d.conditions, d.recent_alerts, doc, tmp_path / "x.json")
                json.dumps(d.status())
                for lim in d.status()["operating_limits"][BP]["limits"].values():
                    limit_origin(lim)
                d.conditions.trend(BP)
                t = max(d.engine.machines[BP].last_window_ns or 0, 1_700_000_000_000_000_000) + 10 ** 9
                d.engine.update(BP, WindowVerdict("outer_race", 0.99, t, "high", 1.0, "bpfo*1"))
                d.conditions.window(BP, {"overall_rms": 1.0}, 5000.0, t, judge=True)
            except Exception as exc:
                raise AssertionError(f"{'/'.join(map(str, path))} = {value!r}: {type(exc).__name__}: {exc}") from exc
            tried += 1
    assert tried == len(paths) * len(_AWKWARD)
