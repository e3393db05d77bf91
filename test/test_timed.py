"""benchmarks/timed.py: a command's wall clock beside the machine's CPU shares (steal included)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import module_from_file

TIMED = Path(__file__).resolve().parents[1] / "benchmarks" / "timed.py"
pytestmark = pytest.mark.skipif(not Path("/proc/stat").exists(), reason="Linux /proc/stat")


def _module():
    return module_from_file("benchmarks/timed.py")


def test_shares_fold_the_states_into_user_system_idle_iowait_steal():
    timed = _module()
    #        user nice system idle iowait irq softirq steal
    before = [100, 0, 10, 50, 0, 0, 0, 5]
    after = [160, 10, 20, 70, 0, 5, 5, 30]  # +60 +10 +10 +20 0 +5 +5 +25: 135 ticks
    got = timed.shares(before, after)
    want = {"user": 70, "system": 20, "idle": 20, "iowait": 0, "steal": 25}
    assert got == pytest.approx({k: 100 * v / 135 for k, v in want.items()})
    assert sum(got.values()) == pytest.approx(100)


def test_timed_passes_the_exit_status_through_and_records_the_run(tmp_path):
    out = tmp_path / "run.json"
    done = subprocess.run(
        [
            sys.executable,
            str(TIMED),
            "--every",
            "0.2",
            "--json",
            str(out),
            "--",
            sys.executable,
            "-c",
            "import sys, time; time.sleep(0.7); sys.exit(3)",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 3
    assert "timed: exit 3 after" in done.stderr and "steal" in done.stderr
    record = json.loads(out.read_text())
    assert record["exit"] == 3 and record["wall_s"] >= 0.7
    assert len(record["samples"]) >= 4  # the start, every 0.2 s, the end
    assert sum(record["shares"].values()) == pytest.approx(100)
    assert record["command"][-1].endswith("sys.exit(3)")
