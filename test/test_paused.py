"""benchmarks/paused.py: a command run while a job's whole process tree is stopped."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import module_from_file

PAUSED = Path(__file__).resolve().parents[1] / "benchmarks" / "paused.py"
pytestmark = pytest.mark.skipif(not Path("/proc/1/stat").exists(), reason="Linux /proc")

# a job of two processes: a shell and the child it waits for
JOB = [
    sys.executable,
    "-c",
    "import subprocess, sys; subprocess.call([sys.executable, '-c', "
    "'import time; time.sleep(120)'])",
]
# the command run during the pause: prints the state letter of every process named on its line
STATES = (
    "import sys; from pathlib import Path\n"
    "for p in sys.argv[1:]:\n"
    "    print(Path(f'/proc/{p}/stat').read_text().rsplit(')', 1)[1].split()[0])\n"
    "sys.exit(4)\n"
)


def _state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


def _children(pid: int) -> list[int]:
    """Every process below ``pid``: the script's own walk of ``/proc``."""
    return module_from_file("benchmarks/paused.py").descendants(pid)[1:]


def test_the_job_and_its_children_are_stopped_during_the_command_and_continue_after(tmp_path):
    job = subprocess.Popen(JOB)
    try:
        for _ in range(100):  # the child is up
            if _children(job.pid):
                break
            time.sleep(0.05)
        (child,) = _children(job.pid)
        log = tmp_path / "pauses.jsonl"
        done = subprocess.run(
            [
                sys.executable,
                str(PAUSED),
                "--pid",
                str(job.pid),
                "--log",
                str(log),
                "--",
                sys.executable,
                "-c",
                STATES,
                str(job.pid),
                str(child),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 4  # the command's status
        assert done.stdout.split() == ["T", "T"]  # both stopped while it ran
        assert "paused 2 processes" in done.stderr
        assert _state(job.pid) != "T" and _state(child) != "T"  # and running again after
        (entry,) = [json.loads(line) for line in log.read_text().splitlines()]
        assert entry["status"] == 4 and entry["stopped"] == [job.pid, child]
        assert entry["end"] >= entry["start"] and entry["seconds"] >= 0
        assert entry["command"][-2:] == [str(job.pid), str(child)]
    finally:
        for p in [job.pid, *_children(job.pid)]:
            subprocess.call(["kill", "-CONT", str(p)])
        job.kill()
        job.wait()


def test_a_pid_that_does_not_exist_is_refused_before_anything_runs(tmp_path):
    marker = tmp_path / "ran"
    done = subprocess.run(
        [sys.executable, str(PAUSED), "--pid", "999999999", "--", "touch", str(marker)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "--pid 999999999: no such process" in done.stderr
    assert not marker.exists()
