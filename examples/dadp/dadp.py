"""DADP end to end (paper §3, Algorithm 1): train the parts, then evaluate diffuser, dadp-f and dadp-i.

    python examples/dadp/dadp.py                                 # task=maze2d-umaze, preset=cpu
    python examples/dadp/dadp.py preset=paper task=maze2d-large  # the paper's settings (GPU)
    python examples/dadp/dadp.py preset=smoke                    # seconds, for tests

Stages, in the order they run, each writing ``checkpoints/<stage>.pt`` in the run folder and
skipped when that file exists: dataset (generated once into ``data.cache``), forward and inverse
VAEs (best by validation), return predictor (when ``return_model.enabled``), diffusion (+EMA,
:class:`~torchrl_dadp.objectives.DiffusionLoss` and :class:`~torchrl_dadp.objectives.DiffuserEMA`,
Diffuser's schedule; last, so that evaluating it along training has J and the VAEs), evaluation. Each training stage runs in TorchRL's ``Trainer``
(:func:`~torchrl_dadp.trainers.make_offline_trainer`) and checkpoints its
state every ``checkpoint_interval`` updates, so an interrupted stage resumes
where it stopped. The evaluation runs every variant on the same
seeded episodes through TorchRL's ``Evaluator`` and prints a table: variant,
normalized score mean ± s.e. (our env's references), the D4RL-constant score,
E_eval, and a second table with the simulator check of every plan
(:func:`~torchrl_dadp.envs.check_plans`: the true dynamics inconsistency of the
plans beside E under both VAEs; for mazes wall states and crossings, success rate
and time to the goal). It also saves ``results.md``, ``results.json`` (per variant:
score, s.e., return, D4RL-constant score, E_eval, seconds per env step, the plan
check; the VAEs' held-out MSE; the config), Fig. 3-style plots and ``plan_check.png``; ``eval.tag=x`` names them ``results_x.*`` (sweeps
over planner settings reuse the trained stages of one run folder).
"""

from __future__ import annotations

import sys
from pathlib import Path

APP_DIR = str(Path(__file__).resolve().parent)  # this app's utils.py
EXAMPLES = str(Path(__file__).resolve().parents[1])  # examples/apps.py: what the apps share
sys.path.append(EXAMPLES)
import apps  # noqa: E402

apps.read_deterministic_flag()  # before torch's libraries choose their CPU kernels
apps.register_launchers()  # submitit_local's time limit, before Hydra composes
sys.path.insert(0, APP_DIR)
import utils  # noqa: E402

utils.register_planner_schema()  # config.yaml's planner_schema, before Hydra composes

import json
import logging
import time

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from torchrl_dadp import runtime
from torchrl_dadp.checkpoints import (
    load_diffusion_checkpoint,
    load_dynamics_checkpoint,
    load_return_checkpoint,
    save_diffusion_checkpoint,
    save_dynamics_checkpoint,
    save_planner_spec,
    save_return_checkpoint,
)
from torchrl_dadp.data import normalized_score
from torchrl_dadp.envs import (
    MAZES,
    EvalTask,
    evaluate_planner,
    make_simulator,
    paired_difference,
    plan_inconsistency,
    plot_inconsistency,
    plot_maze_plans,
    plot_plan_check,
    with_policy_state,
)
from torchrl_dadp.files import write_text_atomic
from torchrl_dadp.modules import DynamicsEnergy
from torchrl_dadp.objectives import DiffusionLoss, DynamicsVAELoss, ReturnLoss
from torchrl_dadp.trainers import (
    dynamics_validation,
    restored_report,
    split_transitions,
    transition_buffer,
)

log = logging.getLogger("dadp")  # Hydra: the console and <run folder>/dadp.log


@hydra.main(config_path="", config_name="config", version_base="1.3")
def main(cfg):
    """Bad input (a missing dataset, a checkpoint of another env, a bad setting) ends the run with
    one line naming it and exit status 2; anything else is a bug and keeps its traceback. In a
    sweep (``-m``) the job's error goes to its log (``dadp.log``) and the sweep goes on."""
    # a launcher's worker process (submitit) runs main alone
    sys.path[:0] = [folder for folder in (APP_DIR, EXAMPLES) if folder not in sys.path]
    import apps

    apps.run_job(run, cfg, "dadp")


