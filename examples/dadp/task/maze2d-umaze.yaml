# @package _global_
env: {kind: maze2d, name: umaze, multi_goal: false}
data: {horizon: 32, normalizer: limits, goal_segmentation: true}
planner: {action_mode: track, replan_every: null, num_candidates: 1}
