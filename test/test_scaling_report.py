"""benchmarks/scaling.py report: the tables of a measured run, its label and the card's shipping rule."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from conftest import module_from_file

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scaling():
    sys.path.insert(0, str(ROOT / "benchmarks"))  # scaling.py imports its neighbour
    try:
        yield module_from_file("benchmarks/scaling.py")
    finally:
        sys.path.pop(0)


def _row(scores):
    n = len(scores)
    mean = sum(scores) / n
    se = (sum((s - mean) ** 2 for s in scores) / (n - 1)) ** 0.5 / n**0.5
    check = {"sim_e_normalized": 1.0, "sim_e_first_normalized": 0.1, "success_rate": 1.0}
    check["mean_time_to_goal"] = 50.0
    return {"scores": scores, "score_mean": mean, "score_se": se, "plan_check": check,
            "seconds_per_plan": 0.01}  # fmt: skip


def _run(points, label=None):
    run = {"run": "runs/H128/seed0", "horizon": 128, "seed": 0, "validation_seed": 100,
           "report_seed": 0, "points": points}  # fmt: skip
    if label:
        run["label"] = label
    return run


BASE = {"diffuser": [10.0, 20.0], "dadp-f": [30.0, 40.0], "dadp-i": [50.0, 60.0]}


def _report(scaling, tmp_path, update, later, extra=None, label=None):
    """The report of a run measured at 8k (BASE) and at ``update`` (``later``), against 8k."""
    points = {
        "8000": {"validation": {k: _row(v) for k, v in BASE.items()}},
        str(update): {"validation": {k: _row(v) for k, v in later.items()}},
        **(extra or {}),
    }
    path = tmp_path / "run.json"
    path.write_text(json.dumps(_run(points, label=label)))
    return scaling.report([path], tmp_path / "out.md", against=8000)


def test_the_pooled_validation_rule_pairs_the_three_variants_by_episode(scaling, tmp_path):
    # 64k: every episode up by 1, 2, 3, 4, 5, 6: paired mean 3.5, s.e. sd(1..6) / sqrt(6)
    later = {"diffuser": [11.0, 22.0], "dadp-f": [33.0, 44.0], "dadp-i": [55.0, 66.0]}
    extra = {"16000": {"validation": {"diffuser": _row([0.0, 0.0])}}}  # not every variant: no line
    text = _report(scaling, tmp_path, 64000, later, extra, label="H128 (64k run)")
    se = (sum((d - 3.5) ** 2 for d in range(1, 7)) / 5) ** 0.5 / 6**0.5
    want = (
        f"- validation, pooled diffuser/dadp-f/dadp-i (6 paired), 64,000 − 8,000: +3.5 ± {se:.1f} "
        "(ships by the card's rule: Δ > 1 s.e.)"
    )
    assert want in text.splitlines()
    assert "16,000 − 8,000" not in text
    assert "### H 128, training seed 0 (H128 (64k run))" in text
    assert (tmp_path / "out.png").exists()


def test_a_later_point_within_one_standard_error_does_not_ship(scaling, tmp_path):
    later = {"diffuser": [11.0, 19.0], "dadp-f": [31.0, 39.0], "dadp-i": [52.0, 58.0]}
    text = _report(scaling, tmp_path, 32000, later)
    (line,) = [x for x in text.splitlines() if "pooled" in x]
    assert "32,000 − 8,000: +0.0 ±" in line and line.endswith(
        "(does not ship by the card's rule: Δ > 1 s.e.)"
    )
    assert "### H 128, training seed 0 (runs/H128/seed0)" in text  # no label: the run's folder
