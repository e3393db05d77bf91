"""Plant deliberate bugs in the core math, one at a time, and show that the default suite catches each.

    python test/mutation_check.py                 # every mutation, in a temporary copy of the tree
    python test/mutation_check.py --only ddpm-variance ranking
    python test/mutation_check.py --list

Each mutation replaces one exact piece of source text (the script refuses a mutation whose text is
not found, so it cannot silently test nothing) in a copy of the working tree, then runs the default
suite there (the core test modules first, in order, so that a caught bug fails fast, then the rest;
it stops after ``--maxfail`` failing tests). First the unmutated copy runs the whole suite and must
pass: a copy that fails already would count every mutation as caught. The test that caught a
mutation is then run alone on the unmutated copy, and counts only if it passes there. Mutations of
the reliability layer (fsync, the run lock, the name check, the pickle refusal, the app's input
checks) run the reliability tests first.

A mutation is *caught* only when a test **fails an assertion** (an ``AssertionError``, or pytest's
``Failed``: ``pytest.raises`` that saw nothing, ``pytest.fail``), read from the run's JUnit XML
report. A collection or import error, an error in a fixture's setup, a test that raises some other
exception, the suite's time limit and the process-state fixture of ``conftest.py`` do not count:
each of them can fail on a copy without the bug being seen. The report is one line per mutation
with the test that caught it (or why it did not count) and a summary; the exit status is 1 when
any mutation survives. The tree itself is never modified.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE_FIRST = [
    "test/test_models.py",
    "test/test_guidance.py",
    "test/test_planner.py",
    "test/test_normalization.py",
    "test/test_returns_scores.py",
    "test/test_windows.py",
    "test/test_loaders.py",
]


# the tests that catch this mutants, run first (one each: --maxfail 1 stops there)
RELIABILITY_TEST = "test/test_reliability.py::test_dadp_app_rejects_bad_settings_before_training"
SECURITY_TEST = "test/test_security.py::test_a_bundle_never_imports_the_module_its_card_names"
DETERMINISM_TEST = "test/test_runtime.py::test_deterministic_reads_back_every_kernel_it_pinned"
LINK_TEST = (
    "test/test_security.py::test_a_stage_name_is_a_plain_name_and_a_linked_trainer_state_is_refused"
)
CONFIG_TEST = "test/test_reliability.py::test_every_app_checks_its_whole_config_first"
MINARI_TEST = (
    "test/test_security.py::test_an_interrupted_minari_write_leaves_the_old_dataset_readable"
)

RELIABILITY_FIRST = [
    "test/test_security.py",
    "test/test_reliability.py",
    "test/test_runtime.py",
    "test/test_bad_input.py",
]


@dataclass(frozen=True)
class Mutation:
    name: str
    what: str
    path: str
    old: str
    new: str
    first: tuple[str, ...] = tuple(CORE_FIRST)  # the test modules run first (fail fast)


MUTATIONS = [
    Mutation(
        "ranking",
        "best-of-K keeps the candidate J ranks lowest",
        "torchrl_dadp/modules/planner/proposal.py",
        "best = self.return_predictor(plans, level).argmax(-1)",
        "best = self.return_predictor(plans, level).argmin(-1)",
    ),
    Mutation(
        "ddpm-mean",
        "DDPM posterior mean: √α_t dropped from the τ^i coefficient",
        "torchrl_dadp/modules/diffusion/process.py",
        '"posterior_mean_coef2": (1.0 - ac_prev) * alphas.sqrt() / (1.0 - ac),',
        '"posterior_mean_coef2": (1.0 - ac_prev) * alphas / (1.0 - ac),',
    ),
    Mutation(
        "ddpm-variance",
        "DDPM reverse variance 1.5 x the posterior variance",
        "torchrl_dadp/modules/diffusion/process.py",
        "variance = log_var.exp() if t_prev >= 0 else torch.zeros_like(log_var)",
        "variance = 1.5 * log_var.exp() if t_prev >= 0 else torch.zeros_like(log_var)",
    ),
    Mutation(
        "ddim-mean",
        "DDIM jump uses ᾱ of the current step for τ̂^0",
        "torchrl_dadp/modules/diffusion/process.py",
        "mean = ab_prev.sqrt() * x0 + (1 - ab_prev - variance).clamp_min(0).sqrt() * eps",
        "mean = ab.sqrt() * x0 + (1 - ab_prev - variance).clamp_min(0).sqrt() * eps",
    ),
    Mutation(
        "ddim-eta",
        "DDIM noise scaled by η instead of η²",
        "torchrl_dadp/modules/diffusion/process.py",
        "variance = self.eta**2 * full",
        "variance = self.eta * full",
    ),
    Mutation(
        "schedule",
        "cosine schedule offset s ignored in the numerator",
        "torchrl_dadp/modules/diffusion/schedules.py",
        "alphas_cumprod = torch.cos(((x / num_steps) + s) / (1 + s) * math.pi * 0.5) ** 2",
        "alphas_cumprod = torch.cos(((x / num_steps)) / (1 + s) * math.pi * 0.5) ** 2",
    ),
    Mutation(
        "guidance-sign",
        "the guided mean descends λJ − βE instead of ascending it",
        "torchrl_dadp/modules/guidance.py",
        "delta = step * grad\n",
        "delta = -step * grad\n",
    ),
    Mutation(
        "energy",
        "dynamics energy with absolute instead of squared residuals",
        "torchrl_dadp/modules/guidance.py",
        "return self.vae.energy_residual(s, a, s_next).pow(2).sum(-1)",
        "return self.vae.energy_residual(s, a, s_next).abs().sum(-1)",
    ),
    Mutation(
        "conditioning",
        "inpainting writes the sample over the conditioned values",
        "torchrl_dadp/modules/layout.py",
        "return torch.where(self.mask, self.values.to(x.dtype), x)",
        "return torch.where(self.mask, x, self.values.to(x.dtype))",
    ),
    Mutation(
        "return-targets",
        "discounted returns: the discount is not compounded across doubling steps",
        "torchrl_dadp/data/returns.py",
        "        b[:-step] = b[:-step] * b[step:]\n",
        "        b[:-step] = b[:-step]\n",
    ),
    Mutation(
        "normalizer",
        "limits normalizer scale is the full range instead of half of it",
        "torchrl_dadp/normalization.py",
        "return (high + low) / 2, (high - low) / 2",
        "return (high + low) / 2, (high - low)",
    ),
    Mutation(
        "clip-denoised",
        "clip_denoised clamps nothing: the predicted τ^0 is used as it is",
        "torchrl_dadp/modules/diffusion/process.py",
        "x0 = x0.clamp(-self.clip_range, self.clip_range)",
        "x0 = x0",
    ),
    Mutation(
        "pre-guide",
        "Diffuser's value guide scales its gradient by the posterior std, not the variance",
        "torchrl_dadp/modules/guidance.py",
        "grad = extract(self.process.posterior_variance, t, x.shape) * grad",
        "grad = extract(self.process.posterior_variance, t, x.shape).sqrt() * grad",
    ),
    Mutation(
        "variance-weights",
        "variance-weighted γ_t proportional to the variance instead of its inverse",
        "torchrl_dadp/modules/guidance.py",
        "inv = 1.0 / self.vae.decoded_variance(inputs).mean(-1)",
        "inv = self.vae.decoded_variance(inputs).mean(-1)",
    ),
    Mutation(
        "plan-inconsistency",
        "E_eval compares the executed step with the plan's current state, not its next one",
        "torchrl_dadp/envs/evaluation.py",
        "nxt = (steps + 1).clamp_max(horizon - 1)",
        "nxt = steps.clamp_max(horizon - 1)",
    ),
    # the reliability layer (docs/reliability.md)
    Mutation(
        "fsync",
        "a flush to disk that fails is ignored, so an unsynced file is published",
        "torchrl_dadp/files.py",
        "    try:\n        os.fsync(fd)\n    finally:",
        "    try:\n        with contextlib.suppress(OSError):\n            os.fsync(fd)\n    finally:",
        tuple(RELIABILITY_FIRST),
    ),
    Mutation(
        "run-lock",
        "the run folder is not locked: a second app trains into the first one's states",
        "torchrl_dadp/runtime.py",
        "            if lock:\n                path = os.path.join(os.getcwd(), RUN_LOCK)",
        "            if False:\n                path = os.path.join(os.getcwd(), RUN_LOCK)",
        tuple(RELIABILITY_FIRST),
    ),
    Mutation(
        "name-check",
        "a name that becomes a path may hold '/' (and so '..' parts)",
        "torchrl_dadp/files.py",
        '_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")',
        '_NAME = re.compile(r"[A-Za-z0-9.][A-Za-z0-9._/-]*")',
        tuple(RELIABILITY_FIRST),
    ),
    Mutation(
        "pickle-refusal",
        "a trainer state's files are loaded without the check for pickled entries",
        "torchrl_dadp/trainers/trainer.py",
        "            refuse_code_in_state(save_file)\n",
        "",
        tuple(RELIABILITY_FIRST),
    ),
    Mutation(
        "input-check",
        "the app lets eval.episodes=0, threads=0 and seed=1.5 through to training",
        "examples/dadp/utils.py",
        "    check_settings(lambda key: OmegaConf.select(cfg, key), {**APP_RULES, **RULES})\n",
        "",
        (RELIABILITY_TEST,),
    ),
    # nothing runs from a file a user is handed; checks that cannot be fooled (docs/reliability.md)
    Mutation(
        "trust-code",
        "a task read from a bundle or a run folder imports the module it names",
        "torchrl_dadp/envs/tasks.py",
        "if module is not None and source is not None and not trust_code:",
        "if False:",
        (SECURITY_TEST,),
    ),
    Mutation(
        "onednn-pin",
        "the mode refuses only wider oneDNN kernels (AVX-512, AMX), not another one",
        "torchrl_dadp/runtime.py",
        'if onednn is not None and onednn.rpartition(":")[2] != isa:',
        'if onednn is not None and any(x in onednn for x in ("avx512", "amx", "avx10")):',
        (DETERMINISM_TEST,),
    ),
    Mutation(
        "aten-pin",
        "the mode takes ATen's AVX-512 kernels for the pinned AVX2 ones",
        "torchrl_dadp/runtime.py",
        'if aten != _kernels.PINNED_KERNELS["ATEN_CPU_CAPABILITY"].upper():',
        'if aten not in ("AVX2", "AVX512"):',
        (DETERMINISM_TEST,),
    ),
    Mutation(
        "mkl-readback",
        "MKL's branch is not read back after it is set",
        "torchrl_dadp/runtime.py",
        'if mkl != _kernels.PINNED_KERNELS["MKL_CBWR"]:',
        "if False:",
        (DETERMINISM_TEST,),
    ),
    Mutation(
        "mkl-missing",
        "a torch whose MKL cannot be read back passes the mode silently",
        "torchrl_dadp/runtime.py",
        "    if mkl in (MKL_NOT_BUILT, MKL_NOT_FOUND):\n",
        "    if mkl in (MKL_NOT_BUILT, MKL_NOT_FOUND):\n        mkl = _kernels.PINNED_KERNELS['MKL_CBWR']\n    if False:\n",
        (DETERMINISM_TEST,),
    ),
    Mutation(
        "spec-seed",
        "PlannerSpec takes a float (or a bool) as its seed",
        "torchrl_dadp/modules/planner/spec.py",
        '"seed": "seed",',
        '"seed": "non_negative",',
        ("test/test_bad_input.py::test_planner_spec_refuses_counts_and_weights_where_it_enters",),
    ),
    Mutation(
        "gains-rule",
        "follow_gains may hold infinite or missing gains",
        "torchrl_dadp/_checks.py",
        "        and len(value) == 2\n        and all(map(is_finite_non_negative, value))\n",
        "        and len(value) > 0\n",
        ("test/test_bad_input.py::test_planner_spec_refuses_counts_and_weights_where_it_enters",),
    ),
    Mutation(
        "named-planner-name",
        "a named planner's name may be a path (it names files and logger folders)",
        "torchrl_dadp/checkpoints.py",
        '        check_file_name(name, "named planner")  # it names files and logger folders\n',
        "",
        ("test/test_reliability.py::test_a_named_planner_is_a_plain_name",),
    ),
    Mutation(
        "stage-name",
        "a stage's name may be a path",
        "torchrl_dadp/trainers/stages.py",
        'check_file_name(name, "stage name")',
        "name",
        (LINK_TEST,),
    ),
    Mutation(
        "linked-state",
        "a trainer state that is a link is read through (its settings record first)",
        "torchrl_dadp/trainers/trainer.py",
        "        refuse_linked_state(save_file)  # before anything reads through it\n",
        "",
        (LINK_TEST,),
    ),
    Mutation(
        "baselines-config",
        "the baselines app checks none of its numbers before training",
        "examples/baselines/utils.py",
        "    check_settings(lambda key: OmegaConf.select(cfg, key), rules)\n",
        "",
        (CONFIG_TEST,),
    ),
    Mutation(
        "dynamics-config",
        "the dynamics app checks none of its numbers before training",
        "examples/dynamics/utils.py",
        "    check_settings(lambda key: OmegaConf.select(cfg, key), {**APP_RULES, **RULES})\n",
        "",
        (CONFIG_TEST,),
    ),
    Mutation(
        "source-check",
        "a missing data.source is found only once the run has begun writing",
        "torchrl_dadp/data/generate.py",
        "    if isinstance(path, Path) and not path.exists():",
        "    if False:",
        ("test/test_reliability.py::test_dadp_app_bad_input_ends_in_one_line_and_writes_nothing",),
    ),
    Mutation(
        "minari-publish",
        "the Minari writer deletes the old dataset, then moves an unsynced one in",
        "torchrl_dadp/data/formats.py",
        "        publish_folder(staging / dataset_id, final)",
        "        if final.exists():\n            shutil.rmtree(final)\n"
        "        os.replace(staging / dataset_id, final)",
        (MINARI_TEST,),
    ),
    Mutation(
        "publish-sync",
        "a published folder is not flushed to disk first",
        "torchrl_dadp/files.py",
        "    sync_tree(staged)\n",
        "",
        (MINARI_TEST,),
    ),
    Mutation(
        "publish-exchange",
        "an existing folder is replaced by two renames (a moment with no dataset)",
        "torchrl_dadp/files.py",
        "    elif _exchange(staged, final):",
        "    elif False:",
        (MINARI_TEST,),
    ),
    Mutation(
        "audit-torch-load",
        "the loader audit takes any torch.load",
        "test/loader_audit.py",
        'return None if _is_constant(flag, True) else "torch.load without weights_only=True"',
        "return None",
        (SECURITY_TEST.split("::")[0] + "::test_the_loader_audit_fails_on_each_planted_pattern",),
    ),
]


def _copy_tree(dest: Path) -> None:
    ignore = shutil.ignore_patterns(
        ".git", "__pycache__", "*.egg-info", "outputs", "datasets", ".ruff_cache"
    )
    for entry in ("torchrl_dadp", "test", "examples", "benchmarks", "sota-check", "docs"):
        shutil.copytree(ROOT / entry, dest / entry, ignore=ignore)
    for entry in ("README.md", "setup.py", "pyproject.toml", "LICENSE"):
        shutil.copy2(ROOT / entry, dest / entry)
    if (ROOT / ".ci").exists():
        shutil.copytree(ROOT / ".ci", dest / ".ci")


STATE_FIXTURE = "the test changed process-wide state"


def _prepare(tree: Path, mutation: Mutation | None) -> dict:
    _copy_tree(tree)
    if mutation is not None:
        target = tree / mutation.path
        source = target.read_text()
        if source.count(mutation.old) != 1:
            raise SystemExit(
                f"mutation {mutation.name!r}: {mutation.path} holds its text "
                f"{source.count(mutation.old)} times (expected once); update the mutation"
            )
        target.write_text(source.replace(mutation.old, mutation.new))
    env = {
        **os.environ,
        "PYTHONPATH": str(tree),
        "MPLBACKEND": "Agg",
        "PYTHONDONTWRITEBYTECODE": "1",
    }
    where = subprocess.run(
        [sys.executable, "-c", "import torchrl_dadp; print(torchrl_dadp.__file__)"],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    if not Path(where).is_relative_to(tree):
        raise SystemExit(f"the copy imports torchrl_dadp from {where}, not from {tree}")
    return env


def _is_assertion(message: str) -> bool:
    """Whether a JUnit failure message is a failed assertion: pytest writes a rewritten
    ``assert ...``, an ``AssertionError: ...`` (``torch.testing``, an assert with a message) or
    ``Failed: ...`` (``pytest.raises`` that saw nothing, ``pytest.fail``); any other exception
    is written as ``SomeError: ...``."""
    first = message.strip()
    return first.startswith(("assert ", "AssertionError", "Failed:")) or first == "assert"


def assertion_failures(report: Path) -> tuple[list[str], list[str]]:
    """``(tests that failed an assertion, other failures and errors)`` of a JUnit XML report."""
    import xml.etree.ElementTree as ET

    caught, other = [], []
    for case in ET.parse(report).getroot().iter("testcase"):
        name = f"{case.get('classname', '')}::{case.get('name', '')}"
        for failure in case.findall("failure"):
            message = failure.get("message") or ""
            if _is_assertion(message) and STATE_FIXTURE not in message + (failure.text or ""):
                caught.append(name)
            else:
                other.append(f"{name} ({message.strip()[:60] or 'failure'})")
        for error in case.findall("error"):  # setup / teardown: not the test's assertion
            other.append(f"{name} (error: {(error.get('message') or 'setup')[:60]})")
    return caught, other


def run_suite(
    mutation: Mutation | None,
    timeout: int,
    maxfail: int,
    workers: int = 0,
    tests: list[str] | None = None,
) -> tuple[list, list, float]:
    """Run the suite on a copy of the tree (mutated, or not with ``None``): ``(tests that failed an
    assertion, other failures, seconds)``. ``tests``: only these (pytest node ids). A mutation
    whose first tests are node ids (``module.py::test``) runs them alone first: pytest would merge
    a node id with its module given later, and lose the order."""
    first = list(mutation.first) if mutation is not None else []
    if tests is None and any("::" in t for t in first):
        caught, other, seconds = run_suite(mutation, timeout, maxfail, workers, tests=first)
        if caught:
            return caught, other, seconds
        more = run_suite(mutation, timeout, maxfail, workers, tests=[])
        return more[0], other + more[1], seconds + more[2]
    label = mutation.name if mutation is not None else "unmutated"
    with tempfile.TemporaryDirectory(prefix=f"mutation-{label}-") as tmp:
        tree = Path(tmp)
        env = _prepare(tree, mutation)
        rest = sorted(str(p.relative_to(tree)) for p in (tree / "test").glob("test_*.py"))
        first = list(mutation.first) if mutation is not None else CORE_FIRST
        if tests:
            order = list(tests)
        else:  # the whole suite, the mutation's modules first (tests=[]: node ids already run)
            modules = [t for t in first if "::" not in t]
            order = modules + [p for p in rest if p not in modules]
        report = tree / "report.xml"
        start = time.perf_counter()
        try:
            out = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "pytest",
                    "-q",
                    "-p",
                    "no:cacheprovider",
                    # the suite's own addopts without random order: the core modules run first
                    "-o",
                    "addopts=--strict-markers -m 'not slow'",
                    "-p",
                    "no:random_order",
                    f"--maxfail={maxfail}",
                    *(["-n", str(workers)] if workers else []),
                    f"--junitxml={report}",
                    *order,
                    *(["torchrl_dadp", "--doctest-modules"] if not tests else []),
                ],
                cwd=tree,
                env=env,
                capture_output=True,
                text=True,
                timeout=timeout,
            )
        except subprocess.TimeoutExpired:
            return [], [f"the suite did not finish within {timeout} s"], time.perf_counter() - start
        seconds = time.perf_counter() - start
        if not report.exists():
            return [], [f"no test report (exit status {out.returncode})"], seconds
        caught, other = assertion_failures(report)
        if out.returncode not in (0, 1):  # 2: interrupted or collection errors, 3+: internal
            other.append(f"pytest exit status {out.returncode}")
        return caught, other, seconds


def _node_id(junit_name: str) -> str:
    """``test.test_models::test_x`` (JUnit's) as pytest's ``test/test_models.py::test_x``."""
    module, _, test = junit_name.partition("::")
    return f"{module.replace('.', '/')}.py::{test}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--only", nargs="*", help="mutation names to run (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutations and exit")
    parser.add_argument("--timeout", type=int, default=1500, help="seconds per suite run")
    parser.add_argument(
        "--no-baseline",
        action="store_true",
        help="skip the unmutated run (only right after one passed on the same tree)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=0,
        help="pytest-xdist workers (default 0: one process, in order)",
    )
    parser.add_argument(
        "--maxfail", type=int, default=3, help="failing tests after which a run stops (default 3)"
    )
    args = parser.parse_args(argv)
    if args.list:
        for m in MUTATIONS:
            print(f"{m.name:16s} {m.path}: {m.what}")
        return 0
    chosen = [m for m in MUTATIONS if not args.only or m.name in args.only]
    unknown = set(args.only or []) - {m.name for m in MUTATIONS}
    if unknown:
        parser.error(f"unknown mutation(s) {sorted(unknown)}; --list shows them")
    caught, other, seconds = (
        ([], [], 0.0)
        if args.no_baseline
        else run_suite(None, args.timeout, args.maxfail, args.workers)
    )
    if caught or other:
        print(f"the unmutated copy fails ({seconds:.0f} s): {(caught + other)[:5]}")
        print("fix the suite first: every mutation would count as caught")
        return 2
    if args.no_baseline:
        print("unmutated copy: not run (--no-baseline)", flush=True)
    else:
        print(f"unmutated copy: the suite passes ({seconds:.0f} s)", flush=True)
    survived = []
    for m in chosen:
        caught, other, seconds = run_suite(m, args.timeout, args.maxfail, args.workers)
        if caught:
            # the catching test passes on the unmutated tree: the mutation made it fail
            node = _node_id(caught[0])
            again, again_other, _ = run_suite(None, args.timeout, 1, 0, tests=[node])
            if again or again_other:
                detail = f"{node} fails on the unmutated tree too: not counted"
                caught = []
                survived.append(m.name)
            else:
                detail = f"by {caught[0]} (which passes on the unmutated tree)"
        else:
            detail = "no test failed an assertion" + (f" ({'; '.join(other[:3])})" if other else "")
            survived.append(m.name)
        print(
            f"{'caught  ' if caught else 'SURVIVED'} {m.name:18s} ({seconds:5.0f} s) {detail}",
            flush=True,
        )
    print(
        f"{len(chosen) - len(survived)} of {len(chosen)} planted bugs caught by a failing assertion"
        + (f"; survived: {survived}" if survived else "")
    )
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
