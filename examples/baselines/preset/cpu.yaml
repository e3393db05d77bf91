# @package _global_
# 2-core sizes (the default): the DADP app's cpu preset's 200k-step files, 20 episodes.
data: {steps: 200_000}
eval: {episodes: 20}
