"""Process-level settings (torchrl_dadp.runtime)."""

from __future__ import annotations

import ctypes
import re
import subprocess
import sys
import textwrap
from pathlib import Path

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


_SLOT_WORKER = textwrap.dedent(
    f"""
    import importlib.util, sys, time

    # the module alone (the package would import TorchRL: seconds per worker)
    spec = importlib.util.spec_from_file_location("runtime", {runtime.__file__!r})
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    JobSlots = module.JobSlots

    folder, slots, name, priority, order, hold = sys.argv[1:7]
    with JobSlots(folder, int(slots), poll=0.05).hold(int(priority), int(order)):
        with open(folder + "/spans", "a") as f:
            f.write(name + " start " + repr(time.time()) + "\\n")
        time.sleep(float(hold))
        with open(folder + "/spans", "a") as f:
            f.write(name + " end " + repr(time.time()) + "\\n")
    """
)


def _spans(folder) -> dict[str, list[float]]:
    spans: dict[str, list[float]] = {}
    for line in (folder / "spans").read_text().splitlines():
        name, _, t = line.split()
        spans.setdefault(name, []).append(float(t))
    return spans


def test_job_slots_run_at_most_n_jobs_at_once_first_by_priority_then_order(tmp_path):
    """Two slots held by this process while four jobs queue (sweep 1's first, then sweep 0's
    second, sweep 0's first, sweep 2's): released, the jobs run sweep 0's two first (by their
    numbers), then sweep 1's, then sweep 2's, never more than two at once."""
    import contextlib
    import time

    slots = runtime.JobSlots(tmp_path, 2, poll=0.05)
    with contextlib.ExitStack() as held:
        assert [held.enter_context(slots.hold()) for _ in range(2)] == [0, 1]
        jobs = [("b", 1, 0), ("a1", 0, 1), ("a0", 0, 0), ("c", 2, 0)]
        procs = [
            subprocess.Popen(
                [
                    sys.executable,
                    "-c",
                    _SLOT_WORKER,
                    str(tmp_path),
                    "2",
                    name,
                    str(p),
                    str(o),
                    "0.8",
                ]
            )
            for name, p, o in jobs
        ]
        deadline = time.monotonic() + 120
        while len((tmp_path / "registered").read_text().splitlines()) < 2 + len(jobs):
            assert time.monotonic() < deadline, "the jobs did not queue"
            time.sleep(0.05)
        assert not (tmp_path / "spans").exists()  # both slots are held: nothing started
    for proc in procs:
        assert proc.wait(timeout=120) == 0
    spans = _spans(tmp_path)
    starts = sorted(spans, key=lambda name: spans[name][0])
    assert starts == ["a0", "a1", "b", "c"]
    for t in {t for start, end in spans.values() for t in (start, end)}:
        assert sum(start <= t < end for start, end in spans.values()) <= 2
    assert not list((tmp_path / "queue").iterdir())  # every ticket gone


