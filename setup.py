"""Installation script for torchrl_dadp.

Install torch first (the README's table: PyTorch's CPU index for the CPU wheel, its CUDA index for
a GPU); an unpinned torch pulled in by torchrl from PyPI would be a multi-GB CUDA build.
"""

from pathlib import Path

from setuptools import find_packages, setup

ROOT = Path(__file__).parent
version = {}
exec((ROOT / "torchrl_dadp" / "_version.py").read_text(), version)

# the example apps: Hydra configs and the sweep launchers (hydra/launcher=local | slurm |
# submitit_local, as they ran here), plots, progress bars
EXAMPLES = [
    "hydra-core>=1.3,<1.4",
    "hydra-joblib-launcher>=1.2,<1.3",
    "hydra-submitit-launcher>=1.2,<1.3",
    "submitit>=1.5,<1.6",
    "matplotlib",
    "tqdm",
]
EXTRAS_ALL = [
    "gymnasium[mujoco]>=1.2",
    "gymnasium-robotics>=1.4",
    "mujoco>=4.1,<4.3",  # the simulator the reference scores were computed with (envs.SIMULATOR)
    "minari>=0.5.3",
    *EXAMPLES,
]
# the API reference (docs/api): Sphinx's autodoc, napoleon and intersphinx
DOCS = ["sphinx>=7.2"]
# the suite builds the API reference too (test/test_api_reference.py)
TEST_TOOLS = ["pytest>=8", "pytest-random-order>=1.1", "pytest-xdist>=3", *DOCS]

setup(
    name="torchrl_dadp",
    version=version["__version__"],
    description=(
        "Dynamics-Aligned Diffusion Planning (DADP) for offline RL, as TorchRL components"
    ),
    long_description=(ROOT / "README.md").read_text(encoding="utf-8"),
    long_description_content_type="text/markdown",
    license="MIT",
    python_requires=">=3.10",
    packages=find_packages(include=["torchrl_dadp", "torchrl_dadp.*"]),
    package_data={"torchrl_dadp": ["assets/*", "assets/**/*"]},
    # the core, as TorchRL's own: the tensors, the RL stack, Gymnasium's API and the HDF5 reader
    install_requires=[
        "torch>=2.11",
        "torchrl>=0.15,<0.16",  # TrajectoryWindowSampler extends SliceSampler hooks of 0.15
        "tensordict>=0.15.2,<0.16",
        "gymnasium>=1.2",
        "numpy",
        "h5py>=3.10",
        "filelock",  # cached datasets: one process generates, the others wait
    ],
    extras_require={
        # MuJoCo locomotion and PointMaze envs, and the datasets generated from them
        "envs": ["gymnasium[mujoco]>=1.2", "gymnasium-robotics>=1.4", "mujoco>=4.1,<4.3"],
        "minari": ["minari>=0.5.3"],
        "examples": EXAMPLES,
        "tensorboard": ["tensorboard"],  # logger.backend=tensorboard
        "docs": DOCS,
        "all": EXTRAS_ALL,
        # the README's commands install ".[test]": everything the suite and the apps use
        "test": [*EXTRAS_ALL, *TEST_TOOLS],
        "dev": [*EXTRAS_ALL, *TEST_TOOLS, "ruff"],
    },
)
