"""Command line for the dataset generators.

    python -m torchrl_dadp.data.generate maze2d --maze umaze --steps 20000 --seed 0 --out umaze.hdf5
    python -m torchrl_dadp.data.generate maze2d --maze umaze --format minari --out ~/.minari/datasets
    python -m torchrl_dadp.data.generate locomotion --env Hopper-v5 --level medium --steps 1000000 --out hopper-medium.hdf5

``--format d4rl`` (default) writes one D4RL-format HDF5 file at ``--out``;
``--format minari`` writes a Minari dataset ``--dataset-id`` under the
datasets root ``--out``. Existing outputs are refused unless ``--overwrite``.
Locomotion ``medium`` / ``medium-expert`` use the SAC actors shipped in
``torchrl_dadp/assets/sac/<env>/`` (or a SAC run folder given by ``--run``);
``medium-replay`` needs the run's ``replay.hdf5`` (``--run``). Bad arguments
exit with status 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

import numpy as np
from filelock import FileLock

from torchrl_dadp.data.errors import DatasetError
from torchrl_dadp.mazes import maze_spec

__all__ = ["main", "ASSETS", "sac_assets_dir", "cached_dataset", "resolve_source"]

ASSETS = Path(__file__).resolve().parents[1] / "assets"


def resolve_source(source: str, base) -> str | Path:
    """A dataset source as a user typed it: ``d4rl:<name>`` / ``minari:<id>`` kept, a path made
    absolute against ``base`` (the directory an app was started from), so errors name it in full.

    Examples:
        >>> resolve_source("d4rl:maze2d-umaze-v1", "/home/me")
        'd4rl:maze2d-umaze-v1'
        >>> str(resolve_source("data/umaze.hdf5", "/home/me"))
        '/home/me/data/umaze.hdf5'
    """
    text = str(source)
    if text.lower().startswith(("d4rl:", "minari:")):
        return text
    path = Path(text).expanduser()
    return path if path.is_absolute() else (Path(base) / path).resolve()


def check_source(source, base) -> None:
    """A dataset source an app was given (``data.source``): a path must be an existing file or
    folder (a ``FileNotFoundError`` naming it and its key, before any work); ``d4rl:`` /
    ``minari:`` names and ``None`` (generate) are read later."""
    if source is None:
        return
    path = resolve_source(source, base)
    if isinstance(path, Path) and not path.exists():
        raise FileNotFoundError(f"data.source={str(source)!r}: {path}: file not found")


def sac_assets_dir(env_name: str) -> Path:
    """Where the shipped SAC actors of ``env_name`` live."""
    return ASSETS / "sac" / env_name


def _check_output(args) -> None:
    out = Path(args.out)
    if args.format == "d4rl":
        if out.exists() and not args.overwrite:
            raise FileExistsError(f"{out} exists; pass --overwrite to replace it")
        parent = out.parent
    else:
        if (out / args.dataset_id).exists() and not args.overwrite:
            raise FileExistsError(f"{out / args.dataset_id} exists; pass --overwrite to replace it")
        parent = out
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise NotADirectoryError(f"cannot write to {parent}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK):
        raise PermissionError(f"cannot write to {parent}: the folder is not writable")


def _write(args, arrays: dict, metadata: dict, episodes_fn, env) -> Path:
    from torchrl_dadp.data.formats import write_d4rl_hdf5, write_minari_dataset

    if args.format == "d4rl":
        return write_d4rl_hdf5(args.out, arrays, metadata=metadata, overwrite=args.overwrite)
    return write_minari_dataset(
        args.dataset_id,
        episodes_fn(arrays),
        root=args.out,
        algorithm_name=metadata.get("generator"),
        author="torchrl_dadp",
        description=json.dumps(metadata),
        overwrite=args.overwrite,
        **env,
    )


def _stream_episodes(arrays: dict) -> list[dict]:
    """Minari episodes of a D4RL-format locomotion stream (episodes end at terminals/timeouts)."""
    ends = np.flatnonzero(arrays["terminals"] | arrays["timeouts"])
    episodes, start = [], 0
    for end in ends:
        sl = slice(start, end + 1)
        obs = np.concatenate(
            [arrays["observations"][sl], arrays["next_observations"][end : end + 1]]
        )
        episodes.append(
            {
                "observations": obs.astype(np.float64),
                "actions": arrays["actions"][sl],
                "rewards": arrays["rewards"][sl],
                "terminations": arrays["terminals"][sl],
                "truncations": arrays["timeouts"][sl],
            }
        )
        start = end + 1
    return episodes


def _maze2d(args) -> Path:
    from gymnasium import spaces

    from torchrl_dadp.data.generation.maze2d import generate_maze2d, maze2d_episodes
    from torchrl_dadp.mazes import maze_spec

    spec = maze_spec(args.maze)
    args.dataset_id = args.dataset_id or f"maze2d/{args.maze}-{args.reward}-v0"
    _check_output(args)
    arrays, metadata = generate_maze2d(
        args.maze, steps=args.steps, seed=args.seed, noise_std=args.noise, reward_type=args.reward
    )
    env = {
        "observation_space": spaces.Box(-np.inf, np.inf, (4,), np.float64),
        "action_space": spaces.Box(-1.0, 1.0, (2,), np.float32),
    }
    path = _write(args, arrays, metadata, maze2d_episodes, env)
    print(
        f"wrote {path}: {len(arrays['actions']):,} steps, {int(arrays['timeouts'].sum()):,} goal switches, "
        f"eval goal {spec.eval_goal.round(3).tolist()}"
    )
    return path


def _load_selection(env_name: str, run: str | None) -> tuple[dict, Path]:
    """The medium / expert checkpoints: from a SAC run's index.json, or the shipped assets."""
    from torchrl_dadp.data.generation.locomotion import select_checkpoints

    if run is not None:
        run = Path(run)
        index_path = run / "index.json"
        if not index_path.is_file():
            raise FileNotFoundError(
                f"{index_path} not found: --run must be a SAC run folder (examples/sac)"
            )
        selection = select_checkpoints(json.loads(index_path.read_text()), env_name)
        for key in ("medium", "expert"):
            selection[key]["file"] = selection[key]["path"]
        return selection, run
    assets = sac_assets_dir(env_name)
    path = assets / "selection.json"
    if not path.is_file():
        shipped = (
            sorted(p.name for p in (ASSETS / "sac").glob("*")) if (ASSETS / "sac").is_dir() else []
        )
        raise FileNotFoundError(
            f"no SAC actors shipped for {env_name!r} (have: {shipped or 'none'}); train one with "
            "examples/sac/sac.py and pass its folder as --run"
        )
    return json.loads(path.read_text()), assets


