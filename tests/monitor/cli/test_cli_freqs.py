"""`bearing-monitor freqs` through the installed console script, as a user runs it."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

EXE = Path(sys.executable).with_name("bearing-monitor")


def run(*args):
    return subprocess.run([str(EXE), *args], capture_output=True, text=True, timeout=60)


def test_freqs_json_acceptance():
    out = run("freqs", "--bearing", "kankar2011", "--rpm", "1000", "--json")
    assert out.returncode == 0, out.stderr
    f = json.loads(out.stdout)
    for key, value in dict(ftf=6.65, bpfo=53.16, bpfi=80.18, bsf=39.44).items():
        assert f[key] == pytest.approx(value, abs=0.01)
    assert set(f) >= {"ftf", "bpfo", "bpfi", "bsf", "vc"}


@pytest.mark.parametrize("args", [["--bearing", "nope-bearing", "--rpm", "1000"], ["--bearing", "6205", "--rpm", "0"]])
def test_freqs_bad_input_is_one_line_exit_2(args):
    out = run("freqs", *args)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
