"""One entry point from a trained source to its planner: :func:`load_planner`.

A source is a DADP run folder (:mod:`torchrl_dadp.checkpoints`: one file per component and
``planner.json``) or a pretrained bundle (:mod:`torchrl_dadp.pretrained`); both give a planner
settings payload and a function that builds the components, and
:func:`~torchrl_dadp.checkpoints.planner_from_payload` makes the planner from them.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from tensordict.utils import NestedKey

from torchrl_dadp.checkpoints import planner_from_payload, read_run_planner
from torchrl_dadp.pretrained import PREFIX, is_bundle_source, read_pretrained
from torchrl_dadp.runtime import resolve_device

__all__ = ["load_planner"]


def load_planner(
    source,
    variant: str = "dadp-f",
    *,
    device: torch.device | str | None = None,
    env=None,
    action_spec=None,
    use_ema: bool = True,
    tag: str = "",
    snapshot: int | None = None,
    observation_key: NestedKey = "observation",
    action_key: NestedKey = "action",
    **overrides,
):
    """The trained planner of a DADP run: the one ``examples/dadp/dadp.py`` evaluated.

    Args:
        source: the app's run folder (``hydra.run.dir``) or its ``checkpoints/`` folder: the
            diffusion model (EMA weights), J when trained, both dynamics VAEs, the normalizers
            and ``planner.json`` (the planner and guidance settings); or a pretrained planner,
            ``"pretrained:<name>"`` (one that ships with the package,
            :func:`torchrl_dadp.pretrained.available_pretrained`) or the path of a bundle file
            written by :func:`torchrl_dadp.pretrained.export_pretrained`.
        variant (str): ``"diffuser"`` (w/o alignment), ``"dadp-f"``, ``"dadp-i"``, ``"dadp-fi"``,
            or the name of a named planner of the run (a variant with its own settings, e.g. an
            alignment option; ``planners:`` of the app's config).

    Keyword Args:
        device: where the planner runs (its plans, guidance and normalization): ``"cpu"``
            (default), ``"cuda"``, ``"cuda:1"``, ``"mps"`` or ``"auto"``
            (:func:`~torchrl_dadp.runtime.resolve_device`; a device this machine lacks is a
            ``ValueError`` naming it).
        env: the env the planner will act in: its specs are checked against the planner's sizes
            (:meth:`~torchrl_dadp.modules.DADPPlanner.check_env`: one error naming both) and its
            action spec bounds the actions.
        action_spec: the env's action spec, whose bounds clamp the actions (default: ``env``'s, or
            ``[-1, 1]``).
        use_ema (bool): the EMA weights of the diffusion model (the ones the app evaluates;
            a pretrained bundle holds only those).
        tag (str): the settings of an ``eval.tag=...`` evaluation (``planner_<tag>.json``).
        snapshot (int, optional): a run folder's diffusion model as saved at this update count
            (the app's ``diffusion.snapshots``; :func:`~torchrl_dadp.checkpoints.snapshots_of`
            lists them) instead of the finished one: a point of the run's compute curve.
        observation_key, action_key: the TensorDict entries the planner reads and writes (the
            goal's is the ``goal_key`` setting, among ``overrides``).
        **overrides: :class:`~torchrl_dadp.modules.PlannerSpec` fields to change (``horizon``,
            ``replan_every``, ``sampler``, ``beta_forward``, ...). A horizon other than the
            training horizon warns: the model has seen windows of that length only.

    Returns:
        A :class:`~torchrl_dadp.modules.DADPPlanner` in eval mode; use it in an env with
        ``InitTracker`` and ``env.append_transform(planner.make_tensordict_primer())``.
    """
    device = resolve_device(device)
    if isinstance(source, (str, os.PathLike)) and not str(source).startswith(PREFIX):
        path = Path(source).expanduser()
        if not path.exists():
            raise FileNotFoundError(
                f"{path}: file not found (expected a DADP run folder, its checkpoints/, a bundle "
                "file or 'pretrained:<name>')"
            )
    keys = {"observation_key": observation_key, "action_key": action_key}
    if is_bundle_source(source):
        if snapshot is not None:
            raise ValueError(f"{source}: a pretrained bundle holds no snapshots (snapshot=None)")
        if not use_ema:
            raise ValueError(
                f"{source}: a pretrained bundle holds the EMA weights only (use_ema=True)"
            )
        bundle = read_pretrained(source)
        origin, payload, build = bundle.origin, bundle.planner_payload(tag), bundle.build_components
        task = bundle.card.get("task_name")
    else:
        origin, payload, build = read_run_planner(
            source, tag=tag, use_ema=use_ema, snapshot=snapshot
        )
        task = str(origin)
    return planner_from_payload(
        origin,
        payload,
        build,
        variant,
        device=device,
        action_spec=action_spec,
        keys=keys,
        env=env,
        task=task,
        **overrides,
    )