def _actors_sha256(selection: dict, root: Path, level: str) -> str:
    """SHA-256 of the SAC actor files a ``level`` dataset is rolled out with (medium; medium-expert:
    medium and expert; medium-replay: the run's medium checkpoint), recorded in the file's
    ``metadata/actors_sha256`` so a cached file made from other actors is not reused."""
    import hashlib

    keys = ("medium", "expert") if level == "medium-expert" else ("medium",)
    digest = hashlib.sha256()
    for key in keys:
        digest.update(hashlib.sha256((root / selection[key]["file"]).read_bytes()).digest())
    return digest.hexdigest()


def _medium_replay(args, medium: dict, metadata: dict) -> dict:
    """A SAC run's buffer up to its medium checkpoint (D4RL's ``convert_buffer.py``).

    The frames kept: ``--medium-frames`` when given; else the shipped selection's when the run's
    buffer starts with the shipped medium-replay (a re-run of the shipped SAC run, recognised by
    its digest); else the run's own medium checkpoint. When the frames are the shipped ones the
    digest is compared and the result recorded (``metadata/reproduces_shipped``)."""
    from torchrl_dadp.data.generation.locomotion import medium_replay_arrays, replay_digest
    from torchrl_dadp.data.readers import read_d4rl_hdf5

    path = Path(args.run) / "replay.hdf5"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: --run must be a SAC run folder (examples/sac)")
    replay = read_d4rl_hdf5(path)
    held = len(replay["actions"])
    shipped_path = sac_assets_dir(args.env) / "selection.json"
    shipped = (
        json.loads(shipped_path.read_text()).get("medium_replay")
        if shipped_path.is_file()
        else None
    )

    def cut(frames):
        try:
            return medium_replay_arrays(replay, frames)
        except ValueError as err:
            raise ValueError(f"{path}: {err} (--medium-frames)") from err

    arrays = digest = None
    if args.medium_frames is not None:
        frames = args.medium_frames
    else:
        frames = min(int(medium["frames"]), held)
        if shipped is not None and held >= shipped["frames"]:
            # a re-run of the shipped run starts with the shipped buffer: keep the shipped frames
            shipped_cut = cut(shipped["frames"])
            if replay_digest(shipped_cut) == shipped["digest"]:
                frames, arrays, digest = shipped["frames"], shipped_cut, shipped["digest"]
    if arrays is None:
        arrays = cut(frames)
        digest = replay_digest(arrays)
    metadata.update(medium_frames=frames, replay_digest=digest)
    if shipped is not None and shipped["frames"] == frames:
        same = shipped["digest"] == digest
        metadata["reproduces_shipped"] = same
        if same:
            print(
                f"{args.env} medium-replay: the buffer reproduces the shipped one (SHA-256 {digest[:12]})"
            )
        else:
            warnings.warn(
                f"{args.env} medium-replay: this run's first {frames:,} transitions differ from the "
                f"shipped ones (SHA-256 {digest[:12]} vs {shipped['digest'][:12]}): another seed, "
                "settings or library version",
                stacklevel=2,
            )
    return arrays


