# @package _global_
env: {kind: maze2d, name: umaze, multi_goal: false}