def run(cfg):
    """The stages in order; each is skipped when its checkpoint exists (and was made with these
    settings), then the evaluation of every variant."""
    import apps
    import utils

    cfg.eval.seed = runtime.eval_seed(cfg.eval.seed, cfg.seed)  # null: 1000 * seed
    utils.check_config(cfg)
    device = apps.start(cfg)
    rb, layout, normalization = load_data(cfg, device)
    utils.check_task_env(cfg, layout)  # the evaluation env is the dataset's, before any training
    # finished stages are skipped: refuse any built with other settings before training anything
    utils.check_finished_stages(cfg, layout, rb, normalization)
    ckpt = Path("checkpoints")  # the run's first file: after every check
    ckpt.mkdir(exist_ok=True)
    vaes, held_out = train_dynamics(cfg, rb, layout, normalization, device)
    J = train_return(cfg, rb, layout, normalization, device)
    # the settings load_planner(run folder, variant) rebuilds this evaluation's planners from,
    # written before the diffusion stage so that its snapshots plan while it trains
    suffix = f"_{cfg.eval.tag}" if cfg.eval.tag else ""
    save_planner_spec(
        ckpt / f"planner{suffix}.json",
        utils.make_planner_spec(cfg),
        training_horizon=cfg.data.horizon,
        variants=list(cfg.eval.variants),
        named=utils.named_planners(cfg),
    )
    # the diffusion model last: evaluating it along training needs J and the VAEs
    model, normalization = train_diffusion(cfg, rb, layout, normalization, device, J, vaes)
    rows, series, checks = evaluate_variants(cfg, model, normalization, layout, J, vaes)
    write_results(cfg, rows, series, checks, held_out, suffix)


def load_data(cfg, device):
    """The replay buffer of the dataset (generated once into ``data.cache``), its layout and
    the normalization fitted on it."""
    import utils

    path = utils.make_dataset_path(cfg)
    rb = utils.make_replay_buffer(cfg, path)
    data = rb.transitions
    log.info(
        f"run folder: {Path.cwd()}; dataset {path} ({data.shape[0]:,} transitions), device {device}"
    )
    if "maze2d_frame" in rb.metadata and rb.metadata["maze2d_frame"].startswith("d4rl"):
        log.info(f"dataset: {rb.metadata['maze2d_frame']}")
    return rb, utils.make_layout(data), utils.make_normalization(cfg, data)


def train_dynamics(cfg, rb, layout, normalization, device):
    """Both dynamics VAEs on the first transitions, best by validation on the held-out rest
    (App. C.3): ``({kind: VAE}, {kind: held-out report})``."""
    import utils

    vaes, held_out = {}, {}
    train_part, test_part = split_transitions(rb.transitions, cfg.dynamics.validation_fraction)
    transitions = transition_buffer(train_part)
    for kind in ("forward", "inverse"):
        stage = utils.make_stage(cfg, kind, rb.digest())
        if stage.announce() != "finished":
            vae = utils.make_vae(cfg, kind, layout).to(device)
            loss = DynamicsVAELoss(vae, kl_weight=cfg.dynamics.kl_weight)
            validation = dynamics_validation(
                vae, test_part, normalization, interval=cfg.dynamics.validation_interval
            )
            utils.train_stage(
                cfg,
                stage,
                loss,
                transitions,
                normalization,
                cfg.dynamics,
                windows=False,
                validation=validation,
            )
            report = restored_report(validation, test_part, normalization)  # App. C.3
            save_dynamics_checkpoint(
                stage.checkpoint, vae, normalization=normalization, extra={"held_out": report}
            )
            stage.finish()
        vaes[kind], _, saved = load_dynamics_checkpoint(stage.checkpoint, kind=kind)
        vaes[kind] = vaes[kind].to(device).eval()
        held_out[kind] = saved["extra"].get("held_out")
    return vaes, held_out