def test_job_slots_skip_the_ticket_of_a_job_that_died(tmp_path):
    """A ticket left first in the queue by a killed process blocks nothing, and is removed."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / "queue").mkdir()
    stale = tmp_path / "queue" / f"000000-000000000-0-{dead.pid}"
    stale.touch()
    with runtime.JobSlots(tmp_path, 1, poll=0.05).hold(priority=5) as slot:
        assert slot == 0
    assert not stale.exists()


def test_job_slots_from_the_environment(tmp_path, monkeypatch):
    env = runtime.JOB_SLOTS_ENV
    assert runtime.JobSlots.from_env({}) is None
    slots = runtime.JobSlots.from_env({env: f"{tmp_path}:3"})
    assert (slots.folder, slots.slots) == (tmp_path, 3)
    for bad in ("runs", "runs:0", "runs:two", ":2"):
        with pytest.raises(ValueError, match=rf"{env}='{bad}': expected FOLDER:SLOTS"):
            runtime.JobSlots.from_env({env: bad})
    # a sweep's jobs take their threads from the slots, not from the launcher's processes
    monkeypatch.delenv(env, raising=False)
    assert runtime.sweep_jobs({"n_jobs": 8}) == 8
    monkeypatch.setenv(env, f"{tmp_path}:2")
    assert runtime.sweep_jobs({"n_jobs": 8}) == 2 and runtime.sweep_jobs(None) == 1


def test_a_sweep_job_waits_for_a_job_slot_in_run_app(tmp_path, monkeypatch):
    """run_app of a sweep's job with JOB_SLOTS_ENV set runs only once a slot is free (the slot
    held by another process here), and logs that it waited; a single run does not wait."""
    import logging
    import time

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(runtime.JOB_SLOTS_ENV, f"{tmp_path / 'slots'}:1")
    monkeypatch.setenv(runtime.JOB_PRIORITY_ENV, "0")
    holder = subprocess.Popen(
        [sys.executable, "-c", _SLOT_WORKER, str(tmp_path / "slots"), "1", "other", "0", "0", "1.5"]
    )
    deadline = time.monotonic() + 120
    while not (tmp_path / "slots" / "spans").exists():
        assert time.monotonic() < deadline
        time.sleep(0.05)
    ran = []
    runtime.run_app(lambda: ran.append(time.time()), job=None)  # a single run: no slot
    assert ran and ran[0] < time.time()
    messages = []

    class Record(logging.Handler):
        def emit(self, record):
            messages.append(record.getMessage())

    log = logging.getLogger("test_job_slot")
    log.addHandler(Record())
    log.setLevel(logging.INFO)
    runtime.run_app(lambda: ran.append(time.time()), job=3, logger=log)
    assert holder.wait(timeout=60) == 0
    (other,) = _spans(tmp_path / "slots").values()
    assert ran[1] >= other[1]  # after the other job's end
    assert any(m.startswith("waiting for one of 1 job slots") for m in messages)
    assert any(m.startswith("job slot 0 of 1") for m in messages)
    monkeypatch.setenv(runtime.JOB_PRIORITY_ENV, "first")
    with pytest.raises(ValueError, match="TORCHRL_DADP_JOB_PRIORITY='first': expected an int"):
        runtime.run_app(lambda: None, job=0, logger=log)


THREADS_AFTER_EVALUATION = """
import functools, json, torch
from torchrl_dadp import runtime
from torchrl_dadp.envs import evaluate_batched, make_maze2d_env
runtime.start_process(threads=1, seed=0)
zero = lambda td: td.set("action", torch.zeros(*td.batch_size, 2))
evaluate_batched(functools.partial(make_maze2d_env, "umaze"), zero, num_episodes=3, max_steps=2,
                 score_name="maze2d-umaze-pointmaze", seed=0)
