"""Arrays of any source checked and assembled into the TED transitions of an
:class:`~torchrl_dadp.data.OfflineReplayBuffer` (finite values, flags, episode ids, the next
observation where a file has none)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from torchrl_dadp.data.episodes import episode_ids_from_ends, goal_departures
from torchrl_dadp.data.errors import DatasetError
from torchrl_dadp.data.readers.d4rl import GOAL_KEYS


def _check_finite(origin: str, key: str, value: torch.Tensor) -> None:
    if value.dtype.is_floating_point:
        bad = ~torch.isfinite(value)
        if bad.any():
            first = int(bad.reshape(bad.shape[0], -1).any(-1).nonzero()[0])
            raise DatasetError(
                f"{origin}: {key!r} holds {int(bad.sum())} NaN/Inf value(s), first at step {first}; "
                "expected finite values"
            )


def _as_tensor(origin: str, key: str, value, dtype) -> torch.Tensor:
    try:
        return torch.as_tensor(np.asarray(value)).to(dtype)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"{origin}: {key!r} cannot be read as numbers ({err})") from err


def _as_flags(origin: str, key: str, value, n: int) -> torch.Tensor:
    """A terminal / timeout column as booleans: bool, or numbers that are all 0 or 1."""
    array = np.asarray(value)
    if array.size != n:
        raise DatasetError(
            f"{origin}: {key!r} has shape {list(array.shape)}; expected [{n}] or [{n}, 1]"
        )
    array = array.reshape(n)
    if array.dtype.kind == "b":
        return torch.as_tensor(array)
    if array.dtype.kind not in "iuf":
        raise DatasetError(
            f"{origin}: {key!r} holds {array.dtype} values; expected booleans (or 0 / 1)"
        )
    bad = ~np.isin(array, (0, 1))  # NaN, 0.5, 2.0, -1 would all read as True
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise DatasetError(
            f"{origin}: {key!r} holds {int(bad.sum())} value(s) that are not 0 or 1, first "
            f"{array[first]!r} at step {first}; expected booleans"
        )
    return torch.as_tensor(array != 0)


def assemble_transitions(
    origin: str,
    arrays: Mapping[str, Any],
    *,
    maze2d_goal: Sequence[float] | None,
    goal_radius: float,
) -> tuple[TensorDict, dict]:
    """Validate D4RL-named arrays and build the TED transition TensorDict."""
    n = None
    lengths = {}
    for key, value in arrays.items():
        if key.startswith("_"):
            continue
        shape = np.shape(value)
        lengths[key] = shape[0] if shape else None
    n = lengths.get("observations")
    if not n:
        raise DatasetError(f"{origin}: the dataset is empty (0 transitions); expected at least one")
    for key in ("actions", "rewards", "terminals", "timeouts", "next_observations"):
        if key in lengths and lengths[key] != n:
            raise DatasetError(
                f"{origin}: {key!r} has {lengths[key]} rows but 'observations' has {n}; "
                "expected one row per transition"
            )
    obs = _as_tensor(origin, "observations", arrays["observations"], torch.float32)
    act = _as_tensor(origin, "actions", arrays["actions"], torch.float32)
    rew = _as_tensor(origin, "rewards", arrays["rewards"], torch.float32)
    if obs.ndim == 1:
        obs = obs.unsqueeze(-1)
    if act.ndim == 1:
        act = act.unsqueeze(-1)
    if obs.ndim != 2 or act.ndim != 2:
        raise DatasetError(
            f"{origin}: expected 2-D 'observations' and 'actions', got shapes "
            f"{list(obs.shape)} and {list(act.shape)}"
        )
    if rew.numel() != n:
        raise DatasetError(
            f"{origin}: 'rewards' has shape {list(rew.shape)}; expected [{n}] or [{n}, 1]"
        )
    rew = rew.reshape(n)
    term = _as_flags(origin, "terminals", arrays["terminals"], n)
    trunc = (
        _as_flags(origin, "timeouts", arrays["timeouts"], n)
        if "timeouts" in arrays
        else torch.zeros(n, dtype=torch.bool)
    )
    next_obs = None
    if "next_observations" in arrays:
        next_obs = _as_tensor(
            origin, "next_observations", arrays["next_observations"], torch.float32
        )
        if next_obs.ndim == 1:
            next_obs = next_obs.unsqueeze(-1)
        if next_obs.shape != obs.shape:
            raise DatasetError(
                f"{origin}: 'next_observations' has shape {list(next_obs.shape)} but "
                f"'observations' has {list(obs.shape)}; expected the same shape"
            )
    for key, value in (("observations", obs), ("actions", act), ("rewards", rew)):
        _check_finite(origin, key, value)
    if next_obs is not None:
        _check_finite(origin, "next_observations", next_obs)

    if "episode_ends" in arrays:  # Minari: stored episode boundaries
        ends = torch.as_tensor(arrays["episode_ends"]).to(torch.bool).reshape(n) | term | trunc
    else:
        ends = term | trunc
    if maze2d_goal is not None:
        ends = goal_departures(obs[:, :2], maze2d_goal, radius=goal_radius) | term
        goal = [round(float(g), 6) for g in maze2d_goal]
        segmentation = f"maze2d goal departures (goal={goal}, radius={goal_radius})"
    else:
        segmentation = "stored episode boundaries"
    ends[-1] = True

    extras: dict[str, torch.Tensor] = {}
    for key, value in arrays.items():
        if key.startswith("infos/"):
            if np.asarray(value).dtype.kind not in "biuf":  # strings, objects: not numbers
                continue  # unused by the package: left out (read_d4rl_hdf5 does not read them)
            if lengths[key] != n:
                raise DatasetError(
                    f"{origin}: {key!r} has {lengths[key]} rows but 'observations' has {n}"
                )
            extras[("info", *key.split("/")[1:])] = torch.as_tensor(np.asarray(value))
        elif key in GOAL_KEYS or key.startswith("next_") and key[5:] in GOAL_KEYS:
            t = _as_tensor(origin, key, value, torch.float32)
            if t.dim() == 0 or t.shape[0] != n:  # [n / 2, 2 * d] would reshape silently
                raise DatasetError(
                    f"{origin}: {key!r} has shape {list(t.shape)}; expected {n} rows (one per "
                    "step of 'observations')"
                )
            t = t.reshape(n, -1)
            _check_finite(origin, key, t)
            extras[("next", key[5:]) if key.startswith("next_") else key] = t

    keep = None
    if next_obs is None:
        # observation[t + 1] is the next observation inside an episode; the
        # last step of each episode has none and is dropped.
        next_obs = torch.empty_like(obs)
        next_obs[:-1] = obs[1:]
        keep = ~ends
        if not keep.any():
            raise DatasetError(
                f"{origin}: no 'next_observations' and every episode is one step long; "
                "expected episodes of at least two steps"
            )
    episode = episode_ids_from_ends(ends)
    done_term = term & ends
    data = TensorDict(
        {
            "observation": obs,
            "action": act,
            "episode": episode,
            "next": {
                "observation": next_obs,
                "reward": rew.unsqueeze(-1),
                "terminated": done_term.unsqueeze(-1),
                "truncated": (ends & ~done_term).unsqueeze(-1),
                "done": ends.unsqueeze(-1),
            },
        },
        batch_size=[n],
    )
    for key, value in extras.items():
        data.set(key, value)
    dropped = 0
    if keep is not None:
        dropped = int((~keep).sum())
        data = data[keep]
        # The step before a dropped one now closes its episode (not by termination).
        ends = torch.ones(data.shape[0], dtype=torch.bool)
        ends[:-1] = data["episode"][1:] != data["episode"][:-1]
        data["episode"] = episode_ids_from_ends(ends)
        data["next", "done"] = ends.unsqueeze(-1)
        data["next", "terminated"] = torch.zeros_like(data["next", "done"])
        data["next", "truncated"] = ends.unsqueeze(-1).clone()
    meta = {
        "segmentation": segmentation,
        "dropped_steps": dropped,
    }
    return data, meta


def transitions_from_tensordict(data: TensorDictBase, origin: str = "TensorDict") -> dict:
    """D4RL-named arrays from TED transitions (flat ``[N]`` or a collector's ``[envs, time]``).

    Multi-dimensional batches are flattened environment by environment so each
    environment's stream stays contiguous; the last step of each row closes
    an episode.
    """
    if data.batch_dims == 0 or data.batch_size.numel() == 0:
        raise DatasetError(f"{origin}: the dataset is empty (batch size {list(data.batch_size)})")
    required = ["observation", "action", ("next", "observation"), ("next", "reward")]
    keys = data.keys(include_nested=True, leaves_only=True)
    missing = [k for k in required if k not in keys]
    if missing:
        raise DatasetError(
            f"{origin}: missing key(s) {missing}; expected TED transitions with "
            "'observation', 'action', ('next', 'observation'), ('next', 'reward') "
            "and ('next', 'terminated') / ('next', 'done')"
        )
    data = data.detach().cpu()
    if data.batch_dims > 1:
        data = data.reshape(-1, data.shape[-1])  # [rows, time]
        row_end = torch.zeros(data.shape, dtype=torch.bool)
        row_end[:, -1] = True
        data = data.reshape(-1)
        row_end = row_end.reshape(-1)
    else:
        row_end = torch.zeros(data.shape, dtype=torch.bool)
        row_end[-1] = True

    def flag(name):
        value = data.get(("next", name), None)
        return None if value is None else value.reshape(data.shape[0]).to(torch.bool)

    terminated = flag("terminated")
    done = flag("done")
    truncated = flag("truncated")
    if terminated is None:
        terminated = done if done is not None else torch.zeros(data.shape, dtype=torch.bool)
    ends = row_end.clone()
    for value in (done, truncated):
        if value is not None:
            ends |= value
    if "episode" in data.keys():
        ep = data["episode"].reshape(-1)
        ends[:-1] |= ep[1:] != ep[:-1]
    elif ("collector", "traj_ids") in keys:
        ep = data["collector", "traj_ids"].reshape(-1)
        ends[:-1] |= ep[1:] != ep[:-1]
    arrays = {
        "observations": data["observation"].numpy(),
        "actions": data["action"].numpy(),
        "rewards": data["next", "reward"].numpy(),
        "next_observations": data["next", "observation"].numpy(),
        "terminals": terminated.numpy(),
        "timeouts": (ends & ~terminated).numpy(),
        "episode_ends": ends.numpy(),
    }
    for key in GOAL_KEYS:
        if key in data.keys():
            arrays[key] = data[key].numpy()
            if ("next", key) in keys:
                arrays[f"next_{key}"] = data["next", key].numpy()
    return arrays
