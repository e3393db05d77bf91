"""MuJoCo locomotion evaluation envs (Gymnasium ``*-v5``) with TorchRL's usual transforms."""

from __future__ import annotations

__all__ = ["LOCOMOTION_ENVS", "make_locomotion_env"]

#: Env ids of the paper's MuJoCo tasks, by D4RL name.
LOCOMOTION_ENVS = {
    "hopper": "Hopper-v5",
    "halfcheetah": "HalfCheetah-v5",
    "walker2d": "Walker2d-v5",
}


def make_locomotion_env(name: str = "Hopper-v5", *, seed: int | None = None, device="cpu"):
    """``GymEnv(name)`` with ``DoubleToFloat``, ``StepCounter``, ``InitTracker`` and ``RewardSum``.

    ``name`` is a Gymnasium id or a D4RL name (``"hopper"``, ``"hopper-medium-v2"``).

    Examples:
        >>> env = make_locomotion_env("hopper", seed=0)
        >>> env.rollout(3)["observation"].dtype
        torch.float32
    """
    from torchrl_dadp.envs.simulator import check_simulator

    check_simulator()
    from torchrl.envs import (
        Compose,
        DoubleToFloat,
        GymEnv,
        InitTracker,
        RewardSum,
        StepCounter,
        TransformedEnv,
    )

    prefix = name.split("-")[0]
    # D4RL names are lower case ("hopper-medium-v2"); Gymnasium ids are not ("Hopper-v5").
    env_id = LOCOMOTION_ENVS[prefix] if prefix in LOCOMOTION_ENVS else name
    try:
        base = GymEnv(env_id, device=device)
    except Exception as err:  # gymnasium raises several error types for unknown ids
        raise ValueError(
            f"unknown locomotion env {name!r}; expected a Gymnasium id such as "
            f"{sorted(LOCOMOTION_ENVS.values())} or a D4RL name such as 'hopper-medium-v2' ({err})"
        ) from err
    env = TransformedEnv(base, Compose(DoubleToFloat(), StepCounter(), InitTracker(), RewardSum()))
    if seed is not None:
        env.set_seed(seed)
    return env
