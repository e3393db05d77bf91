"""Process-level settings (torchrl_dadp.runtime)."""

from __future__ import annotations

import ctypes
import subprocess
import sys
import textwrap

import pytest

from torchrl_dadp import runtime

_RSS_AFTER_FREE = textwrap.dedent(
    """
    import sys, torch
    from torchrl_dadp.runtime import keep_freed_memory

    def rss_mb():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * 4096 / 2**20

    if sys.argv[1] == "keep":
        assert keep_freed_memory()
    x = torch.ones(4 * 2**20)  # 16 MB
    before = rss_mb()
    del x
    print(before - rss_mb())
    """
)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc behaviour")
def test_keep_freed_memory_keeps_freed_blocks_in_the_process():
    released = {
        setting: float(
            subprocess.run(
                [sys.executable, "-c", _RSS_AFTER_FREE, setting],
                check=True,
                capture_output=True,
                text=True,
            ).stdout.split()[-1]
        )
        for setting in ("default", "keep")
    }
    assert released["default"] > 12  # glibc unmapped the 16 MB block on free
    assert released["keep"] < 1  # kept for the next allocation


def test_keep_freed_memory_rejects_bad_values():
    with pytest.raises(ValueError, match="mmap_threshold"):
        runtime.keep_freed_memory(mmap_threshold=1 << 40)
    with pytest.raises(ValueError, match="trim_threshold"):
        runtime.keep_freed_memory(trim_threshold=-1)


def test_keep_freed_memory_is_a_no_op_without_glibc(monkeypatch):
    def no_libc(*args, **kwargs):
        raise OSError("no such library")

    monkeypatch.setattr(ctypes, "CDLL", no_libc)
    assert runtime.keep_freed_memory() is False
