"""The daemon's state file: what a gateway has learned survives a restart (issue 16).

Kept per bearing: the learned limits (their thresholds, the baseline statistics they came from, and when
they were learned), baselines still being learned, the alert state machine (state, fault, since when,
counters, the last alert and the window votes of its persistence rule), the limit state machines, and the
trend store; per gateway, the recent alerts of the live page. Without it a restart learned a new baseline
from whatever the bearing did then (on a bearing already degrading, that baseline hides the fault) and
raised a second ``ok -> alarm`` for a bearing already in alarm.

Where: ``<state.directory or recording.directory>/<recording.prefix>-state.json``, one JSON document.
Written atomically: the new content goes to a temporary file in the same directory, is fsync'ed, renamed
over the old one (``os.replace``, atomic on POSIX), and the directory is fsync'ed, so a SIGKILL or a power
cut leaves either the old or the new file, never a mix. A daemon holds an ``flock`` on ``<file>.lock``
while it runs (the kernel drops it when the process dies, however it dies): a second daemon on the same
file refuses to start, and ``bearing-monitor state reset`` refuses while the daemon runs.

At start-up each part is resumed only if the configuration it depends on is what it was:

* a bearing whose channel changed (geometry, primary axis, sample rate, units, window length or overlap):
  nothing of it is resumed;
* the alert state machine also needs the same ``[alerting]`` policy;
* a learned limit (and a baseline in progress) needs the same operating-state band and limit settings;
  a limit state machine needs the same settings of that quantity in every operating state and policy;
* bearings no longer configured are dropped.

The log names each part not resumed and what changed. A file that is not JSON, not a state file, of
another gateway, or of a newer format is set aside (renamed ``<file>.corrupt-<UTC time>`` or
``.foreign-<UTC time>``), named in the log, and the daemon starts without saved state: never a crash.
"""
from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import json
import logging
import os
from pathlib import Path
from typing import Any

from monitor import keys
from monitor.condition.alerts import iso_time, time_ns_of
from simulator.errors import InputError

log = logging.getLogger("bearing_monitor.state")

FORMAT = "bearing-monitor-state"
VERSION = 1


class StateFileError(InputError):
    """The state file cannot be used (locked by a running daemon, a directory that cannot be written)."""


def state_path(cfg) -> Path | None:
    """The state file of a gateway configuration, or None when nothing is kept (``state.enabled`` off, or
    recording off and no ``state.directory``)."""
    s = cfg.state
    if not s.enabled:
        return None
    directory = s.directory or (cfg.recording.directory if cfg.recording.enabled else None)
    return None if directory is None else Path(directory) / f"{cfg.recording.prefix}-state.json"


def bearing_config(cfg, b) -> dict[str, Any]:
    """What each part of a bearing's state depends on (compared at start-up, kept in the file to say what
    changed): the channel, the alert policy, and each limit's band and settings by ``state/quantity``."""
    return {
        # The geometry by its dimensions: another catalogue name of the same bearing is the same bearing.
        "geometry": b.geometry,
        "channel": {"geometry_params": b.bearing_geometry.model_dump(mode="json", exclude={"name", "source"}),
                    "axis": b.axes[0], "fs_hz": b.fs_hz, "units": b.units,
                    "windows": cfg.windows.model_dump(mode="json")},
        "alerting": cfg.alerting.model_dump(mode="json"),
        "limits": {f"{s.name}/{q}": {"rpm_min": s.rpm_min, "rpm_max": s.rpm_max, **spec.model_dump(mode="json")}
                   for s in b.operating_states for q, spec in s.limits.items()},
    }


def _changes(old: Any, new: Any, prefix: str = "") -> str:
    """``name old -> new`` for each key that differs (``a.b`` inside tables), for the log."""
    if not (isinstance(old, dict) and isinstance(new, dict)):
        return f"{prefix.rstrip('.') or 'value'} {old!r} -> {new!r}"
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "(none)"), new.get(k, "(none)")
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            out.append(_changes(a, b, f"{prefix}{k}."))
        else:
            out.append(f"{prefix}{k} {a!r} -> {b!r}")
    return ", ".join(out)


