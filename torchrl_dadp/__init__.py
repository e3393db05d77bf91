"""Dynamics-Aligned Diffusion Planning (DADP) for offline RL, as TorchRL components.

Paper: "Dynamics-Aligned Diffusion Planning for Offline RL: A Unified Framework
with Forward and Inverse Guidance" (Wang, Jiang, Tan, TMLR 2026).
"""

from torchrl_dadp._version import __version__
from torchrl_dadp.loading import load_planner

__all__ = ["__version__", "load_planner"]
