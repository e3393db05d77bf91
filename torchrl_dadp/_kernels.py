"""The CPU kernel pins of the deterministic mode, with nothing but the standard library.

PyTorch's CPU libraries each pick their kernels by the instruction set of the host, once per
process: ATen's vectorized kernels (``ATEN_CPU_CAPABILITY``) and MKL's code path (``MKL_CBWR``)
when ``tensordict`` or ``torchrl`` is imported, oneDNN's convolutions (``ONEDNN_MAX_CPU_ISA``) at
the first convolution. Two hosts sold under one CPU name ("AMD EPYC" is several generations, with
and without AVX-512) then round the same training differently. Pinning all three to what every
x86-64 host of the supported stack has (AVX2; MKL's ``COMPATIBLE`` branch, the only one MKL
supports on every vendor's CPU) makes the kernels, and so the bits, the same everywhere.

This module is imported first by ``torchrl_dadp/__init__.py``, so ``TORCHRL_DADP_DETERMINISTIC=1``
in the environment pins the kernels before ``torchrl_dadp`` imports tensordict.
:func:`torchrl_dadp.runtime.deterministic` applies and verifies them in a running process.
"""

from __future__ import annotations

import os

DETERMINISTIC_ENV = "TORCHRL_DADP_DETERMINISTIC"

# what every x86-64-v3 host runs bit for bit alike (benchmarks/determinism.py)
PINNED_KERNELS = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "MKL_CBWR": "COMPATIBLE,STRICT",
}

_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"", "0", "false", "no", "off"}


def requested(environ=None) -> bool:
    """Whether :data:`DETERMINISTIC_ENV` asks for the deterministic mode (``1``/``true``/``yes``/
    ``on``; unset, ``0``, ``false``, ``no``, ``off``: no); anything else is a ``ValueError``."""
    value = (os.environ if environ is None else environ).get(DETERMINISTIC_ENV, "")
    if value.strip().lower() in _TRUE:
        return True
    if value.strip().lower() in _FALSE:
        return False
    raise ValueError(
        f"{DETERMINISTIC_ENV}={value!r}: expected 1/true/yes/on or 0/false/no/off (or unset)"
    )


def pin_environment(environ=None) -> dict:
    """Set :data:`PINNED_KERNELS` in ``environ`` (``os.environ``: this process's libraries that
    have not chosen yet, and every child process); returns the values replaced (``None``: unset)."""
    environ = os.environ if environ is None else environ
    replaced = {}
    for key, value in PINNED_KERNELS.items():
        if environ.get(key) != value:
            replaced[key] = environ.get(key)
            environ[key] = value
    return replaced


def pin_if_requested() -> None:
    """:func:`pin_environment` when :data:`DETERMINISTIC_ENV` asks for it (at import)."""
    if requested():
        pin_environment()
