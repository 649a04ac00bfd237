"""The shipped systemd unit: `systemd-analyze verify` where available, and the settings operators expect."""
import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[2] / "deploy" / "systemd" / "bearing-monitor.service"


def parse():
    cp = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    cp.optionxform = str
    cp.read_string(UNIT.read_text())
    return cp


def test_unit_declares_notify_watchdog_and_sandboxing():
    svc = parse()["Service"]
    assert svc["Type"] == "notify"
    assert int(svc["WatchdogSec"]) > 0
    assert svc["Restart"] == "on-failure"
    assert svc["User"] == "bearing-monitor"
    for key, value in [("ProtectSystem", "strict"), ("PrivateTmp", "yes"), ("NoNewPrivileges", "yes")]:
        assert svc[key] == value, key
    assert "/var/lib/bearing-monitor" in svc["ReadWritePaths"]
    assert " run --config " in svc["ExecStart"]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed on this machine")
def test_systemd_analyze_verify(tmp_path):
    # verify checks that ExecStart exists: point it at this test run's own console script.
    exe = Path(sys.executable).with_name("bearing-monitor")
    unit = tmp_path / "bearing-monitor.service"
    unit.write_text(UNIT.read_text().replace("/opt/bearing-monitor/venv/bin/bearing-monitor", str(exe)))
    out = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    # Warnings about this unit itself (unknown keys, bad values) are failures too.
    own = [line for line in out.stderr.splitlines() if unit.name in line]
    assert not own, "\n".join(own)
