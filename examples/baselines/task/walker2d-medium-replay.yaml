# @package _global_
env: {kind: locomotion, name: Walker2d-v5}
data: {level: medium-replay}