def train_return(cfg, rb, layout, normalization, device):
    """The return predictor J on noised windows (``None`` when ``return_model.enabled`` is off)."""
    import utils

    if not cfg.return_model.enabled:
        return None
    stage = utils.make_stage(cfg, "return", rb.digest())
    if stage.announce() != "finished":
        J = utils.make_return_predictor(cfg, layout).to(device)
        loc, scale = ReturnLoss.fit_target(rb.transitions["return_to_go"])
        process = utils.make_diffusion(cfg, layout).process  # the schedule J is trained on
        loss = ReturnLoss(J, process, layout, target_loc=loc, target_scale=scale)
        utils.train_stage(cfg, stage, loss, rb, normalization, cfg.return_model)
        save_return_checkpoint(stage.checkpoint, J, target_loc=loc, target_scale=scale)
        stage.finish()
    J, _, _, _ = load_return_checkpoint(stage.checkpoint)
    return J.to(device).eval()


def train_diffusion(cfg, rb, layout, normalization, device, J, vaes):
    """The diffusion model with its EMA, evaluated along training when ``eval.every`` is set:
    ``(EMA model in eval mode, the normalization saved with it)``."""
    import utils

    stage = utils.make_stage(cfg, "diffusion", rb.digest())
    if stage.announce() != "finished":
        model = utils.make_diffusion(cfg, layout).to(device)
        loss = DiffusionLoss(
            model,
            action_weight=cfg.diffusion.action_weight,
            condition_on_goal=cfg.diffusion.condition_on_goal,
            first_transition_weight=cfg.diffusion.get("first_transition_weight", 1.0),
            last_transition_weight=cfg.diffusion.get("last_transition_weight", 1.0),
        )
        ema = utils.make_ema(cfg, loss)
        evaluation = utils.make_training_evaluation(
            cfg, loss, normalization, return_predictor=J, vaes=vaes
        )
        snapshots = utils.make_snapshots(cfg, loss, normalization)
        utils.train_stage(
            cfg,
            stage,
            loss,
            rb,
            normalization,
            cfg.diffusion,
            ema=ema,
            evaluation=evaluation + snapshots,
        )
        save_diffusion_checkpoint(
            stage.checkpoint, model, ema_state=loss.ema_state_dict(), normalization=normalization
        )
        utils.save_curve(evaluation)
        stage.finish()
    model, normalization, _ = load_diffusion_checkpoint(stage.checkpoint)
    return model.to(device).eval(), normalization.to(device)


def evaluate_variants(cfg, model, normalization, layout, J, vaes):
    """Every variant of ``eval.variants`` on the same seeded episodes with the same sampling noise,
    and the simulator check of its plans: ``(rows, E_eval series, plan checks)``."""
    import utils

    logger = utils.make_logger(cfg, "eval")
    task = EvalTask.from_config(cfg)
    # the sequential evaluation reuses one env; the batched one builds its own SerialEnv
    env = None if cfg.eval.batched else task.make_env(cfg.eval.seed)
    rows, series, checks = [], {}, {}
    simulator = make_simulator(cfg.env.kind, cfg.env.name)
    check = cfg.eval.check_plans if simulator is not None else 0
    if simulator is None and cfg.eval.check_plans != 0:
        log.info(f"evaluation: env.kind={cfg.env.kind} has no simulator: plans are not replayed")
    energies = {k: DynamicsEnergy(v, layout) for k, v in vaes.items()}
    probe = task.make_env(None)
    action_spec = probe.action_spec  # the planner clamps its actions to the env's bounds
    probe.close()
    for variant in cfg.eval.variants:
        planner = utils.make_planner(
            cfg,
            variant,
            model,
            normalization,
            return_predictor=J,
            vaes=vaes,
            action_spec=action_spec,
        )
        start = time.perf_counter()
        summary, first, _ = evaluate_planner(
            planner,
            task,
            episodes=cfg.eval.episodes,
            seed=cfg.eval.seed,
            env=env,  # None: batched
            check=check,  # every plan against the true dynamics and both VAEs
            simulator=simulator,
            energies=energies,
        )
        if "plan_check" in summary:  # eval.check_plans=0: no simulator check
            checks[variant] = summary["plan_check"]
        log.info(
            f"evaluation: {variant}: score {summary['score_mean']:.1f} ± {summary['score_se']:.1f} "
            f"({task.score_name or 'return'}) over {summary['episodes']} episodes, "
            f"{time.perf_counter() - start:.0f} s"
        )
        if first is None:  # sequential evaluation: one more episode for E_eval and the plot
            env.set_seed(cfg.eval.seed)
            torch.manual_seed(cfg.eval.seed)  # its plans too: a rerun reproduces E_eval
            first = with_policy_state(env, planner).rollout(task.max_steps, policy=planner)
        series[variant] = plan_inconsistency(first, layout).tolist()
        if cfg.env.kind == "maze2d":
            plot_maze_plans(
                first, MAZES[cfg.env.name], layout, f"plans_{variant}.png", title=variant
            )
        summary["d4rl_score"] = (
            normalized_score(task.d4rl_score_name, summary["return_mean"])
            if task.d4rl_score_name is not None
            else None
        )
        summary["e_eval"] = float(sum(series[variant]))
        summary["fallbacks"] = planner.fallbacks  # non-finite actions replaced by zeros
        rows.append((variant, summary))
        if logger is not None:
            logger.log_scalar(f"{variant}/score", summary["score_mean"], step=0)
            logger.log_scalar(f"{variant}/e_eval", sum(series[variant]), step=0)
            logger.log_scalar(f"{variant}/fallbacks", planner.fallbacks, step=0)
    if env is not None:
        env.close()
    if simulator is not None:
        simulator.close()
    return rows, series, checks


