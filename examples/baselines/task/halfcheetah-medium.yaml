# @package _global_
env: {kind: locomotion, name: HalfCheetah-v5}
data: {level: medium, steps: 1_000_000}
eval: {episodes: 100}   # the paper's; the cpu preset: 20