after_eval = torch.get_num_threads()
from torchrl.envs import SerialEnv  # a batched env closed outside the evaluation too
env = SerialEnv(2, functools.partial(make_maze2d_env, "umaze"))
env.reset()
env.close()
record = runtime.machine_record()
print(json.dumps([after_eval, torch.get_num_threads(), record["threads"], record["threads_at_start"]]))
"""


def test_a_one_thread_process_keeps_one_thread_after_batched_evaluations():
    """TorchRL's SerialEnv.close() sets min(torchrl._THREAD_POOL_INIT, threads + workers) threads;
    without OMP_NUM_THREADS the pool default is the machine's cores, so a threads=1 app ran its
    later evaluations (and training) at 2 threads. start_process sets that default too."""
    import json
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    out = subprocess.run(
        [sys.executable, "-c", THREADS_AFTER_EVALUATION],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [1, 1, 1, 1]


def test_set_threads_rejects_bad_counts():
    for bad in (0, -2, 1.5, "2"):
        with pytest.raises(ValueError, match="threads must be an int >= 1"):
            runtime.set_threads(bad)


# --- the deterministic mode (runtime.deterministic; docs/reliability.md) ---------------------

_X86_AVX2 = runtime._cpu_info()[1] is not None and "avx2" in (runtime._cpu_info()[1] or [])
_KERNEL_VARIABLES = (
    "ONEDNN_MAX_CPU_ISA",
    "ATEN_CPU_CAPABILITY",
    "MKL_CBWR",
    "MKL_ENABLE_INSTRUCTIONS",
)
# kernels another host under the same CPU name would choose, asked of this one (it can only be
# asked for less than it has): oneDNN's convolutions and ATen's vectorized kernels below AVX2
OTHER_HOST = {"ONEDNN_MAX_CPU_ISA": "SSE41", "ATEN_CPU_CAPABILITY": "default"}


def _smoke_checkpoints(tmp_path, name, host, deterministic):
    """A smoke run of the main app in a fresh process; the SHA-256 of each checkpoint file."""
    import hashlib
    import os

    env = {k: v for k, v in os.environ.items() if k not in _KERNEL_VARIABLES}
    env.pop("TORCHRL_DADP_DETERMINISTIC", None)
    env.update(host)
    run = tmp_path / name
    args = [
        sys.executable,
        str(Path(__file__).resolve().parents[1] / "examples" / "dadp" / "dadp.py"),
        "preset=smoke",
        "threads=1",
        "eval.episodes=1",
        "eval.variants=[diffuser]",
        "eval.check_plans=0",
        f"data.cache={tmp_path / 'cache'}",
        f"hydra.run.dir={run}",
    ] + (["deterministic=true"] if deterministic else [])
    out = subprocess.run(args, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    files = sorted((run / "checkpoints").glob("*.pt"))
    assert [f.name for f in files] == ["diffusion.pt", "forward.pt", "inverse.pt"]
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}


@pytest.mark.skipif(not _X86_AVX2, reason="the mode pins x86-64 AVX2 kernels")
def test_deterministic_mode_trains_the_same_checkpoints_under_another_hosts_kernels(tmp_path):
    """In deterministic mode the smoke run's checkpoint files are bit-equal whichever kernels the
    host would choose; by default they are not (the check that the other kernels are real)."""
    det_here = _smoke_checkpoints(tmp_path, "det_here", {}, True)
    det_other = _smoke_checkpoints(tmp_path, "det_other", OTHER_HOST, True)
    assert det_here == det_other
    default_here = _smoke_checkpoints(tmp_path, "here", {}, False)
    default_other = _smoke_checkpoints(tmp_path, "other", OTHER_HOST, False)
    assert default_here["diffusion.pt"] != default_other["diffusion.pt"]
    assert default_here["diffusion.pt"] != det_here["diffusion.pt"]  # the pins change kernels here


_TOO_LATE = """
import tensordict, torch  # ATen's and MKL's kernels are chosen here
from torchrl_dadp import runtime
try:
    runtime.deterministic()
except RuntimeError as err:
    print("ERROR", err)
