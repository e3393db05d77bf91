"""Process-level settings that make planning on a CPU faster.

A reverse chain allocates and frees a few hundred activations of a few hundred KB per denoising
step (the U-Net's forward, J's forward and backward). glibc gives freed memory at the top of the
heap back to the kernel once more than ``M_TRIM_THRESHOLD`` is free, so the next step's
allocations fault their pages in again. :func:`keep_freed_memory` raises that threshold (and
fixes the mmap threshold at glibc's maximum), so the process keeps its working set;
a plan measured both ways in one run was ×1.01–1.08 faster (docs/performance.md). Like
``LD_PRELOAD``-ing jemalloc or tcmalloc (the usual advice for PyTorch on CPU), this changes the
whole process, so the library never calls it on import: the example apps call it at start-up
(config key ``keep_freed_memory``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import platform
import sys
import tempfile
from importlib import metadata

import torch

from torchrl_dadp import _kernels
from torchrl_dadp._checks import is_finite_non_negative

__all__ = [
    "JOB_PRIORITY_ENV",
    "JOB_SLOTS_ENV",
    "JobSlots",
    "RUN_LOCK",
    "RUN_WAIT_ENV",
    "RunFolderInUse",
    "deterministic",
    "is_deterministic",
    "keep_freed_memory",
    "kernel_record",
    "machine_record",
    "resolve_device",
    "run_app",
    "eval_seed",
    "start_process",
    "sweep_jobs",
    "DEFAULT_THREADS",
    "RECORDED_CPU_FLAGS",
    "set_threads",
    "job_threads",
    "threads_per_job",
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


RECORDED_PACKAGES = ("torch", "torchrl", "tensordict", "numpy", "mujoco", "gymnasium", "h5py")
# the instruction sets that pick oneDNN's and MKL's kernels (a virtual machine's CPU model name
# is often only the vendor's family, "AMD EPYC", whichever host it runs on)
#: The CPU flags :func:`machine_record` records (those that choose torch's CPU kernels).
RECORDED_CPU_FLAGS = (
    "avx2",
    "fma",
    "avx512f",
    "avx512_bf16",
    "avx512_vnni",
    "amx_tile",
    "amx_bf16",
)


def machine_record() -> dict:
    """What produced a run's numbers: package versions, the CPU and the kernels torch dispatches to.

    One command gives the same scores twice on one machine and stack; on another CPU (or another
    host under the same virtual CPU's name) float kernels may round differently and the episodes
    diverge, so the apps write this beside their scores (``results.json``'s ``machine``).
    ``cpu_capability`` is ATen's dispatch level (``torch.backends.cpu.get_cpu_capability()``:
    ``"DEFAULT"``, ``"AVX2"``, ``"AVX512"``, ...), ``cpu_flags`` which of
    :data:`RECORDED_CPU_FLAGS` the CPU has (Linux; ``None`` elsewhere); a package that is not
    installed is ``None``.

    Examples:
        >>> record = machine_record()
        >>> record["packages"]["torch"] == torch.__version__, record["threads"] == torch.get_num_threads()
        (True, True)
    """
    packages = {}
    for name in RECORDED_PACKAGES:
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            packages[name] = None
    packages["torch"] = torch.__version__  # the build string (+cpu, +cu128), not only the release
    cpu, flags = _cpu_info()
    return {
        "python": platform.python_version(),
        "packages": packages,
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_id": _cpu_id(),
        "cpu_flags": flags,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "kernels": kernel_record(),
        "environment": {key: os.environ.get(key) for key in RECORDED_ENVIRONMENT},
        "threads": torch.get_num_threads(),
        "threads_at_start": _START_THREADS,  # set by start_process / set_threads (None: never)
    }


# the variables that change the kernels or the threads of torch's CPU libraries
RECORDED_ENVIRONMENT = (
    _kernels.DETERMINISTIC_ENV,
    "ATEN_CPU_CAPABILITY",
    "ONEDNN_MAX_CPU_ISA",
    "DNNL_MAX_CPU_ISA",
    "ONEDNN_DEFAULT_FPMATH_MODE",
    "MKL_CBWR",
    "MKL_ENABLE_INSTRUCTIONS",
    "MKL_NUM_THREADS",
    "MKL_DYNAMIC",
    "OMP_NUM_THREADS",
    "OMP_DYNAMIC",
    "OMP_PROC_BIND",
    "OMP_PLACES",
    "KMP_AFFINITY",
)


def _cpu_id() -> dict | None:
    """The CPU's vendor, family, model and stepping (``/proc/cpuinfo``; ``None`` elsewhere): what
    tells two generations sold under one model name apart (AMD family 25 is Zen 3 and 4, 26 Zen 5)."""
    keys = {"vendor_id": "vendor", "cpu family": "family", "model": "model", "stepping": "stepping"}
    found = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                name = keys.get(key.strip())
                if name and name not in found:
                    value = value.strip()
                    found[name] = int(value) if value.isdigit() else value
                if len(found) == len(keys) or (not line.strip() and found):
                    break
    except OSError:
        return None
    return found or None


# MKL's conditional numerical reproducibility (mkl_cbwr_get / mkl_cbwr_set; mkl_cbwr.h)
_MKL_CBWR_BRANCHES = {
    1: "OFF",
    2: "AUTO",
    3: "COMPATIBLE",
    4: "SSE2",
    6: "SSSE3",
    7: "SSE4_1",
    8: "SSE4_2",
    9: "AVX",
    10: "AVX2",
    12: "AVX512",
    14: "AVX512_E1",
}
_MKL_CBWR_STRICT = 0x10000


def _mkl_value(setting: str) -> int:
    """``"COMPATIBLE,STRICT"`` (``MKL_CBWR``'s syntax) as mkl_cbwr_set's integer."""
    branch, *flags = setting.split(",")
    code = {name: value for value, name in _MKL_CBWR_BRANCHES.items()}[branch]
    return code | (_MKL_CBWR_STRICT if "STRICT" in flags else 0)


_MKL_CBWR_PINNED = _mkl_value(_kernels.PINNED_KERNELS["MKL_CBWR"])


@functools.cache
def _mkl_cbwr():
    """MKL's ``(get, set)`` reproducibility functions from libtorch_cpu (MKL is linked into it),
    or ``None`` (a build without MKL, another platform)."""
    try:
        lib = ctypes.CDLL(os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so"))
        get, put = lib.mkl_serv_cbwr_get, lib.mkl_serv_cbwr_set
    except (OSError, AttributeError):
        return None
    get.argtypes, get.restype = [ctypes.c_int], ctypes.c_int
    put.argtypes, put.restype = [ctypes.c_int], ctypes.c_int
    return get, put


def _mkl_branch(value: int) -> str:
    name = _MKL_CBWR_BRANCHES.get(value & 0xFFFF, str(value & 0xFFFF))
    return name + (",STRICT" if value & _MKL_CBWR_STRICT else "")


def _onednn_convolution() -> str | None:
    """The kernel oneDNN runs a float convolution with in this process (its verbose line's
    implementation, e.g. ``jit:avx2``, ``brg_conv_fwd:avx512_core``), or ``None`` when torch has
    no oneDNN. The probe runs one small convolution with oneDNN's verbose output (written to the
    process's standard output) sent to a temporary file; it fixes oneDNN's ISA if nothing had."""
    if not torch.backends.mkldnn.is_available():
        return None
    x, w = torch.zeros(16, 32, 64), torch.zeros(32, 32, 5)
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with tempfile.TemporaryFile() as f:
            os.dup2(f.fileno(), 1)
            try:
                with torch.no_grad(), torch.backends.mkldnn.verbose(1):
                    torch.nn.functional.conv1d(x, w, padding=2)
            finally:
                os.dup2(saved, 1)
            f.seek(0)
            text = f.read().decode(errors="replace")
    finally:
        os.close(saved)
    for line in text.splitlines():
        fields = line.split(",")
        if "convolution" in fields and "exec" in fields:
            return fields[fields.index("convolution") + 1]
    return None


def kernel_record() -> dict:
    """The kernels torch's CPU libraries run in this process: ATen's vectorized kernels
    (``aten``), oneDNN's convolution kernel (``onednn``, probed with one small convolution),
    MKL's code path (``mkl``: ``OFF`` picks by CPU, ``COMPATIBLE`` runs alike everywhere) and
    whether :func:`deterministic` pinned them (``deterministic``)."""
    return {
        "aten": torch.backends.cpu.get_cpu_capability(),
        "onednn": _onednn_convolution(),
        "mkl": _mkl_state(),
        "deterministic": _DETERMINISTIC,
    }


MKL_NOT_BUILT = "not in this build"
MKL_NOT_FOUND = "not found (torch links MKL; mkl_serv_cbwr_get/set are not among its symbols)"


def _mkl_state() -> str:
    """MKL's code path read back from MKL itself (e.g. ``COMPATIBLE,STRICT``), or why it cannot
    be: :data:`MKL_NOT_BUILT`, :data:`MKL_NOT_FOUND`."""
    if not torch.backends.mkl.is_available():
        return MKL_NOT_BUILT
    cbwr = _mkl_cbwr()
    return _mkl_branch(cbwr[0](-1)) if cbwr else MKL_NOT_FOUND


_DETERMINISTIC = False


def is_deterministic() -> bool:
    """Whether :func:`deterministic` pinned this process's kernels."""
    return _DETERMINISTIC


def deterministic() -> dict:
    """Pin the CPU kernels so that training and planning give the same bits on any x86-64 host.

    ATen's vectorized kernels run AVX2, oneDNN's convolutions at most AVX2 and MKL its
    ``COMPATIBLE`` branch (``torchrl_dadp._kernels.PINNED_KERNELS``, also set in
    ``os.environ`` for child processes), whatever the host offers. The bits still depend on the
    thread count (a fixed part of a run's settings, kept by :func:`set_threads`) and on the
    package versions; CUDA is not covered. The cost is the speed of wider kernels on hosts that
    have them (AVX-512); ``python benchmarks/determinism.py`` measures both.

    The libraries choose once per process, ATen and MKL when tensordict or torchrl is first
    imported (torch alone leaves them open): set ``TORCHRL_DADP_DETERMINISTIC=1`` in the
    environment and import ``torchrl_dadp`` before them (its import pins the kernels; the apps'
    ``deterministic=true`` does this), or start Python with the pinned variables. A library that
    already chose other kernels is a ``RuntimeError`` naming it: each library's kernel is read
    back after the pins and must equal them (ATen's capability, oneDNN's dispatched convolution,
    MKL's branch from MKL itself; a torch without MKL, or whose MKL cannot be read back, is
    refused too). Returns :func:`kernel_record`.
    """
    global _DETERMINISTIC
    if platform.machine().lower() not in ("x86_64", "amd64"):
        raise RuntimeError(
            f"deterministic(): the mode pins x86-64 kernels; this machine is {platform.machine()}"
        )
    flags = _cpu_info()[1]
    if flags is not None and "avx2" not in flags:
        raise RuntimeError("deterministic(): the mode pins AVX2 kernels; this CPU has no AVX2")
    _kernels.pin_environment()
    late = []
    cbwr = _mkl_cbwr() if torch.backends.mkl.is_available() else None
    if cbwr is not None and cbwr[0](-1) != _MKL_CBWR_PINNED:
        cbwr[1](_MKL_CBWR_PINNED)  # refused (a mode change failure) once MKL has chosen
    mkl = _mkl_state()  # read back from MKL, whatever the set call answered
    if mkl in (MKL_NOT_BUILT, MKL_NOT_FOUND):
        raise RuntimeError(
            f"deterministic(): MKL is {mkl}: its code path (torch's Linear layers) cannot be "
            "pinned or read back, so the mode cannot vouch for it; it needs a torch with MKL "
            "(the supported stack: torch==2.13.0 for x86-64)"
        )
    if mkl != _kernels.PINNED_KERNELS["MKL_CBWR"]:
        late.append(f"MKL's code path is {mkl}" + (" (OFF: by CPU)" if mkl == "OFF" else ""))
    aten = torch.backends.cpu.get_cpu_capability()
    if aten != _kernels.PINNED_KERNELS["ATEN_CPU_CAPABILITY"].upper():
        late.append(f"ATen's vectorized kernels run {aten}")
    onednn = _onednn_convolution()  # None: this torch has no oneDNN (ATen's own convolutions)
    isa = _kernels.PINNED_KERNELS["ONEDNN_MAX_CPU_ISA"].lower()
    if onednn is not None and onednn.rpartition(":")[2] != isa:
        late.append(f"oneDNN's convolutions run {onednn}, not an {isa} kernel")
    if late:
        pins = " ".join(f"{key}={value}" for key, value in _kernels.PINNED_KERNELS.items())
        raise RuntimeError(
            "deterministic(): too late in this process: "
            + "; ".join(late)
            + " (expected AVX2 and MKL's COMPATIBLE branch). ATen and MKL choose when tensordict "
            + "or torchrl is first imported: import torchrl_dadp before them with "
            + f"{_kernels.DETERMINISTIC_ENV}=1 set, or start Python with {pins}"
        )
    _DETERMINISTIC = True
    return kernel_record()


def _cpu_info() -> tuple[str, list[str] | None]:
    """The CPU's model name and recorded flags (``/proc/cpuinfo``; elsewhere
    ``platform.processor()`` and ``None``)."""
    model, flags = None, None
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and model is None:
                    model = value.strip()
                elif key.strip() == "flags" and flags is None:
                    have = set(value.split())
                    flags = [flag for flag in RECORDED_CPU_FLAGS if flag in have]
                if model is not None and flags is not None:
                    break
    except OSError:
        pass
    return model or platform.processor() or platform.machine(), flags


def eval_seed(eval_seed: int | None, seed: int) -> int:
    """The apps' evaluation seed: ``eval.seed``, or ``1000 * seed`` when it is ``None`` (each
    training seed its own episodes, docs/protocol.md; training seed 0 evaluates on 0).

    Examples:
        >>> eval_seed(None, 2), eval_seed(100, 2)
        (2000, 100)
    """
    return 1000 * int(seed) if eval_seed is None else int(eval_seed)


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity: a Slurm allocation's, a ``taskset``'s)."""
    import os

    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def sweep_jobs(launcher=None) -> int:
    """How many jobs of a sweep run at once on this machine: the machine's job slots where
    :data:`JOB_SLOTS_ENV` sets them (:class:`JobSlots`: sweeps that share this machine), else a
    local launcher's ``n_jobs`` (Hydra's joblib launcher; joblib's negative values count back
    from the CPUs: -1 all of them), 1 for a launcher with no ``n_jobs`` (a Slurm job has its own
    CPUs) or a single run.

    Examples:
        >>> sweep_jobs({"n_jobs": 2}), sweep_jobs({"partition": "gpu"}), sweep_jobs(None)
        (2, 1, 1)
    """
    slots = JobSlots.from_env()
    if slots is not None and launcher is not None:
        return slots.slots
    n_jobs = None if launcher is None else launcher.get("n_jobs")
    if n_jobs is None:
        return 1
    n_jobs = int(n_jobs)
    return max(1, usable_cpus() + 1 + n_jobs if n_jobs < 0 else n_jobs)


#: :func:`job_threads` outside a cluster job: the thread count of the documented runs.
DEFAULT_THREADS = 2


def job_threads(threads: int | None = None, launcher=None) -> int:
    """The torch threads of an app's job: ``threads`` when set, else the CPUs the job was
    allotted: Slurm's ``SLURM_CPUS_PER_TASK``, else the launcher's ``cpus_per_task`` (submitit's
    local executor, which sets no variable), else :data:`DEFAULT_THREADS` (at most the usable
    CPUs): an unallotted run keeps the thread count whose floats the docs report.

    Examples:
        >>> job_threads(3), job_threads(None, {"cpus_per_task": 8})
        (3, 8)
        >>> job_threads(None, {"n_jobs": 2}) == min(DEFAULT_THREADS, usable_cpus())
        True
    """
    import os

    if threads is not None:
        return threads
    slurm = os.environ.get("SLURM_CPUS_PER_TASK")
    if slurm:
        try:
            return max(1, int(slurm))
        except ValueError:
            raise ValueError(
                f"SLURM_CPUS_PER_TASK={slurm!r}: expected an integer (the job's CPUs)"
            ) from None
    allotted = None if launcher is None else launcher.get("cpus_per_task")
    if allotted:
        return int(allotted)
    return min(DEFAULT_THREADS, usable_cpus())


def threads_per_job(threads: int, jobs: int = 1) -> int:
    """``threads``, or fewer where ``jobs`` processes at that many threads each would ask for
    more threads than the CPUs this process may use: two torch processes of two threads on two
    cores slow small ops down up to 50×, so a sweep of 2 jobs on 2 cores runs each at 1.

    Examples:
        >>> threads_per_job(2, jobs=1) == min(2, usable_cpus())
        True
        >>> threads_per_job(8, jobs=10**6)
        1
    """
    if not (isinstance(threads, int) and threads >= 1):
        raise ValueError(f"threads must be an int >= 1, got {threads!r}")
    return max(1, min(threads, usable_cpus() // max(1, jobs)))


_START_THREADS: int | None = None  # what start_process set (machine_record's threads_at_start)


def set_threads(threads: int) -> int:
    """``torch.set_num_threads(threads)``, and TorchRL's thread-pool default with it: TorchRL's
    batched envs set ``min(torchrl._THREAD_POOL_INIT, threads + workers)`` threads when they close,
    which would raise a one-thread process to its import-time default (the machine's cores)
    after its first batched evaluation. Returns ``threads``.

    Examples:
        >>> import torchrl
        >>> n = torch.get_num_threads()
        >>> set_threads(1), torch.get_num_threads(), torchrl._THREAD_POOL_INIT
        (1, 1, 1)
        >>> _ = set_threads(n)
    """
    global _START_THREADS
    if not (isinstance(threads, int) and threads >= 1):
        raise ValueError(f"threads must be an int >= 1, got {threads!r}")
    torch.set_num_threads(threads)
    import torchrl

    torchrl._THREAD_POOL_INIT = threads
    _START_THREADS = threads
    return threads


def start_process(
    *,
    threads: int,
    seed: int,
    device: str | None = "cpu",
    keep_memory: bool = True,
    jobs: int = 1,
    deterministic_kernels: bool = False,
) -> torch.device:
    """An app's process settings, in the apps' order: ``threads`` for torch (fewer when ``jobs``
    processes of a sweep share this machine: :func:`threads_per_job`), glibc keeping freed memory
    (:func:`keep_freed_memory`, faster planning on CPU), the global seed; returns
    :func:`resolve_device` of ``device``.

    The thread count is also TorchRL's thread-pool default (``torchrl._THREAD_POOL_INIT``, which
    a batched env's ``close()`` raises the count back to) and :func:`machine_record`'s
    ``threads_at_start``, so a process keeps the threads it was given after its evaluations.
    ``deterministic_kernels`` (the apps' ``deterministic``) first pins the CPU kernels
    (:func:`deterministic`), and so does ``TORCHRL_DADP_DETERMINISTIC=1``."""
    if deterministic_kernels or _kernels.requested():
        deterministic()
    set_threads(threads if jobs <= 1 else threads_per_job(threads, jobs))
    if keep_memory:
        keep_freed_memory()  # docs/performance.md
    torch.manual_seed(seed)
    return resolve_device(device)


#: ``"FOLDER:SLOTS"``: the sweep jobs of this machine share ``SLOTS`` job slots (:class:`JobSlots`).
JOB_SLOTS_ENV = "TORCHRL_DADP_JOB_SLOTS"
#: The priority of a sweep's jobs in the :class:`JobSlots` queue (its place in its table script).
JOB_PRIORITY_ENV = "TORCHRL_DADP_JOB_PRIORITY"


class JobSlots:
    """``slots`` job slots shared by every process on this machine that uses ``folder``: sweeps
    of several apps started at once run at most ``slots`` jobs at a time, in one queue, as one
    would schedule them by hand (the DADP sweep's planners first, then the baselines), with no
    core left idle while a sweep waits for its last job.

    A job takes a ticket in ``folder/queue`` named by its ``(priority, order)`` (lower first:
    :data:`JOB_PRIORITY_ENV`, the sweep's place in its table script, then the job's number in
    its sweep), writes ``priority order pid`` to ``folder/registered`` (the script starts its
    next sweep once this one's jobs are queued), waits until its ticket is the first, then holds
    one of the lock files ``folder/slot<k>.lock`` until it ends. A lock is released when its
    process ends, also by a kill, and the tickets of processes that no longer run are dropped,
    so a crashed job blocks nothing. One machine only (the tickets name local process ids):
    Slurm has its own queue.

    A waiting job looks at the queue every ``poll`` seconds (a job starts at most that long
    after its turn comes; waiting costs a job 0.1–1 % of a core at 0.2 s).

    :data:`JOB_SLOTS_ENV` (``"FOLDER:SLOTS"``) turns it on for the apps' sweep jobs
    (:func:`run_app`; ``sota-check/common.sh`` sets it for ``JOBS`` > 1 on the local launcher).

    Examples:
        >>> import tempfile
        >>> slots = JobSlots(tempfile.mkdtemp(), 2)
        >>> with slots.hold() as k:
        ...     k
        0
    """

    def __init__(self, folder, slots: int, poll: float = 1.0):
        from pathlib import Path

        if not (isinstance(slots, int) and slots >= 1):
            raise ValueError(f"job slots must be an int >= 1, got {slots!r}")
        self.folder, self.slots, self.poll = Path(folder), slots, poll

    @classmethod
    def from_env(cls, environ=None) -> JobSlots | None:
        """The slots :data:`JOB_SLOTS_ENV` names (``"FOLDER:SLOTS"``), or ``None`` when unset."""
        import os

        value = (os.environ if environ is None else environ).get(JOB_SLOTS_ENV, "")
        if not value:
            return None
        folder, _, slots = value.rpartition(":")
        if not folder or not slots.isdigit() or int(slots) < 1:
            raise ValueError(
                f"{JOB_SLOTS_ENV}={value!r}: expected FOLDER:SLOTS, e.g. runs/.slots:2"
            )
        return cls(folder, int(slots))

    def _first_ticket(self, queue) -> str | None:
        """The first ticket of a process that still runs (the others are removed)."""
        import os

        for ticket in sorted(p.name for p in queue.iterdir()):
            try:
                os.kill(int(ticket.rsplit("-", 1)[1]), 0)
                return ticket
            except ProcessLookupError:
                (queue / ticket).unlink(missing_ok=True)
            except (ValueError, IndexError, PermissionError):
                return ticket  # not ours to judge: a foreign file, another user's process
        return None

    def hold(self, priority: int = 0, order: int = 0, logger=None):
        """A context manager: wait for this job's turn and a free slot, hold it inside
        (yields the slot's number), release it on exit."""
        import contextlib
        import os
        import time

        from filelock import FileLock, Timeout

        @contextlib.contextmanager
        def held():
            queue = self.folder / "queue"
            queue.mkdir(parents=True, exist_ok=True)
            ticket = queue / f"{int(priority):06d}-{int(order):09d}-{time.time_ns()}-{os.getpid()}"
            ticket.touch()
            with open(self.folder / "registered", "a") as log:  # one line: O_APPEND, atomic
                log.write(f"{int(priority)} {int(order)} {os.getpid()}\n")
            told = False
            try:
                while True:
                    if self._first_ticket(queue) == ticket.name:
                        for k in range(self.slots):
                            lock = FileLock(str(self.folder / f"slot{k}.lock"))
                            try:
                                lock.acquire(timeout=0)
                            except Timeout:
                                continue
                            ticket.unlink(missing_ok=True)
                            if logger is not None:
                                logger.info(f"job slot {k} of {self.slots} ({self.folder})")
                            try:
                                yield k
                            finally:
                                lock.release()
                            return
                    if logger is not None and not told:
                        logger.info(f"waiting for one of {self.slots} job slots ({self.folder})")
                        told = True
                    time.sleep(self.poll)
            finally:
                ticket.unlink(missing_ok=True)

        return held()


class RunFolderInUse(RuntimeError):
    """Another process holds the run folder (two apps would share their trainer states)."""


#: The lock file of a run folder in use (:func:`run_app`).
RUN_LOCK = ".run.lock"
#: Seconds a sweep job waits for a run folder that another run holds.
RUN_WAIT_ENV = "TORCHRL_DADP_RUN_WAIT"


def _run_wait_seconds() -> float:
    value = os.environ.get(RUN_WAIT_ENV, "86400")
    try:
        seconds = float(value)
    except ValueError:
        seconds = -1.0
    if not is_finite_non_negative(seconds):
        raise ValueError(f"{RUN_WAIT_ENV}={value!r}: expected a number of seconds >= 0")
    return seconds


def run_app(run, *args, lock: bool = True, job: int | None = None, logger=None) -> None:
    """``run(*args)``, where bad input (a ``ValueError``: a bad setting, a dataset or checkpoint
    error; a missing file) ends the process with one line naming it on stderr and exit status 2;
    anything else is a bug and keeps its traceback. The apps' ``main``.

    With ``lock`` the run folder (the working directory, Hydra's ``hydra.run.dir``) is held for
    the whole run through a lock file there (:data:`RUN_LOCK`, released when the process ends,
    also by a kill): a second app started in the same folder ends at once with one ``error:``
    line instead of training into the first one's trainer states.

    ``job`` (the run's number in its Hydra multirun; ``None``: a single run): the process is
    the launcher's, so nothing exits it. A job that finds its folder held waits for it (jobs of
    one sweep that share a run folder, e.g. evaluations of one training, run one after the
    other), saying so on stderr and in ``logger``, for at most :data:`RUN_WAIT_ENV` seconds (a
    day by default; then :class:`RunFolderInUse`); where :data:`JOB_SLOTS_ENV` is set it then waits for a job slot of the machine
    (:class:`JobSlots`, queued by :data:`JOB_PRIORITY_ENV` and ``job``); an error is written to
    ``logger`` (the job's log file in its folder: the traceback, or the one line of bad input)
    and raised, so that the launcher records the job as failed and the sweep goes on."""
    import contextlib
    import os
    import sys

    from filelock import FileLock, Timeout

    sweep = job is not None
    try:
        with contextlib.ExitStack() as stack:
            if lock:
                path = os.path.join(os.getcwd(), RUN_LOCK)
                if os.path.exists(path) and not os.path.isfile(path):
                    raise ValueError(
                        f"{path} is not a lock file (a folder or another kind of file): remove "
                        "it, or use another run folder (hydra.run.dir=...)"
                    )
                try:
                    stack.enter_context(FileLock(path, timeout=0))
                except Timeout:
                    if not sweep:
                        raise RunFolderInUse(
                            f"{os.getcwd()} is in use by another run (it holds {path}); wait "
                            "for it to end, or use another run folder (hydra.run.dir=...)"
                        ) from None
                    wait = _run_wait_seconds()
                    message = (
                        f"waiting for {os.getcwd()}: another run holds it ({path}); up to "
                        f"{wait:.0f} s ({RUN_WAIT_ENV})"
                    )
                    print(message, file=sys.stderr, flush=True)
                    if logger is not None:
                        logger.info(message)
                    try:
                        stack.enter_context(FileLock(path, timeout=wait))
                    except Timeout:
                        raise RunFolderInUse(
                            f"{os.getcwd()} was still in use by another run after {wait:.0f} s "
                            f"(it holds {path}); raise {RUN_WAIT_ENV}, or use another run folder"
                        ) from None
            slots = JobSlots.from_env() if sweep else None
            if slots is not None:
                priority = os.environ.get(JOB_PRIORITY_ENV) or "0"
                if not priority.isdigit():
                    raise ValueError(f"{JOB_PRIORITY_ENV}={priority!r}: expected an int >= 0")
                stack.enter_context(slots.hold(priority, job, logger=logger))
            run(*args)
    except (ValueError, FileNotFoundError, RunFolderInUse) as err:  # DatasetError, CheckpointError
        if sweep:
            if logger is not None:
                logger.error(f"error: {err}")
            raise
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except Exception:
        if sweep and logger is not None:
            logger.exception("the job failed")
        raise