class StateFile:
    """One gateway's state file: locked while a daemon uses it, written atomically, read defensively."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.lock_path = self.path.with_name(self.path.name + ".lock")
        self._lock_fd: int | None = None

    # -- the lock
    def acquire(self, busy: str = "two daemons cannot share one state file (give one a state.directory)") -> None:
        """Take the lock (fail fast): `StateFileError` (ending with ``busy``) if another process holds it,
        or if the directory cannot be written."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise StateFileError(f"state file {self.path}: cannot create it: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise StateFileError(f"state file {self.path} is in use by a running daemon "
                                     f"(it holds {self.lock_path.name}): {busy}") from None
            raise StateFileError(f"state file {self.path}: cannot lock it: {exc.strerror or exc}") from None
        self._lock_fd = fd

    def release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor drops the flock
            self._lock_fd = None

    # -- reading
    def read(self, site: str, gateway: str, *, set_aside: bool = True) -> dict[str, Any] | None:
        """The saved document, or None (no file, or one set aside: logged). Removes temporary files a
        killed writer left behind (the renamed file is intact: see the module docstring). With
        ``set_aside=False`` (a reader that does not hold the lock) nothing on disk is touched."""
        if not set_aside:
            return self._check(site, gateway, lambda kind, why: log.error("state file %s is %s (%s)", self.path,
                                                                          kind, why))
        for tmp in self.path.parent.glob(f".{self.path.name}.*.tmp"):
            try:
                tmp.unlink()
                log.info("removed %s, the unfinished write of a process that was killed", tmp)
            except OSError:
                pass
        return self._check(site, gateway, self._set_aside)

    def _check(self, site: str, gateway: str, bad) -> dict[str, Any] | None:
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as exc:
            log.error("state file %s cannot be read (%s): starting without saved state", self.path,
                      exc.strerror or exc)
            return None
        try:
            doc = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as exc:
            bad("corrupt", f"not JSON ({exc})")
            return None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("bearings"), dict):
            bad("foreign", "not a bearing-monitor state file")
            return None
        if not isinstance(doc.get("version"), int) or doc["version"] > VERSION:
            bad("foreign", f"format version {doc.get('version')!r}, this version reads {VERSION}")
            return None
        g = doc.get("gateway") if isinstance(doc.get("gateway"), dict) else {}
        if g.get("site") != site or g.get("id") != gateway:
            bad("foreign", f"the state of gateway {g.get('site')}/{g.get('id')}, this is {site}/{gateway}")
            return None
        return doc

    def _set_aside(self, kind: str, why: str) -> Path | None:
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
        aside = self.path.with_name(f"{self.path.name}.{kind}-{stamp}")
        try:
            os.replace(self.path, aside)
        except OSError as exc:
            log.error("state file %s is %s (%s) and cannot be set aside (%s): starting without saved state",
                      self.path, kind, why, exc.strerror or exc)
            return None
        log.error("state file %s is %s (%s): set aside as %s; starting without saved state", self.path, kind,
                  why, aside)
        return aside

    # -- writing
    def write(self, doc: dict[str, Any]) -> int:
        """Replace the file with ``doc`` atomically (write, fsync, rename, fsync the directory); the
        number of bytes. Raises OSError (the old file is then untouched)."""
        # NaN is written as NaN (which json reads back): a window value that is not finite must not stop
        # the state from being saved.
        data = json.dumps(doc, separators=(",", ":")).encode()
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        except BaseException:
            os.close(fd)
            _unlink(tmp)
            raise
        os.close(fd)
        try:
            os.replace(tmp, self.path)
        except BaseException:
            _unlink(tmp)
            raise
        dfd = os.open(self.path.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(dfd)  # the rename itself reaches the disk
        finally:
            os.close(dfd)
        return len(data)


def _unlink(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


# ------------------------------------------------------------------------------------ daemon state
def capture(cfg, engine, conditions, recent_alerts, *, now_ns: int) -> dict[str, Any]:
    """The document to save, from the daemon's alert engine, condition monitor and recent alerts (the
    caller holds the lock that orders window results, so the parts agree with each other)."""
    site = cfg.gateway.site
    bearings = {}
    for b in cfg.bearings:
        path = keys.bearing_prefix(site, b.machine, b.id)
        m = engine.machines.get(path)
        bearings[path] = {"machine": b.machine, "bearing": b.id, "config": bearing_config(cfg, b),
                          "alert": m.export_state() if m is not None else None,
                          **conditions.export_bearing(path)}
    return {"format": FORMAT, "version": VERSION, "written_ns": now_ns, "written": iso_time(now_ns),
            "gateway": {"site": site, "id": cfg.gateway.id}, "bearings": bearings,
            "recent_alerts": list(recent_alerts)}


def restore(cfg, engine, conditions, recent_alerts, doc: dict[str, Any], path: Path) -> dict[str, Any]:
    """Resume what still fits the configuration (module docstring); every decision is logged. Returns
    ``{"resumed": [bearing paths], "written": ISO time of the file}``; never raises on bad content."""
    site = cfg.gateway.site
    written = doc.get("written") if isinstance(doc.get("written"), str) else None
    source = {"file": str(path), "written": written}
    saved_all = doc["bearings"]
    resumed = []
    configured = set()
    for b in cfg.bearings:
        bp = keys.bearing_prefix(site, b.machine, b.id)
        configured.add(bp)
        saved = saved_all.get(bp)
        name = f"{b.machine}/{b.id}"
        if not isinstance(saved, dict):
            if saved is not None:
                log.warning("state: %s: not a bearing's state: not resumed", name)
            continue
        done = _restore_bearing(cfg, b, bp, saved, engine, conditions, source)
        if done:
            resumed.append(bp)
            log.info("state: %s resumed from %s (written %s): %s", name, path, written or "?", "; ".join(done))
    for bp in sorted(set(saved_all) - configured):
        log.warning("state: %s is no longer configured: its saved state is dropped", bp)
    ids = {b.id for b in cfg.bearings}
    kept = doc.get("recent_alerts")
    for a in kept if isinstance(kept, list) else []:
        try:  # the live page's entries: time_ns, bearing, fault, state, severity, confidence
            entry = {"time_ns": time_ns_of(a["time_ns"]), "bearing": str(a["bearing"]), "fault": str(a["fault"]),
                     "state": str(a["state"]), "severity": str(a["severity"]), "confidence": float(a["confidence"])}
        except (KeyError, TypeError, ValueError, OverflowError):
            continue  # one damaged entry of a display list: skipped
        if entry["bearing"] in ids and entry["state"] in ("ok", "warning", "alarm"):
            recent_alerts.append(entry)
    return {"resumed": resumed, "written": written}


def _restore_bearing(cfg, b, bp: str, saved: dict, engine, conditions, source: dict) -> list[str]:
    """Resume one bearing's parts that fit (module docstring); what was resumed, for the log. A part
    that is damaged is logged and skipped, the others still resumed."""
    name = f"{b.machine}/{b.id}"
    now = bearing_config(cfg, b)
    try:
        was = saved["config"]
        same_channel = was["channel"] == now["channel"]
        same_policy = was["alerting"] == now["alerting"]
        was_limits = dict(was["limits"])
        if not all(isinstance(k, str) for k in was_limits):
            raise TypeError("limit names are not text")
    except (KeyError, TypeError, ValueError) as exc:
        log.warning("state: %s: its saved configuration is unreadable (%s: %s): nothing of it resumed", name,
                    type(exc).__name__, exc)
        return []
    if not same_channel:
        renamed = (f"geometry {was.get('geometry')!r} -> {now['geometry']!r}, "
                   if was.get("geometry") != now["geometry"] else "")
        log.warning("state: %s changed since its state was saved (%s%s): nothing of it resumed", name, renamed,
                    _changes(was["channel"], now["channel"]))
        return []
    done: list[str] = []
    same = {k for k, v in now["limits"].items() if was_limits.get(k) == v}
    stale = {k for part in ("limits", "learning") if isinstance(saved.get(part), dict) for k in saved[part]} - same
    for k in sorted(stale):
        why = "removed" if k not in now["limits"] else _changes(was_limits.get(k, {}), now["limits"][k])
        log.warning("state: %s: limit %s changed (%s): learned state not resumed, learning again", name, k, why)

    def settings_of(limits: dict, q: str) -> dict:
        return {k: v for k, v in limits.items() if k.split("/")[-1] == q}

    machines = {q for q in {k.split("/")[-1] for k in now["limits"]}
                if same_policy and settings_of(was_limits, q) == settings_of(now["limits"], q)}
    try:
        done += conditions.restore_bearing(bp, saved, limits=same, machines=machines, trend=True,
                                           resumed_from=source)
    except ValueError as exc:
        log.warning("state: %s: its saved limits or trend are damaged (%s): not resumed", name, exc)
    if saved.get("alert") is not None:
        if not same_policy:
            log.warning("state: %s: [alerting] changed (%s): alert state not resumed", name,
                        _changes(was["alerting"], now["alerting"]))
        else:
            m = engine.machines[bp]
            try:
                m.restore_state(saved["alert"])
            except ValueError as exc:
                log.warning("state: %s: its saved alert state is damaged (%s): not resumed", name, exc)
            else:
                since = f" since {iso_time(m.since_ns)}" if m.since_ns is not None else ""
                done.insert(0, f"alert {m.state} ({m.fault}){since}, {m.windows} windows")
    return done
