# @package _global_
env: {kind: locomotion, name: Hopper-v5}
data: {level: medium-expert}
