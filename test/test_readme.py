"""The README's Quickstart is what CI runs, and it never pulls an unpinned torch."""

from __future__ import annotations

import re
import subprocess
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _quickstart_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip() and not line.startswith("#")]


def test_quickstart_has_two_commands_pinning_torch():
    commands = _quickstart_commands()
    assert len(commands) == 2
    for command in commands:
        assert "torch==2.13.0" in command, command
    assert "pytest" in commands[1]


def test_ci_runs_the_readme_test_command():
    out = subprocess.run(
        ["bash", str(ROOT / ".ci" / "run"), "--print"], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == _quickstart_commands()[1]


def _blocks(path: Path, heading: str) -> list[str]:
    """The python blocks of one ``## heading`` section of a markdown file."""
    section = path.read_text().split(f"## {heading}", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_training_page_model_block_runs():
    """docs/training.md's "Models, losses and the planner" block runs as written: every name it
    uses is defined there, and the planner it builds plans."""
    from tensordict import TensorDict

    (code,) = _blocks(ROOT / "docs" / "training.md", "Models, losses and the planner")
    namespace: dict = {}
    exec(compile(code, "docs/training.md", "exec"), namespace)
    assert namespace["plans"].shape == (4, 32, 14)
    td = namespace["planner"](TensorDict({"observation": namespace["torch"].zeros(2, 11)}, [2]))
    assert td["action"].shape == (2, 3) and td["action"].isfinite().all()


def test_readme_trainer_composition_runs(tmp_path, monkeypatch):
    """docs/training.md's "Composing with TorchRL's Trainer" block runs as written."""
    (code,) = _blocks(ROOT / "docs" / "training.md", "Composing with TorchRL's `Trainer`")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "docs/training.md", "exec"), namespace)
    step, summary = namespace["evaluation"].history[-1]
    assert step == 200 and summary["episodes"] == 2
    assert namespace["trainer"]._optim_count == 200
    (scalars,) = (tmp_path / "logs" / "dadp" / "scalars").glob("loss_diffusion*")
    assert scalars.read_text().splitlines()[0] == f"step,{scalars.stem}"  # says what it holds


def test_readme_plan_with_a_trained_planner_runs(tmp_path, monkeypatch):
    """The README's "Plan with a trained DADP in your own loop" block runs as written on an app run."""
    import sys

    run = tmp_path / "outputs" / "dadp" / "maze2d-umaze" / "cpu"
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "dadp" / "dadp.py"),
            "preset=smoke",
            "threads=1",
            f"data.cache={tmp_path / 'cache'}",
            f"hydra.run.dir={run}",
        ],
        cwd=tmp_path,
        check=True,
        capture_output=True,
    )
    text = (ROOT / "README.md").read_text()
    section = text.split("## Plan with a trained DADP in your own loop", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    planner, rollout = namespace["planner"], namespace["rollout"]
    assert planner.horizon == 16 and planner.replan_every == 8  # the smoke run's settings
    assert planner.guide.beta_forward > 0 and planner.guide.beta_inverse == 0  # dadp-f
    steps = rollout["planner", "step"].reshape(-1).tolist()
    assert steps[:10] == [0, 1, 2, 3, 4, 5, 6, 7, 0, 1]  # a plan executed over 8 steps


def test_readme_planner_from_its_three_parts_is_the_trained_one():
    """The README's three-part block (after the own-loop block) builds the planner that
    ``load_planner`` loads: the same actions under deterministic exploration."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_dadp.envs import make_maze2d_env

    code = _blocks(ROOT / "README.md", "Plan with a trained DADP in your own loop")[1]
    namespace: dict = {}  # the block defines every name it uses
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        exec(compile(code, "README.md", "exec"), namespace)
        planner, trained = namespace["planner"], namespace["trained"]
        rollouts = []
        for policy in (trained, planner):  # the same episode (a fresh env of the same seed)
            env = make_maze2d_env("umaze", seed=1)
            env.append_transform(policy.make_tensordict_primer())
            rollouts.append(env.rollout(300, policy=policy))
    assert planner.horizon == 128 and planner.replan_every == 32
    reference, ours = rollouts
    assert reference["action"].shape == ours["action"].shape == (300, 2)
    assert (reference["action"] == ours["action"]).all()


def test_readme_plan_with_a_pretrained_planner_runs():
    """The README's "Plan with a pretrained DADP" block runs as written on the shipped bundle."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Plan with a pretrained DADP", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    planner, rollout = namespace["planner"], namespace["rollout"]
    assert planner.horizon == 32 and planner.replan_every == 1 and planner.guide.beta_forward > 0
    assert rollout["action"].abs().max() <= 1 and rollout["action"].isfinite().all()
    assert rollout.shape[-1] >= 20  # the hopper stands for a while under the pretrained planner
    maze_planner, path = namespace["maze_planner"], namespace["path"]
    assert maze_planner.horizon == 128 and maze_planner.replan_every == 32
    assert path.shape[-1] == 300 and path["next", "success"].any()  # it reaches the goal


def test_core_dependencies_are_torchrls_and_the_rest_are_extras(monkeypatch):
    import setuptools

    captured = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kwargs: captured.update(kwargs))
    exec(
        compile((ROOT / "setup.py").read_text(), "setup.py", "exec"),
        {"__file__": str(ROOT / "setup.py")},
    )
    names = {re.split(r"[<>=\[]", r)[0] for r in captured["install_requires"]}
    # filelock: the dataset cache's lock (a dependency of torch already)
    assert names == {"torch", "torchrl", "tensordict", "gymnasium", "numpy", "h5py", "filelock"}
    extras = captured["extras_require"]
    test = {re.split(r"[<>=\[]", r)[0] for r in extras["test"]}
    # the README installs ".[test]": the apps' and the suite's needs are all there
    assert {
        "hydra-core",
        "hydra-joblib-launcher",  # the apps' default launcher of sweeps (-m)
        "hydra-submitit-launcher",
        "matplotlib",
        "minari",
        "gymnasium-robotics",
        "mujoco",
        "tqdm",
        "pytest",
    } <= test