def _locomotion(args) -> Path:
    from torchrl_dadp.data.generation.locomotion import (
        GENERATOR_VERSION,
        LEVELS,
        load_actor_checkpoint,
        rollout_episodes,
    )

    if args.level not in LEVELS:
        raise ValueError(f"unknown level {args.level!r}; expected one of {list(LEVELS)}")
    if args.level == "medium-replay" and args.run is None:
        raise ValueError("medium-replay needs the SAC run's replay buffer: pass --run RUN_FOLDER")
    args.dataset_id = args.dataset_id or f"{args.env.split('-')[0].lower()}/{args.level}-v0"
    _check_output(args)
    import gymnasium as gym

    try:
        gym.spec(args.env)
    except gym.error.Error as err:
        raise ValueError(f"unknown env {args.env!r} ({err})") from err
    metadata = {
        "generator": "torchrl_dadp.data.generation.locomotion (D4RL protocol)",
        "generator_version": GENERATOR_VERSION,
        "env_id": args.env,
        "level": args.level,
        "seed": args.seed,
    }
    rollout = dict(steps=args.steps, seed=args.seed, num_envs=args.num_envs)
    if args.level == "random":
        arrays = rollout_episodes(args.env, None, **rollout)
    else:
        selection, root = _load_selection(args.env, args.run)
        medium = selection["medium"]
        metadata.update(
            medium_frames=medium["frames"],
            medium_eval_return=medium["eval_return"],
            actors_sha256=_actors_sha256(selection, root, args.level),
        )
        if args.level == "medium-replay":
            arrays = _medium_replay(args, medium, metadata)
        else:
            actor, _ = load_actor_checkpoint(root / medium["file"])
            arrays = rollout_episodes(args.env, actor, **rollout)
            if args.level == "medium-expert":
                expert = selection["expert"]
                metadata.update(
                    expert_frames=expert["frames"], expert_eval_return=expert["eval_return"]
                )
                actor, _ = load_actor_checkpoint(root / expert["file"])
                rollout["seed"] = args.seed + 1_000_000
                more = rollout_episodes(args.env, actor, **rollout)
                arrays = {k: np.concatenate([arrays[k], more[k]]) for k in arrays}
    env = {"env": args.env}
    path = _write(args, arrays, metadata, _stream_episodes, env)
    ends = arrays["terminals"] | arrays["timeouts"]
    starts = np.r_[0, np.flatnonzero(ends)[:-1] + 1]
    returns = np.add.reduceat(arrays["rewards"].astype(np.float64), starts)
    from torchrl_dadp.scores import normalized_score

    print(
        f"wrote {path}: {len(arrays['actions']):,} steps, {len(starts):,} episodes, mean return "
        f"{returns.mean():.1f} (D4RL-normalized {normalized_score(args.env, returns.mean()):.1f})"
    )
    return path


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_dadp.data.generate", description=__doc__.split("\n\n")[0]
    )
    sub = parser.add_subparsers(dest="kind", required=True)

    def common(p):
        p.add_argument("--steps", type=int, default=None, help="number of transitions")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--out", required=True, help="HDF5 file (d4rl) or datasets root (minari)")
        p.add_argument("--format", choices=("d4rl", "minari"), default="d4rl")
        p.add_argument("--dataset-id", default=None, help="Minari dataset id")
        p.add_argument("--overwrite", action="store_true")

    maze = sub.add_parser("maze2d", help="Maze2D with D4RL's waypoint-controller recipe")
    maze.add_argument("--maze", choices=("umaze", "medium", "large"), default="umaze")
    maze.add_argument("--reward", choices=("sparse", "dense"), default="sparse")
    maze.add_argument("--noise", type=float, default=0.5, help="Gaussian action noise std")
    common(maze)

    loco = sub.add_parser("locomotion", help="MuJoCo locomotion with the D4RL protocol")
    loco.add_argument("--env", default="Hopper-v5")
    loco.add_argument(
        "--level", default="medium", help="random, medium, medium-replay, medium-expert"
    )
    loco.add_argument(
        "--run", default=None, help="SAC run folder (examples/sac) instead of shipped actors"
    )
    loco.add_argument(
        "--medium-frames",
        type=int,
        default=None,
        help="medium-replay: transitions of the run's buffer to keep (default: up to its medium checkpoint)",
    )
    loco.add_argument("--num-envs", type=int, default=16)
    common(loco)
    return parser


