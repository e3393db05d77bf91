# @package _global_
env: {kind: locomotion, name: Hopper-v5}
# data.run: the SAC run folder whose replay buffer is the data, from $SAC_RUN_Hopper when set
data: {level: medium-replay, run: '${oc.env:SAC_RUN_Hopper,null}', steps: 1_000_000}
eval: {episodes: 100}   # the paper's; the cpu preset: 20
