"""Pretrained planners: a trained DADP run in one file, with the code version that made it.

A bundle holds what :func:`torchrl_dadp.load_planner` needs and nothing else: the
diffusion model's EMA weights, J (when the run trained one), both dynamics VAEs, the
normalizers, the planner settings of every evaluation of the run (``planner.json`` and
``planner_<tag>.json``), the architecture (every parameter's name and shape) and the
versions of the code and the bundle format. Weights are stored in half precision (or
8-bit per output channel for the tensors named in ``int8``), and widened to float32 on
loading. A bundle that the installed code would build differently fails with one
:class:`~torchrl_dadp.checkpoints.CheckpointError` that names both code versions.

Bundles that ship with the package live in ``torchrl_dadp/assets/pretrained/<name>.pt``;
their cards (data, training command, protocol, scores) are in ``docs/pretrained/``.

Command line::

    python -m torchrl_dadp.pretrained list
    python -m torchrl_dadp.pretrained export RUN_FOLDER out.pt [--int8 diffusion] [--card extra.json]
    python -m torchrl_dadp.pretrained evaluate pretrained:hopper-medium [--variants diffuser dadp-f]
        [--episodes 10] [--seed 0] [--json scores.json]

The parts: ``bundle`` (reading), ``export``
(writing), ``codec`` (the weights' codec),
``digests`` (the recorded digests) and
``cli`` (re-scoring, the command line).

Examples:
    >>> from torchrl_dadp.pretrained import quantize_int8, dequantize
    >>> import torch
    >>> w = torch.tensor([[0.5, -1.0, 0.25], [2.0, 0.0, -2.0]])
    >>> q = quantize_int8(w)
    >>> q["int8"].dtype, q["scale"].flatten().tolist()
    (torch.int8, [0.007874015718698502, 0.015748031437397003])
    >>> bool((dequantize(q) - w).abs().max() <= q["scale"].max() / 2)
    True
"""

from torchrl_dadp.pretrained.bundle import (
    PREFIX,
    PretrainedBundle,
    available_pretrained,
    card_summary,
    is_bundle_source,
    read_pretrained,
)
from torchrl_dadp.pretrained.cli import evaluate_pretrained, shipped_scores
from torchrl_dadp.pretrained.codec import dequantize, quantize_int8
from torchrl_dadp.pretrained.digests import (
    DIGESTS_FILE,
    PRETRAINED_DIR,
    check_bundle_digest,
    check_shipped_digest,
    digest_path,
    record_digest,
    recorded_digests,
    write_bundle_digest,
)
from torchrl_dadp.pretrained.export import export_pretrained

__all__ = [
    "DIGESTS_FILE",
    "PREFIX",
    "PRETRAINED_DIR",
    "PretrainedBundle",
    "check_bundle_digest",
    "check_shipped_digest",
    "digest_path",
    "write_bundle_digest",
    "record_digest",
    "recorded_digests",
    "available_pretrained",
    "export_pretrained",
    "read_pretrained",
    "evaluate_pretrained",
    "shipped_scores",
    "card_summary",
    "is_bundle_source",
    "quantize_int8",
    "dequantize",
]