def _recorded(path: Path) -> dict | None:
    """What a generated file records of its making (``None``: not readable HDF5, the loader names
    the problem): ``generator_version`` (1 when absent) and ``actors_sha256`` (``None`` when absent)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            version = f.get("metadata/generator_version")
            actors = f.get("metadata/actors_sha256")
            actors = None if actors is None else actors[()]
            return {
                "generator_version": 1 if version is None else int(version[()]),
                "actors_sha256": actors.decode() if isinstance(actors, bytes) else actors,
            }
    except (OSError, ValueError):
        return None


def _stale_actors(found: str | None, path: Path, env_name: str, level: str, run) -> str | None:
    """Why a cached locomotion file (its recorded ``actors_sha256``: ``found``) was not rolled out
    with today's actors (``None``: it was, or there are no actors to compare with)."""
    try:
        selection, root = _load_selection(env_name, None if run is None else str(run))
        expected = _actors_sha256(selection, root, level)
    except (OSError, KeyError, ValueError):
        return None  # no actors here (the generation, if any, names the problem)
    if found == expected:
        return None
    where = f"the run {run}" if run is not None else f"the shipped {env_name} SAC actors"
    return (
        f"{path} was not rolled out with {where} (actors SHA-256 "
        f"{found[:12] if found else 'not recorded'}, now {expected[:12]}); generating it again"
    )


def dataset_from_config(cfg, root: str | os.PathLike) -> str | Path:
    """The dataset of an app config: ``data.source`` (a path or ``d4rl:`` / ``minari:`` name,
    relative paths against ``root``), or the file :func:`cached_dataset` generates once under
    ``root / data.cache`` for ``env.kind`` / ``env.name`` and ``data.{steps, seed, level, run}``.
    ``root`` is the directory the app was started in (Hydra's original cwd)."""
    if cfg.data.source is not None:
        return resolve_source(cfg.data.source, root)
    return cached_dataset(
        cfg.env.kind,
        cfg.env.name,
        cache=Path(root) / cfg.data.cache,
        steps=cfg.data.steps,
        seed=cfg.data.seed,
        level=cfg.data.level,
        run=cfg.data.run,
    )


