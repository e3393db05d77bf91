"""Statistics of evaluation episodes: mean ± s.e., paired differences on common episodes, pooled
moments, bootstrap intervals and the claim rule of docs/protocol.md."""

from __future__ import annotations

import math

import numpy as np

from torchrl_dadp.scores import normalized_score

__all__ = [
    "bootstrap_interval",
    "claim_verdict",
    "mean_se",
    "paired_difference",
    "pool_moments",
    "score_summary",
]


def bootstrap_interval(
    values, *, confidence: float = 0.95, samples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean."""
    values = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(samples, len(values)), replace=True).mean(1)
    lo, hi = np.quantile(means, [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(lo), float(hi)


def score_summary(returns, name: str | None) -> dict[str, float]:
    """Mean ± standard error of normalized scores (Diffuser's ``read_results``), with a bootstrap interval.

    Examples:
        >>> s = score_summary([161.86, 23.85], "maze2d-umaze-v1")
        >>> round(s["score_mean"], 3), round(s["score_se"], 3)
        (50.0, 50.0)
    """
    returns = np.asarray(returns, dtype=np.float64)
    scores = np.asarray(normalized_score(name, returns), dtype=np.float64)
    n = len(scores)
    mean, se = mean_se(scores)
    lo, hi = bootstrap_interval(scores) if n > 1 else (float("nan"), float("nan"))
    return {
        "episodes": n,
        "return_mean": float(returns.mean()),
        "score_mean": mean,
        "score_se": se,
        "score_ci_low": lo,
        "score_ci_high": hi,
        "scores": [float(x) for x in np.atleast_1d(scores)],
    }


def mean_se(values) -> tuple[float, float]:
    """Mean and standard error (``std(ddof=1) / √n``; NaN for fewer than 2 values).

    Examples:
        >>> mean_se([1.0, 2.0, 3.0])
        (2.0, 0.5773502691896258)
        >>> mean_se([4.0])
        (4.0, nan)
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(v) == 0:
        raise ValueError("mean_se needs at least one value")
    se = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")
    return float(v.mean()), se


def claim_verdict(seed_differences, episode_differences) -> str:
    """The project's claim rule for a paired comparison over training seeds (docs/protocol.md):
    ``"better"`` / ``"worse"`` only when the mean paired difference is beyond 2 s.e. both over the
    seeds' mean differences and over all paired episodes; ``"no difference"`` otherwise; ``"–"``
    with fewer than 2 of either.

    Examples:
        >>> claim_verdict([2.0, 2.5, 1.5], [2.0, 3.0, 1.0, 2.0, 2.5, 1.5])
        'better'
        >>> claim_verdict([2.0, -1.0, 1.0], [2.0, -1.0, 1.0])
        'no difference'
    """
    if len(seed_differences) < 2 or len(episode_differences) < 2:
        return "–"
    (m, se), (me, see) = mean_se(seed_differences), mean_se(episode_differences)
    if m > 2 * se and me > 2 * see:
        return "better"
    if m < -2 * se and me < -2 * see:
        return "worse"
    return "no difference"


def paired_difference(scores, baseline) -> tuple[float, float]:
    """Mean and standard error of the per-episode differences ``scores − baseline``.

    For two policies evaluated on the same episodes (same starts, same sampling noise),
    the paired difference removes the episodes' shared difficulty from the comparison.

    Examples:
        >>> m, se = paired_difference([3.0, 5.0, 7.0], [1.0, 4.0, 5.0])
        >>> round(m, 4), round(se, 4)
        (1.6667, 0.3333)
    """
    a, b = np.asarray(scores, dtype=np.float64), np.asarray(baseline, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or len(a) < 2:
        raise ValueError(
            f"paired_difference needs two equal-length lists of >= 2 episodes, got {a.shape} and {b.shape}"
        )
    return mean_se(a - b)


def pool_moments(means, stds, counts) -> tuple[float, float]:
    """Mean and standard error of the union of groups given their means, sample stds (ddof 1), sizes.

    Examples:
        >>> m, se = pool_moments([1.0, 3.0], [0.0, 0.0], [2, 2])  # samples 1, 1, 3, 3
        >>> m, round(se, 6)
        (2.0, 0.57735)
    """
    n = sum(counts)
    mean = sum(c * m for c, m in zip(counts, means)) / n
    ss = sum((c - 1) * s**2 + c * (m - mean) ** 2 for c, m, s in zip(counts, means, stds) if c)
    return mean, (math.sqrt(ss / (n - 1) / n) if n > 1 else float("nan"))
