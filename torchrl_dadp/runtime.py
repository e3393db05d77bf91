"""Process-level settings that make planning on a CPU faster.

A reverse chain allocates and frees a few hundred activations of a few hundred KB per denoising
step (the U-Net's forward, J's forward and backward). glibc gives freed memory at the top of the
heap back to the kernel once more than ``M_TRIM_THRESHOLD`` is free, so the next step's
allocations fault their pages in again. :func:`keep_freed_memory` raises that threshold (and
fixes the mmap threshold at glibc's maximum), so the process keeps its working set;
``python benchmarks/bench_allocator.py`` measures a plan both ways in one run. Like
``LD_PRELOAD``-ing jemalloc or tcmalloc (the usual advice for PyTorch on CPU), this changes the
whole process, so the library never calls it on import: the example apps call it at start-up
(config key ``keep_freed_memory``).
"""

from __future__ import annotations

import ctypes
import ctypes.util

import torch

__all__ = [
    "RUN_LOCK",
    "RunFolderInUse",
    "keep_freed_memory",
    "resolve_device",
    "run_app",
    "start_process",
]

_M_TRIM_THRESHOLD = -1  # <malloc.h>
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc refuses larger values on 64-bit systems


def keep_freed_memory(
    trim_threshold: int = 1 << 30, mmap_threshold: int = _MMAP_THRESHOLD_MAX
) -> bool:
    """Tell glibc's malloc to keep up to ``trim_threshold`` bytes of freed memory in the process.

    Allocations below ``mmap_threshold`` bytes come from the heap (which is kept) instead of
    their own ``mmap`` (which is unmapped on free). Returns ``True`` when both settings were
    accepted, ``False`` where the C library is not glibc (macOS, musl, Windows): nothing changes there.

    Examples:
        >>> keep_freed_memory() in (True, False)
        True
    """
    if trim_threshold < 0 or not 0 <= mmap_threshold <= _MMAP_THRESHOLD_MAX:
        raise ValueError(
            f"expected trim_threshold >= 0 and 0 <= mmap_threshold <= {_MMAP_THRESHOLD_MAX}, "
            f"got {trim_threshold} and {mmap_threshold}"
        )
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    trim = min(trim_threshold, 2**31 - 1)
    return bool(mallopt(_M_TRIM_THRESHOLD, trim)) and bool(
        mallopt(_M_MMAP_THRESHOLD, mmap_threshold)
    )


def resolve_device(name: str | None) -> torch.device:
    """A ``device`` setting as a torch device: ``auto`` (CUDA when available, else the CPU), ``cpu``,
    ``cuda``, ``cuda:1``, ..., ``mps`` (Apple silicon). A device this machine does not have is a
    ``ValueError`` naming it.

    Examples:
        >>> resolve_device("cpu")
        device(type='cpu')
        >>> resolve_device("tpu9")
        Traceback (most recent call last):
        ...
        ValueError: device='tpu9': not a torch device (expected auto, cpu, cuda, cuda:<index> or mps)
    """
    name = str(name or "cpu")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError as err:
        raise ValueError(
            f"device={name!r}: not a torch device (expected auto, cpu, cuda, cuda:<index> or mps)"
        ) from err
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device={name!r}: CUDA is not available on this machine (use device=cpu)"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(
                f"device={name!r}: this machine has {torch.cuda.device_count()} CUDA devices"
            )
    elif device.type == "mps":
        if not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
            raise ValueError(
                f"device={name!r}: Apple's MPS is not available on this machine (use device=cpu)"
            )
    elif device.type != "cpu":
        raise ValueError(f"device={name!r}: only cpu, cuda and mps devices are supported")
    return device


def start_process(
    *, threads: int, seed: int, device: str | None = "cpu", keep_memory: bool = True
) -> torch.device:
    """An app's process settings, in the apps' order: ``threads`` for torch, glibc keeping freed
    memory (:func:`keep_freed_memory`, faster planning on CPU), the global seed; returns
    :func:`resolve_device` of ``device``."""
    torch.set_num_threads(threads)
    if keep_memory:
        keep_freed_memory()  # benchmarks/bench_allocator.py
    torch.manual_seed(seed)
    return resolve_device(device)


class RunFolderInUse(RuntimeError):
    """Another process holds the run folder (two apps would share their trainer states)."""


RUN_LOCK = ".run.lock"


def run_app(run, *args, lock: bool = True) -> None:
    """``run(*args)``, where bad input (a ``ValueError``: a bad setting, a dataset or checkpoint
    error; a missing file) ends the process with one line naming it on stderr and exit status 2;
    anything else is a bug and keeps its traceback. The apps' ``main``.

    With ``lock`` the run folder (the working directory, Hydra's ``hydra.run.dir``) is held for
    the whole run through a lock file there (:data:`RUN_LOCK`, released when the process ends,
    also by a kill): a second app started in the same folder ends at once with one ``error:``
    line instead of training into the first one's trainer states."""
    import contextlib
    import os
    import sys

    from filelock import FileLock, Timeout

    try:
        with contextlib.ExitStack() as stack:
            if lock:
                path = os.path.join(os.getcwd(), RUN_LOCK)
                try:
                    stack.enter_context(FileLock(path, timeout=0))
                except Timeout:
                    raise RunFolderInUse(
                        f"{os.getcwd()} is in use by another run (it holds {path}); wait for it "
                        "to end, or use another run folder (hydra.run.dir=...)"
                    ) from None
            run(*args)
    except (ValueError, FileNotFoundError, RunFolderInUse) as err:  # DatasetError, CheckpointError
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