def test_the_library_imports_without_hydra_or_matplotlib():
    import sys

    code = (
        "import sys; import torchrl_dadp, torchrl_dadp.modules, torchrl_dadp.objectives, "
        "torchrl_dadp.data, torchrl_dadp.envs, torchrl_dadp.trainers; "
        "bad = [m for m in ('hydra', 'matplotlib', 'minari') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_readme_bring_your_own_data_block_runs(tmp_path, monkeypatch):
    """The "Bring your own data" block on a file in D4RL's frame under D4RL's upstream name."""
    from test_loaders import TestD4RLMaze2DFrame

    from torchrl_dadp.data import write_d4rl_hdf5
    from torchrl_dadp.data.generation.maze2d import generate_maze2d
    from torchrl_dadp.envs import MAZES

    arrays, _ = generate_maze2d("umaze", steps=3000, seed=0, progress=False)
    arrays = {k: v for k, v in arrays.items() if not k.startswith("infos/")}
    d4rl = TestD4RLMaze2DFrame._to_d4rl_frame(arrays, MAZES["umaze"])
    write_d4rl_hdf5(tmp_path / "maze2d-umaze-sparse-v1.hdf5", d4rl)
    monkeypatch.setenv("D4RL_DATASET_DIR", str(tmp_path))
    text = (ROOT / "README.md").read_text()
    section = text.split("## Bring your own data", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    rb = namespace["rb"]
    assert rb.metadata["maze2d_frame"] == "d4rl (row, col) converted to pointmaze (detected)"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no conflicting-batch-size warning either
        assert rb.sample(4).shape == (4, 128)  # the batch counts windows, as batch_size= does


def _install_lines() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"`(python -m pip install torch==[^`]+)`", text)


def test_the_install_lines_agree_with_setup_py():
    """Every install line of the README pins the Quickstart's torch, which setup.py accepts; the
    CPU line uses PyTorch's CPU index and the GPU line a CUDA one; the simulator bound is setup.py's;
    the LICENSE file is the license setup.py declares."""
    setup = (ROOT / "setup.py").read_text()
    lines = _install_lines()
    quickstart = _quickstart_commands()[0]
    pinned = re.search(r"torch==(\S+)", quickstart).group(1)
    assert {re.search(r"torch==(\S+)", line).group(1) for line in lines} == {pinned}
    minimum = re.search(r'"torch>=([\d.]+)"', setup).group(1)
    as_tuple = lambda v: tuple(int(x) for x in v.split(".")[:2])  # noqa: E731
    assert as_tuple(pinned) >= as_tuple(minimum)
    assert any("--index-url https://download.pytorch.org/whl/cpu" in line for line in lines)
    assert any(
        re.search(r"--index-url https://download.pytorch.org/whl/cu\d+", line) for line in lines
    )
    bound = re.search(r'"mujoco(>=[\d.]+,<[\d.]+)"', setup).group(1)
    assert f"`mujoco{bound}`" in (ROOT / "README.md").read_text()
    assert re.search(r'license="MIT"', setup) and (ROOT / "LICENSE").read_text().startswith(
        "MIT License"
    )


def test_the_cpu_install_line_resolves_torch_to_a_cpu_build(tmp_path):
    """pip resolves the README's CPU line (a dry run: nothing is installed) to torch 2.13.0's
    CPU build, from PyTorch's CPU index where it can be reached, or a local wheel folder."""
    import json
    import shlex
    import sys

    (line,) = [x for x in _install_lines() if "/whl/cpu" in x]
    args = shlex.split(line)[4:]  # after "python -m pip install"
    report = tmp_path / "report.json"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--dry-run",
            "--no-deps",
            "--ignore-installed",
            "--quiet",
            "--retries",
            "0",
            "--timeout",
            "5",
            "--report",
            str(report),
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    if out.returncode != 0 or not report.exists():
        import pytest

        pytest.skip(f"no package index reachable for a dry run: {out.stderr.strip()[-200:]}")
    (torch_entry,) = [
        i for i in json.loads(report.read_text())["install"] if i["metadata"]["name"] == "torch"
    ]
    version, url = torch_entry["metadata"]["version"], torch_entry["download_info"]["url"]
    assert version.startswith("2.13.0") and ("+cpu" in version or "cpu" in url), (version, url)


def test_another_simulator_warns_once(monkeypatch):
    import warnings

    import pytest

    from torchrl_dadp.envs import simulator

    monkeypatch.setattr(simulator, "_warned", False)
    monkeypatch.setattr(simulator, "simulator_versions", lambda: {"mujoco": "3.1.6"})
    with pytest.warns(
        UserWarning, match=r"mujoco 3\.1\.6 is installed; .* measured with mujoco 4\.2\.0"
    ):
        assert simulator.check_simulator() is False
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        simulator.check_simulator()  # once per process
    monkeypatch.setattr(simulator, "simulator_versions", lambda: {"mujoco": "4.2.3"})
    assert simulator.check_simulator() is True  # another patch release: the same dynamics


def test_readme_and_docs_tell_their_history_by_date_or_commit():
    """No "session N": the project's history is told by date, version or commit."""
    offenders = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if (
                re.search(r"\b[Ss]essions?\b(?! ?-?scoped)(?!\")", line)
                and 'scope="session"' not in line
            ):
                offenders.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:80]}")
    assert not offenders, "\n".join(offenders)
