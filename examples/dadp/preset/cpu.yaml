# @package _global_
# CPU-sized training for any task (2 cores): short schedules, a few planner candidates,
# open-loop chunks for locomotion. preset_task/cpu_<task>.yaml refines a task measured on CPU.
data: {steps: 200_000}
diffusion: {steps: 3000}
return_model: {steps: 2000}
dynamics: {steps: 20_000}
planner: {num_candidates: 4, replan_every: 8}
eval: {episodes: 10}
