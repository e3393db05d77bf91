"""Dynamics-Aligned Diffusion Planning (DADP) for offline RL, as TorchRL components.

Paper: "Dynamics-Aligned Diffusion Planning for Offline RL: A Unified Framework
with Forward and Inverse Guidance" (Wang, Jiang, Tan, TMLR 2026).
"""

# first: TORCHRL_DADP_DETERMINISTIC=1 pins the CPU kernels before tensordict is imported
from torchrl_dadp import _kernels

_kernels.pin_if_requested()

from torchrl_dadp._version import __version__  # noqa: E402
from torchrl_dadp.loading import load_planner  # noqa: E402

__all__ = ["__version__", "load_planner"]
