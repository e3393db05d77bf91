"""TorchRL's CSV logger with a header line in every scalar file (``step,<name>``).

TorchRL's :class:`~torchrl.record.loggers.CSVLogger` writes bare ``step,value`` rows; a file a
person opens, or reads with ``pandas.read_csv``, should say what its columns are.

Examples:
    >>> import tempfile
    >>> from pathlib import Path
    >>> folder = tempfile.mkdtemp()
    >>> logger = HeaderCSVLogger("run", log_dir=folder)
    >>> logger.log_scalar("loss_mse", 0.5, step=10)
    >>> (Path(folder) / "run" / "scalars" / "loss_mse.csv").read_text().splitlines()
    ['step,loss_mse', '10,0.5']
"""

from __future__ import annotations

import os

from torchrl.record.loggers import CSVLogger
from torchrl.record.loggers.csv import CSVExperiment

__all__ = ["HeaderCSVLogger", "check_logger_backend", "make_stage_logger"]

BACKENDS = {"csv": None, "tensorboard": "tensorboard", "wandb": "wandb"}


class _HeaderCSVExperiment(CSVExperiment):
    def add_scalar(self, name: str, value: float, global_step: int | None = None):
        path = os.path.join(self.log_dir, "scalars", f"{name}.csv")
        if path not in self.files and not os.path.isfile(path):
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "w") as f:
                f.write(f"step,{os.path.basename(name)}\n")
        super().add_scalar(name, value, global_step)


class HeaderCSVLogger(CSVLogger):
    """:class:`~torchrl.record.loggers.CSVLogger` whose scalar files start with ``step,<name>``."""

    def _create_experiment(self) -> CSVExperiment:
        log_dir = os.path.join(self.log_dir, self.exp_name)
        return _HeaderCSVExperiment(
            log_dir, video_format=self.video_format, video_fps=self.video_fps
        )


def check_logger_backend(backend: str | None) -> None:
    """Refuse an unknown backend, or one whose package is not installed, before any training.

    Examples:
        >>> check_logger_backend("csv")
        >>> check_logger_backend("mlflowx")
        Traceback (most recent call last):
        ...
        ValueError: logger.backend='mlflowx': expected one of ['csv', 'tensorboard', 'wandb', 'none']
    """
    import importlib.util

    if backend in (None, "", "none"):
        return
    if backend not in BACKENDS:
        raise ValueError(f"logger.backend={backend!r}: expected one of {[*BACKENDS, 'none']}")
    package = BACKENDS[backend]
    if package is not None and importlib.util.find_spec(package) is None:
        raise ValueError(
            f"logger.backend={backend!r} needs the optional {package!r} package "
            f"(pip install {package}), or use logger.backend=csv"
        )


def make_stage_logger(backend: str | None, name: str, log_dir: str = "logs"):
    """A TorchRL logger (``None`` for ``"none"``): CSV files with headers, TensorBoard or W&B.

    ``name`` names the experiment's folder under ``log_dir``: a plain name (no ``/``, no
    ``..``; the apps' ``logger.exp_name``), else a ``ValueError``."""
    from torchrl.record.loggers import get_logger

    from torchrl_dadp.files import check_file_name

    check_file_name(name, "logger.exp_name")
    check_logger_backend(backend)
    if backend in (None, "", "none"):
        return None
    if backend == "csv":
        return HeaderCSVLogger(name, log_dir=log_dir)
    return get_logger(backend, logger_name=log_dir, experiment_name=name)