def write_results(cfg, rows, series, checks, held_out, suffix):
    """The tables (log, ``results.md``), ``results.json`` and the plots."""
    import utils

    name = EvalTask.from_config(cfg).score_name or "return"
    plot_inconsistency(series, "e_eval.png")
    if checks:
        plot_plan_check(checks, "plan_check.png", title=f"simulator check of every plan ({name})")
    base = dict(rows).get("diffuser")
    lines = [
        f"| variant | score ({name}) mean ± s.e. | paired Δ vs diffuser | D4RL-constant score "
        "| E_eval (one episode) | episodes |",
        "|---|---|---|---|---|---|",
    ]
    for variant, s in rows:
        delta = "–"
        if base is not None and variant != "diffuser" and len(s["scores"]) > 1:
            m, se = paired_difference(s["scores"], base["scores"])  # same episodes and noise
            s["paired_vs_diffuser"] = {"mean": m, "se": se}
            delta = f"{m:+.1f} ± {se:.1f}"
        lines.append(
            f"| {variant} | {s['score_mean']:.1f} ± {s['score_se']:.1f} | {delta} | "
            f"{'–' if s['d4rl_score'] is None else format(s['d4rl_score'], '.1f')} | "
            f"{s['e_eval']:.2f} | {s['episodes']} |"
        )
    if checks:
        lines += ["", utils.plan_check_table(checks)]
    table = "\n".join(lines)
    log.info(
        f"results ({cfg.eval.episodes} episodes per variant, eval.seed={cfg.eval.seed}):\n{table}"
    )
    write_text_atomic(f"results{suffix}.md", table + "\n")
    record = {
        "task": HydraConfig.get().runtime.choices.task,
        "preset": HydraConfig.get().runtime.choices.preset,
        "score_name": name,
        "variants": dict(rows),
        "dynamics_held_out": held_out,
        "config": OmegaConf.to_container(cfg, resolve=True),
        "machine": runtime.machine_record(),
    }
    write_text_atomic(f"results{suffix}.json", json.dumps(record, indent=1) + "\n")
    written = [f"results{suffix}.md", f"results{suffix}.json", "e_eval.png", "plan_check.png"]
    written += [f"plans_{v}.png" for v in series if cfg.env.kind == "maze2d"]
    written += ["curve.json", "curve.png"] if Path("curve.json").exists() else []
    written += [f"checkpoints/planner{suffix}.json (torchrl_dadp.load_planner)"]
    log.info(f"written in {Path.cwd()}: " + ", ".join(written) + ", dadp.log, logs/")


if __name__ == "__main__":
    main()
