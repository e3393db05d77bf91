"""Shared fixtures: small real-environment datasets written by the tests themselves."""

from __future__ import annotations

import glob
import hashlib
import importlib.util
import os
import random
from pathlib import Path

# One OpenMP thread per process, set before torch loads its runtime and inherited by every app the
# tests start: torch.set_num_threads(1) alone still left 2-thread OpenMP regions (docs/performance.md),
# and the suite's processes share 2 cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)  # tiny models gain nothing from threads; avoids oversubscription

# Packages whose first import changes process-wide state (gymnasium_robotics registers its envs,
# pettingzoo, imported by TorchRL's env checks, sets SDL_AUDIODRIVER): imported once here, so
# that the state fixture below sees only what a test itself leaves changed.
for _name in ("gymnasium_robotics", "pettingzoo"):
    try:
        importlib.import_module(_name)
    except ImportError:
        pass


def module_from_file(path: str | Path, name: str | None = None):
    """The Python file ``path`` (relative: to the repository root) imported as a module named
    ``name`` (its stem by default): the scripts of ``benchmarks/`` and ``examples/``, which are
    not a package."""
    path = Path(__file__).resolve().parents[1] / path
    spec = importlib.util.spec_from_file_location(name or path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def example_utils(example: str):
    """``examples/<example>/utils.py`` as a module of its own name (``<example>_utils``): the examples'
    factory files are all called ``utils``, so a plain import would return whichever came first."""
    return module_from_file(Path("examples") / example / "utils.py", f"{example}_utils")


def planner_spec_of(cfg):
    """The :class:`~torchrl_dadp.modules.PlannerSpec` the DADP app reads from ``cfg`` (its
    ``make_planner_spec``)."""
    return example_utils("dadp").make_planner_spec(cfg)


def example_config(example: str, overrides=()):
    """``examples/<example>/config.yaml`` composed with ``overrides`` (Hydra's compose API: the config
    the app receives, in process)."""
    from hydra import compose, initialize_config_dir

    if example == "dadp":  # its planner sections are a structured config the app registers
        example_utils("dadp").register_planner_schema()
    path = Path(__file__).resolve().parents[1] / "examples" / example
    with initialize_config_dir(str(path), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def _hopper_episodes(num_episodes: int, seed: int, max_steps: int = 60) -> list[dict]:
    """Random-action Hopper-v5 episodes: real dynamics, terminations and timeouts."""
    env = gym.make("Hopper-v5")
    env.action_space.seed(seed)
    episodes = []
    for i in range(num_episodes):
        obs, _ = env.reset(seed=seed + i)
        observations, actions, rewards, terms, truncs = [obs], [], [], [], []
        qpos = [env.unwrapped.data.qpos.copy()]
        for t in range(max_steps):
            action = env.action_space.sample()
            obs, reward, terminated, truncated, _ = env.step(action)
            truncated = truncated or t == max_steps - 1
            observations.append(obs)
            actions.append(action)
            rewards.append(reward)
            terms.append(terminated)
            truncs.append(truncated and not terminated)
            qpos.append(env.unwrapped.data.qpos.copy())
            if terminated or truncated:
                break
        episodes.append(
            {
                "observations": np.asarray(observations),
                "actions": np.asarray(actions, dtype=np.float32),
                "rewards": np.asarray(rewards),
                "terminations": np.asarray(terms),
                "truncations": np.asarray(truncs),
                "infos": {"qpos": np.asarray(qpos)},
            }
        )
    env.close()
    return episodes


def _pointmaze_episodes(num_episodes: int, seed: int, steps: int) -> list[dict]:
    """Random-action PointMaze_UMaze-v3 episodes with dict observations."""
    import gymnasium_robotics  # noqa: F401  (registers PointMaze)

    before = set(glob.glob("/tmp/ant_maze*.xml"))
    env = gym.make("PointMaze_UMaze-v3")
    for path in set(glob.glob("/tmp/ant_maze*.xml")) - before:
        os.remove(path)  # gymnasium-robotics leaves its maze XML behind
    env.action_space.seed(seed)
    episodes = []
    for i in range(num_episodes):
        obs, _ = env.reset(seed=seed + i)
        keys = ("observation", "achieved_goal", "desired_goal")
        observations = {k: [obs[k]] for k in keys}
        actions, rewards, success = [], [], [0.0]
        for _ in range(steps):
            action = env.action_space.sample()
            obs, reward, _, _, info = env.step(action)
            for k in keys:
                observations[k].append(obs[k])
            actions.append(action)
            rewards.append(reward)
            success.append(float(info["success"]))
        episodes.append(
            {
                "observations": {k: np.asarray(v) for k, v in observations.items()},
                "actions": np.asarray(actions, dtype=np.float32),
                "rewards": np.asarray(rewards),
                "terminations": np.zeros(steps, dtype=bool),
                "truncations": np.eye(1, steps, steps - 1, dtype=bool)[0],
                "infos": {"success": np.asarray(success)},
            }
        )
    env.close()
    return episodes


def d4rl_arrays(episodes: list[dict]) -> dict[str, np.ndarray]:
    """The D4RL-format arrays holding ``episodes`` back to back."""

    def cat(fn):
        return np.concatenate([fn(ep) for ep in episodes])

    def obs(ep, key=None):
        o = ep["observations"]
        return o[key] if key else o

    flat_key = "observation" if isinstance(episodes[0]["observations"], dict) else None
    arrays = {
        "observations": cat(lambda ep: obs(ep, flat_key)[:-1]).astype(np.float32),
        "next_observations": cat(lambda ep: obs(ep, flat_key)[1:]).astype(np.float32),
        "actions": cat(lambda ep: ep["actions"]),
        "rewards": cat(lambda ep: ep["rewards"]).astype(np.float32),
        "terminals": cat(lambda ep: ep["terminations"]),
        "timeouts": cat(lambda ep: ep["truncations"]),
    }
    if flat_key:
        for key in ("desired_goal", "achieved_goal"):
            arrays[key] = cat(lambda ep, k=key: ep["observations"][k][:-1]).astype(np.float32)
            arrays[f"next_{key}"] = cat(lambda ep, k=key: ep["observations"][k][1:]).astype(
                np.float32
            )
    for key in episodes[0]["infos"]:
        arrays[f"infos/{key}"] = cat(lambda ep, k=key: ep["infos"][k][:-1])
    return arrays


@pytest.fixture(scope="session")
def hopper_episodes():
    return _hopper_episodes(12, seed=0)


@pytest.fixture(scope="session")
def pointmaze_episodes():
    return _pointmaze_episodes(3, seed=0, steps=40)


@pytest.fixture(scope="session")
def hopper_files(tmp_path_factory, hopper_episodes):
    """The same Hopper episodes as a D4RL HDF5 file and as a Minari dataset."""
    from torchrl_dadp.data import write_d4rl_hdf5, write_minari_dataset

    root = tmp_path_factory.mktemp("hopper")
    d4rl = write_d4rl_hdf5(root / "hopper-random-test.hdf5", d4rl_arrays(hopper_episodes))
    minari_root = root / "minari"
    write_minari_dataset(
        "test/hopper/random-v0",
        hopper_episodes,
        root=minari_root,
        env="Hopper-v5",
        algorithm_name="random",
    )
    return {"d4rl": d4rl, "minari_root": minari_root, "minari_id": "test/hopper/random-v0"}


@pytest.fixture(scope="session")
def pointmaze_files(tmp_path_factory, pointmaze_episodes):
    import gymnasium_robotics  # noqa: F401

    from torchrl_dadp.data import write_d4rl_hdf5, write_minari_dataset

    root = tmp_path_factory.mktemp("pointmaze")
    d4rl = write_d4rl_hdf5(root / "pointmaze-test.hdf5", d4rl_arrays(pointmaze_episodes))
    spaces = gym.spaces
    box = spaces.Box(-np.inf, np.inf, (2,), np.float64)
    obs_space = spaces.Dict(
        {
            "achieved_goal": box,
            "desired_goal": box,
            "observation": spaces.Box(-np.inf, np.inf, (4,), np.float64),
        }
    )
    write_minari_dataset(
        "test/pointmaze/random-v0",
        pointmaze_episodes,
        root=root / "minari",
        observation_space=obs_space,
        action_space=spaces.Box(-1.0, 1.0, (2,), np.float32),
        algorithm_name="random",
    )
    return {"d4rl": d4rl, "minari_root": root / "minari", "minari_id": "test/pointmaze/random-v0"}


@pytest.fixture(scope="session")
def _umaze_20k_cache():
    from torchrl_dadp.data.generation.maze2d import generate_maze2d

    return generate_maze2d("umaze", steps=20_000, seed=0, progress=False)


@pytest.fixture
def umaze_20k(_umaze_20k_cache):
    """The 20k-step generated U-Maze dataset ``(arrays, metadata)``, generated once per session;
    every test gets its own copies of the arrays."""
    arrays, metadata = _umaze_20k_cache
    return {k: np.array(v, copy=True) for k, v in arrays.items()}, dict(metadata)


def _process_state() -> dict:
    """Process-wide settings a test could leave changed for the tests after it (the suite runs in
    random order: ``--random-order-bucket=global`` in pyproject.toml)."""
    from tensordict.nn import interaction_type

    from torchrl_dadp.scores import known_reference_scores

    return {
        "exploration/interaction type": interaction_type(),
        "torch threads": torch.get_num_threads(),
        "default dtype": torch.get_default_dtype(),
        "grad mode": torch.is_grad_enabled(),
        "deterministic algorithms": torch.are_deterministic_algorithms_enabled(),
        "working directory": os.getcwd(),
        "environment variables": {
            k: v for k, v in os.environ.items() if k != "PYTEST_CURRENT_TEST"
        },
        "gymnasium registry": sorted(gym.envs.registry),
        "reference scores": sorted(known_reference_scores()),
    }


def _seed_from(nodeid: str) -> int:
    return int.from_bytes(hashlib.sha256(nodeid.encode()).digest()[:4], "little")


@pytest.fixture(autouse=True)
def _no_leaked_process_state(request):
    """Fails the test that leaves a process-wide setting changed (an order-dependence source).

    The global random streams (torch, NumPy, Python's ``random``) are set before each test from
    its own name, so what a test draws never depends on the tests that ran before it, in any
    order; they are put back afterwards."""
    rng = (torch.random.get_rng_state(), np.random.get_state(), random.getstate())
    seed = _seed_from(request.node.nodeid)
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)
    before = _process_state()
    yield
    after = _process_state()
    torch.random.set_rng_state(rng[0])
    np.random.set_state(rng[1])
    random.setstate(rng[2])
    changed = {k: (before[k], after[k]) for k in before if before[k] != after[k]}
    if "environment variables" in changed:  # only the variables that differ
        b, a = changed["environment variables"]
        changed["environment variables"] = {
            k: (b.get(k), a.get(k)) for k in sorted(b.keys() | a.keys()) if b.get(k) != a.get(k)
        }
    assert not changed, f"the test changed process-wide state (before, after): {changed}"


def _random_order(config) -> str | None:
    """The random-order options of this run as a command line would give them (``None``: off)."""
    from random_order.config import Config

    order = Config(config)
    try:
        if not order.is_enabled:
            return None
    except ValueError:  # the plugin is not loaded (-p no:random_order): no options of its own
        return None
    return f"--random-order-bucket={order.bucket_type} --random-order-seed={order.seed}"


@pytest.hookimpl(trylast=True)
def pytest_sessionstart(session):
    """Print the random-order seed first (``-q`` hides pytest's header, where the plugin prints
    it): ``-p random_order --random-order-seed=<seed>`` reruns that order."""
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    order = _random_order(session.config)
    if reporter is not None and order and not hasattr(session.config, "workerinput"):
        reporter.write_line(f"random order: {order}")


def pytest_terminal_summary(terminalreporter, config):
    order = _random_order(config)
    if order:
        terminalreporter.write_line(f"random order: {order}")
