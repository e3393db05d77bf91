# @package _global_
env: {kind: maze2d, name: medium, multi_goal: false}
