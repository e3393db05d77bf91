"""Figures of evaluations: planned paths in the maze (Fig. 3), E_eval per variant and the
simulator check of the plans. Matplotlib is imported only when a figure is drawn."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

__all__ = [
    "plot_inconsistency",
    "plot_maze_plans",
    "plot_plan_check",
    "save_figure",
]


def save_figure(fig, path: str | os.PathLike) -> Path:
    from torchrl_dadp.files import atomic_path

    path = Path(path)
    with atomic_path(path, overwrite=True) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=120, bbox_inches="tight")
    return path


def plot_maze_plans(
    rollout: TensorDictBase, spec, layout, path, *, title: str = "", max_plans: int = 8
) -> Path:
    """Planned vs executed paths on the maze map (Fig. 3a), saved as an image.

    At most ``max_plans`` plans are drawn, evenly spaced over the episode and coloured from
    early (light) to late (dark), so the figure stays readable when the planner replans often;
    the legend says how many of the episode's plans are shown.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    rows, cols = spec.shape
    for r, c in np.argwhere(spec.walls):
        x, y = spec.cell_centre((r, c))
        ax.add_patch(plt.Rectangle((x - 0.5, y - 0.5), 1, 1, color="0.3"))
    executed = rollout["observation"][..., :2].reshape(-1, 2).numpy()
    ax.plot(executed[:, 0], executed[:, 1], "-", color="tab:blue", lw=2, label="executed", zorder=3)
    steps = rollout["planner", "step"].reshape(-1)
    plans = rollout["planner", "trajectory"].reshape(
        -1, *rollout["planner", "trajectory"].shape[-2:]
    )
    starts = torch.nonzero(steps == 0).reshape(-1).tolist()
    if len(starts) > max_plans:
        chosen = np.unique(np.linspace(0, len(starts) - 1, max_plans).round().astype(int))
        starts = [starts[k] for k in chosen]
        shown = f"planned ({len(starts)} of {int((steps == 0).sum())})"
    else:
        shown = "planned"
    colours = plt.cm.Oranges(np.linspace(0.45, 1.0, max(len(starts), 1)))
    for k, i in enumerate(starts):
        plan_obs, _ = layout.unpack(plans[i])
        ax.plot(
            plan_obs[:, 0].numpy(),
            plan_obs[:, 1].numpy(),
            "--",
            color=colours[k],
            lw=1,
            label=shown if k == 0 else None,
        )
    goal = rollout.get("desired_goal", None)
    if goal is not None:
        g = goal.reshape(-1, 2)[0].numpy()
        ax.plot(*g, "*", color="tab:red", ms=15, label="goal")
    ax.set_xlim(-cols / 2, cols / 2)
    ax.set_ylim(-rows / 2, rows / 2)
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title)
    path = save_figure(fig, path)
    plt.close(fig)
    return path


def plot_inconsistency(
    series: Mapping[str, Sequence[float]], path, *, title: str = "E_eval per step"
) -> Path:
    """E_eval over time for several variants (Fig. 3b), saved as an image."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, values in series.items():
        ax.plot(np.asarray(values), label=name)
    ax.set_xlabel("environment step")
    ax.set_ylabel("‖s_plan − s_sim‖")
    ax.set_title(title)
    ax.legend()
    path = save_figure(fig, path)
    plt.close(fig)
    return path


def plot_plan_check(checks: Mapping[str, Mapping[str, float]], path, *, title: str = "") -> object:
    """Per variant: the simulator's inconsistency beside E under the VAEs (and wall crossings)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(checks)
    panels = [("sim_e_normalized", "simulator E (normalized)")]
    panels += [(k, f"E under the {k[6:]} VAE") for k in ("vae_e_forward", "vae_e_inverse")]
    panels = [(k, label) for k, label in panels if all(k in checks[n] for n in names)]
    if all("wall_crossing_share" in checks[n] for n in names):
        panels.append(("wall_crossing_share", "planned segments crossing a wall"))
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.2), squeeze=False)
    for ax, (key, label) in zip(axes[0], panels):
        ax.bar(names, [checks[n][key] for n in names], color="tab:blue")
        ax.set_title(label, fontsize=9)
        ax.tick_params(axis="x", labelrotation=30, labelsize=8)
    fig.suptitle(title)
    path = save_figure(fig, path)
    plt.close(fig)
    return path
