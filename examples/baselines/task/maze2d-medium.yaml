# @package _global_
env: {kind: maze2d, name: medium, multi_goal: false}
data: {steps: 2_000_000}
eval: {episodes: 100}   # the paper's; the cpu preset: 20