def cached_dataset(
    kind: str,
    name: str,
    *,
    cache: str | os.PathLike,
    steps: int,
    seed: int = 0,
    level: str = "medium",
    run: str | os.PathLike | None = None,
) -> Path:
    """A generated D4RL-format file under ``cache``, generated on first use (the examples' data stage).

    ``kind="maze2d"``: ``name`` is the maze (``maze2d-<name>-<steps>-seed<seed>.hdf5``);
    ``kind="locomotion"``: ``name`` is the Gymnasium id and ``level`` the dataset
    (``<name>-<level>-<steps>-seed<seed>.hdf5``; ``run`` a SAC run folder). The file
    is written atomically, so an interrupted generation leaves nothing to reuse. A
    locomotion file of an older generator (``metadata/generator_version`` below
    :data:`~torchrl_dadp.data.generation.locomotion.GENERATOR_VERSION`; medium-replay
    excepted), or one rolled out with other SAC actors than today's shipped ones (or
    ``run``'s: ``metadata/actors_sha256``), is generated again, with a warning. Processes that
    ask for the same file at once (two seeds of one dataset side by side) take turns on a lock
    file beside it (``.<file name>.lock``): one generates, the others then find its file.
    Generation errors raise :class:`~torchrl_dadp.data.DatasetError`.
    """
    cache = Path(cache)
    if kind == "maze2d":
        maze_spec(name)  # an unknown maze fails here, naming the known ones
        path = cache / f"maze2d-{name}-{steps}-seed{seed}.hdf5"
        argv = ["maze2d", "--maze", name]
    elif kind == "locomotion":
        path = cache / f"{name}-{level}-{steps}-seed{seed}.hdf5"
        argv = ["locomotion", "--env", name, "--level", level]
        argv += [] if run is None else ["--run", str(run)]
    else:
        raise ValueError(
            f"kind={kind!r}: the generator makes 'maze2d' or 'locomotion' data; a user's own env "
            "needs its own file (data.source)"
        )
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DatasetError(f"generating {path}: {err}") from err
    with FileLock(cache / f".{path.name}.lock"):
        return _cached(path, argv, kind, name, level, run, steps, seed)


def _cached(path: Path, argv: list, kind: str, name: str, level: str, run, steps: int, seed: int):
    """:func:`cached_dataset`'s check-then-generate, run under the file's lock."""
    stale = False
    if path.exists() and kind == "locomotion":
        from torchrl_dadp.data.generation.locomotion import GENERATOR_VERSION

        recorded = _recorded(path)
        found = None if recorded is None else recorded["generator_version"]
        # medium-replay copies the SAC run's replay buffer, which the bug never touched
        stale = found is not None and found < GENERATOR_VERSION and level != "medium-replay"
        if stale:
            warnings.warn(
                f"{path} was written by locomotion generator version {found}, whose observations "
                f"are wrong; generating it again (version {GENERATOR_VERSION})",
                stacklevel=3,
            )
        elif recorded is not None and level != "random":
            reason = _stale_actors(recorded["actors_sha256"], path, name, level, run)
            if reason is not None:
                stale = True
                warnings.warn(reason, stacklevel=3)
    if path.exists() and not stale:
        return path
    args = _parser().parse_args(
        argv
        + ["--steps", str(steps), "--seed", str(seed), "--out", str(path)]
        + (["--overwrite"] if stale else [])
    )
    try:
        (_maze2d if kind == "maze2d" else _locomotion)(args)
    except (ValueError, OSError) as err:
        raise DatasetError(f"generating {path}: {err}") from err
    return path


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.steps is None and args.kind == "locomotion":
        args.steps = 1_000_000
    if args.steps is not None and args.steps < 1:
        print(f"error: --steps must be positive, got {args.steps}", file=sys.stderr)
        return 2
    try:
        (_maze2d if args.kind == "maze2d" else _locomotion)(args)
    except (ValueError, OSError, DatasetError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
