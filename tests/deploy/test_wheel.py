"""The wheel the container image installs: it builds, carries its data files, and its entry point runs.

Docker cannot run on these machines, so the image itself is not built; this checks what the image relies on.
"""
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
        check=True, capture_output=True, timeout=300,
    )
    (whl,) = out.glob("bearing_monitor-*.whl")
    return whl


def test_wheel_contents(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in ["simulator/catalogue.csv", "monitor/cli/__init__.py", "models/__init__.py"]:
        assert required in names, required
    # Every package of the source tree (each room of monitor/ among them) ships, and each module in it.
    for pkg in ("simulator", "monitor", "models"):
        for source in (ROOT / pkg).rglob("*.py"):
            assert source.relative_to(ROOT).as_posix() in names, source
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "bearing-monitor = monitor.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()
    assert not any(n.startswith("tests/") for n in names)


def test_entry_point_runs_from_the_installed_wheel(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, timeout=300)
    # Run from an unrelated directory with the wheel's copy first on the path, not the source tree.
    code = ("import sys, monitor; assert monitor.__file__.startswith(sys.argv[1]), monitor.__file__; "
            "from monitor.cli import main; sys.exit(main(['freqs', '--bearing', '6205', '--rpm', '1797', '--json']))")
    out = subprocess.run([sys.executable, "-c", code, str(target)], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120, env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["bpfi"] == pytest.approx(5.4152 * 1797 / 60, rel=1e-4)
