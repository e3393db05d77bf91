"""The mutation check counts a planted bug as caught only when a test fails an assertion."""

from __future__ import annotations

from pathlib import Path

import mutation_check

# messages as pytest's JUnit report writes them (no type attribute: the message says it)
REPORT = """<?xml version="1.0" encoding="utf-8"?>
<testsuites><testsuite name="pytest" tests="7">
  <testcase classname="test.test_models" name="test_closed_form">
    <failure message="assert 1.0 == 2.0">the values differ</failure>
  </testcase>
  <testcase classname="test.test_guidance" name="test_raises">
    <failure message="Failed: DID NOT RAISE &lt;class 'ValueError'&gt;">pytest.raises saw nothing</failure>
  </testcase>
  <testcase classname="test.test_windows" name="test_close">
    <failure message="AssertionError: Tensor-likes are not close!">torch.testing</failure>
  </testcase>
  <testcase classname="test.test_planner" name="test_shapes">
    <failure message="RuntimeError: size mismatch">traceback</failure>
  </testcase>
  <testcase classname="test.test_windows" name="test_leaks">
    <failure message="AssertionError: the test changed process-wide state (before, after): {}">fixture</failure>
  </testcase>
  <testcase classname="test.test_loaders" name="test_fixture">
    <error message="failed on setup with &quot;ImportError: x&quot;">traceback</error>
  </testcase>
  <testcase classname="test.test_loaders" name="test_passes"/>
</testsuite></testsuites>
"""


def test_only_failed_assertions_count_as_caught(tmp_path: Path):
    report = tmp_path / "report.xml"
    report.write_text(REPORT)
    caught, other = mutation_check.assertion_failures(report)
    assert caught == [
        "test.test_models::test_closed_form",
        "test.test_guidance::test_raises",
        "test.test_windows::test_close",
    ]
    assert [o.split(" (")[0] for o in other] == [
        "test.test_planner::test_shapes",  # another exception: not an assertion
        "test.test_windows::test_leaks",  # the state fixture: an order problem, not the bug
        "test.test_loaders::test_fixture",  # a setup error
    ]


def test_every_mutation_names_text_found_once():
    root = Path(mutation_check.ROOT)
    for m in mutation_check.MUTATIONS:
        assert (root / m.path).read_text().count(m.old) == 1, m.name
