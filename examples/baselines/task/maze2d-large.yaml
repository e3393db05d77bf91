# @package _global_
env: {kind: maze2d, name: large, multi_goal: false}
