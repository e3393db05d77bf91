# @package _global_
# CPU-sized training for any task (2 cores): short schedules, a few planner candidates,
# open-loop chunks for locomotion. preset_task/cpu_<task>.yaml refines a task measured on CPU.
data: {steps: 200_000}
# Diffuser's trainer (2 accumulated batches, EMA every 10 updates from update 2000) is sized for
# 10^6 updates; at a few thousand the EMA would still be a copy of update 1990, so the CPU preset
# updates on single batches with an EMA every update from the start.
diffusion: {steps: 3000, gradient_accumulate_every: 1, ema_update_every: 1, ema_start_step: 0}
return_model: {steps: 2000, gradient_accumulate_every: 1}
dynamics: {steps: 20_000}
planner: {num_candidates: 4, replan_every: 8}
eval: {episodes: 10}
