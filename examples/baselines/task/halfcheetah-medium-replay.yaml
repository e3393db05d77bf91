# @package _global_
env: {kind: locomotion, name: HalfCheetah-v5}
# data.run: the SAC run folder whose replay buffer is the data, from $SAC_RUN_HalfCheetah when set
data: {level: medium-replay, run: '${oc.env:SAC_RUN_HalfCheetah,null}', steps: 1_000_000}
eval: {episodes: 100}   # the paper's; the cpu preset: 20