print(runtime.is_deterministic())
"""

_IN_TIME = """
import torchrl_dadp, torch, json  # TORCHRL_DADP_DETERMINISTIC=1: the kernels pinned at import
from torchrl_dadp import runtime
record = runtime.deterministic()
x = torch.nn.functional.conv1d(torch.ones(16, 32, 64), torch.ones(32, 32, 5))
print(json.dumps([record, runtime.machine_record()["kernels"], runtime.is_deterministic()]))
"""


@pytest.mark.skipif(not _X86_AVX2, reason="the mode pins x86-64 AVX2 kernels")
def test_deterministic_names_the_libraries_that_chose_too_early_and_how_to_fix_it():
    import json
    import os

    env = {k: v for k, v in os.environ.items() if k not in _KERNEL_VARIABLES}
    env.pop("TORCHRL_DADP_DETERMINISTIC", None)
    late = subprocess.run(
        [sys.executable, "-c", _TOO_LATE], env=env, capture_output=True, text=True, timeout=300
    )
    assert late.returncode == 0, late.stderr[-3000:]
    error, flag = late.stdout.strip().splitlines()
    assert error.startswith("ERROR deterministic(): too late in this process: MKL's code path")
    assert "TORCHRL_DADP_DETERMINISTIC=1" in error and "MKL_CBWR=COMPATIBLE,STRICT" in error
    assert flag == "False"
    env["TORCHRL_DADP_DETERMINISTIC"] = "1"
    ok = subprocess.run(
        [sys.executable, "-c", _IN_TIME], env=env, capture_output=True, text=True, timeout=300
    )
    assert ok.returncode == 0, ok.stderr[-3000:]
    record, kernels, flag = json.loads(ok.stdout.strip().splitlines()[-1])
    pinned = {
        "aten": "AVX2",
        "onednn": "jit:avx2",
        "mkl": "COMPATIBLE,STRICT",
        "deterministic": True,
    }
    assert record == kernels == pinned and flag is True


def test_deterministic_env_values():
    from torchrl_dadp import _kernels

    for value in ("1", "true", "On", " yes "):
        assert _kernels.requested({"TORCHRL_DADP_DETERMINISTIC": value})
    for value in ("", "0", "false", "OFF", "no"):
        assert not _kernels.requested({"TORCHRL_DADP_DETERMINISTIC": value})
    assert not _kernels.requested({})
    with pytest.raises(ValueError, match="TORCHRL_DADP_DETERMINISTIC='2': expected 1/true"):
        _kernels.requested({"TORCHRL_DADP_DETERMINISTIC": "2"})
    environ = {"ONEDNN_MAX_CPU_ISA": "AVX512_CORE"}
    assert _kernels.pin_environment(environ) == {
        "ATEN_CPU_CAPABILITY": None,
        "ONEDNN_MAX_CPU_ISA": "AVX512_CORE",
        "MKL_CBWR": None,
    }
    assert environ == _kernels.PINNED_KERNELS


def test_machine_record_names_the_cpu_generation_kernels_and_variables(monkeypatch):
    monkeypatch.setenv("OMP_PROC_BIND", "close")
    record = runtime.machine_record()
    if sys.platform.startswith("linux"):
        cpu = record["cpu_id"]
        assert set(cpu) == {"vendor", "family", "model", "stepping"}
        assert isinstance(cpu["family"], int) and isinstance(cpu["model"], int)
    kernels = record["kernels"]
    assert kernels["aten"] == torch_capability()
    assert kernels["deterministic"] is runtime.is_deterministic()
    if torch_has_onednn():
        assert kernels["onednn"] and ":" in kernels["onednn"]  # e.g. jit:avx2
    assert record["environment"]["OMP_PROC_BIND"] == "close"
    assert set(record["environment"]) == set(runtime.RECORDED_ENVIRONMENT)


def torch_capability():
    import torch

    return torch.backends.cpu.get_cpu_capability()


def torch_has_onednn():
    import torch

    return torch.backends.mkldnn.is_available()


class _FakeMKL:
    """MKL's cbwr pair: ``branch`` is what get answers; set changes it unless ``frozen``."""

    def __init__(self, branch: int, frozen: bool = False):
        self.branch, self.frozen = branch, frozen

    def get(self, _):
        return self.branch

    def set(self, value):
        if not self.frozen:
            self.branch = value
        return 0  # "success", whatever it did: the mode must read it back


_PINNED_MKL = runtime._MKL_CBWR_PINNED


