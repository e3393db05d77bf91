# @package _global_
env: {kind: locomotion, name: HalfCheetah-v5}
data: {level: medium-expert}
