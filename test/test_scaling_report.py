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


def _seed_file(tmp_path, seed, rows):
    """One training seed's measured file: ``rows`` maps a row to (scores, sim E) at 32k."""
    measured = {}
    for name, (scores, sim_e) in rows.items():
        measured[name] = _row(scores)
        measured[name]["plan_check"]["sim_e_normalized"] = sim_e
    run = _run({"32000": {"report": measured}})
    run["seed"] = seed
    path = tmp_path / f"seed{seed}.json"
    path.write_text(json.dumps(run))
    return path


def test_seeds_pools_every_row_against_diffuser_with_the_claim_rule(scaling, tmp_path):
    base = {0: [10.0, 20.0], 1: [30.0, 40.0], 2: [50.0, 60.0]}
    up = {0: [2.0, 4.0], 1: [3.0, 3.0], 2: [1.0, 5.0]}  # +3 every seed; episodes 2, 4, 3, 3, 1, 5
    even = {0: [-1.0, 1.0], 1: [0.0, 0.0], 2: [1.0, -1.0]}  # 0 every seed
    paths = [
        _seed_file(
            tmp_path,
            s,
            {
                "diffuser": (base[s], 1.0),
                "dadp-f": ([b + d for b, d in zip(base[s], up[s])], 0.9),
                "dadp-f-final": ([b + d for b, d in zip(base[s], even[s])], 0.4),
                "worse": ([b - 10 for b in base[s]], 0.3),
            },
        )
        for s in (0, 1, 2)
    ]
    text = scaling.seeds_table(paths, 32000)
    se = (2 / 6) ** 0.5  # sd of 2, 4, 3, 3, 1, 5 is sqrt(2)
    lines = text.splitlines()
    assert lines[0].startswith("H 128, 32,000 updates, training seeds 0, 1, 2 x 2 report episodes")
    assert "| diffuser | 35.0 ± 11.5 | +0.0 ± 0.0 | +0.0 ± 0.0 | 0 / 0 |  | 100 ± 0 % |" in text
    assert (
        f"| dadp-f | 38.0 ± 11.5 | +3.0 ± 0.0 | +3.0 ± {se:.1f} | 6 / 0 | better | 100 ± 0 % "
        "| 0.900 ± 0.000 | -10 ± 0 % | not met |"
    ) in lines
    # consistent (sim E -60 %) at a score the rule does not call worse: the target is met
    assert (
        "| dadp-f-final | 35.0 ± 11.5 | +0.0 ± 0.0 | +0.0 ± 0.4 | 2 / 2 | no difference "
        "| 100 ± 0 % | 0.400 ± 0.000 | -60 ± 0 % | met |"
    ) in lines
    (worse,) = [x for x in lines if x.startswith("| worse |")]
    assert "| worse | " in worse and "| 0 / 6 | worse |" in worse and worse.endswith("| not met |")
    with pytest.raises(ValueError, match="one file per training seed"):
        scaling.seeds_table([paths[0], paths[0]], 32000)
    with pytest.raises(
        ValueError, match=r"seed1\.json: no 'report' episodes of 'diffuser' at 64000"
    ):
        scaling.seeds_table(paths[1:], 64000)
    assert scaling.main(["seeds", *map(str, paths), "--updates", "32000", "--out",
                         str(tmp_path / "s.md")]) == 0  # fmt: skip
    assert (tmp_path / "s.md").read_text() == text + "\n"
    for s, path in zip((0, 1, 2), paths):  # diffuser at 8k: every episode 1 lower than at 32k
        run = json.loads(path.read_text())
        run["points"]["8000"] = {"report": {"diffuser": _row([b - 1 for b in base[s]])}}
        path.write_text(json.dumps(run))
    later = scaling.seeds_table(paths, 32000, against=8000).splitlines()
    assert "32,000 − 8,000 updates, each row paired with itself (same episodes):" in later
    assert "| diffuser | +1.0, +1.0, +1.0 | +1.0 ± 0.0 | +1.0 ± 0.0 | better |" in later
    assert not [x for x in later if x.startswith("| dadp-f | +")]  # not measured at 8k