@pytest.mark.parametrize(
    "aten, onednn, mkl, refused",
    [
        ("AVX2", "jit:avx2", _FakeMKL(_PINNED_MKL), None),
        ("AVX2", None, _FakeMKL(2), None),  # no oneDNN in this torch; MKL set from AUTO
        ("AVX2", "jit:sse41", _FakeMKL(_PINNED_MKL), "oneDNN's convolutions run jit:sse41"),
        ("AVX2", "jit:avx512_core", _FakeMKL(_PINNED_MKL), "run jit:avx512_core, not an avx2"),
        ("AVX2", "gemm:jit", _FakeMKL(_PINNED_MKL), "oneDNN's convolutions run gemm:jit"),
        ("DEFAULT", "jit:avx2", _FakeMKL(_PINNED_MKL), "ATen's vectorized kernels run DEFAULT"),
        ("AVX512", "jit:avx2", _FakeMKL(_PINNED_MKL), "ATen's vectorized kernels run AVX512"),
        ("AVX2", "jit:avx2", _FakeMKL(2, frozen=True), "MKL's code path is AUTO"),
        ("AVX2", "jit:avx2", _FakeMKL(10, frozen=True), "MKL's code path is AVX2"),
        ("AVX2", "jit:avx2", _FakeMKL(3, frozen=True), "MKL's code path is COMPATIBLE"),
        ("AVX2", "jit:avx2", None, "MKL is not found"),
        ("AVX2", "jit:avx2", "no mkl", "MKL is not in this build"),
    ],
)
def test_deterministic_reads_back_every_kernel_it_pinned(monkeypatch, aten, onednn, mkl, refused):
    """Each library alone at another kernel than the pin (faked: this process has chosen its
    own), MKL included: the mode refuses naming it, or returns the pinned record; a set call
    that "succeeds" without changing MKL's branch is caught by the read-back."""
    import torch

    for key in runtime._kernels.PINNED_KERNELS:
        monkeypatch.setenv(key, "unset-by-test")  # restored after deterministic() pins them
    monkeypatch.setattr(runtime, "_DETERMINISTIC", False)
    monkeypatch.setattr(runtime, "_cpu_info", lambda: ("test", ["avx2"]))
    monkeypatch.setattr(runtime.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: aten)
    monkeypatch.setattr(runtime, "_onednn_convolution", lambda: onednn)
    monkeypatch.setattr(torch.backends.mkl, "is_available", lambda: mkl != "no mkl")
    pair = (mkl.get, mkl.set) if isinstance(mkl, _FakeMKL) else None
    monkeypatch.setattr(runtime, "_mkl_cbwr", lambda: pair)
    if refused is None:
        record = runtime.deterministic()
        assert record == {
            "aten": "AVX2",
            "onednn": onednn,
            "mkl": "COMPATIBLE,STRICT",
            "deterministic": True,
        }
        return
    with pytest.raises(RuntimeError, match=re.escape(refused)) as err:
        runtime.deterministic()
    assert runtime.is_deterministic() is False
    if "too late" in str(err.value):  # that library alone is named
        assert str(err.value).split(" (expected")[0].count("; ") == 0, err.value


# each library lowered alone in a real process, before torchrl_dadp is imported (the others at
# their pins): the mode must refuse it (MKL chosen too early for real: the too-late test above)
_LOWERED = """
import os, torch, json
import tensordict  # ATen and MKL choose here
torch.nn.functional.conv1d(torch.ones(1, 4, 8), torch.ones(4, 4, 3))  # oneDNN chooses here
from torchrl_dadp import runtime
try:
    runtime.deterministic()
    print("ACCEPTED", json.dumps(runtime.kernel_record()))
except RuntimeError as err:
    print("REFUSED", err)
"""


@pytest.mark.skipif(not _X86_AVX2, reason="the mode pins x86-64 AVX2 kernels")
@pytest.mark.parametrize(
    "lowered, named",
    [
        ({"ONEDNN_MAX_CPU_ISA": "SSE41"}, "oneDNN's convolutions run jit:sse41"),
        ({"ATEN_CPU_CAPABILITY": "default"}, "ATen's vectorized kernels run DEFAULT"),
    ],
)
def test_deterministic_refuses_a_process_with_one_library_lowered(lowered, named):
    import os

    env = {k: v for k, v in os.environ.items() if k not in _KERNEL_VARIABLES}
    env.pop("TORCHRL_DADP_DETERMINISTIC", None)
    env.update(runtime._kernels.PINNED_KERNELS)
    env.update(lowered)
    out = subprocess.run(
        [sys.executable, "-c", _LOWERED], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    verdict = out.stdout.strip().splitlines()[-1]
    assert verdict.startswith("REFUSED deterministic(): too late") and named in verdict, verdict
