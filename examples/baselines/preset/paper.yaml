# @package _global_
# The paper's sizes: each task's D4RL dataset size and 100 episodes (task/<task>.yaml), as the DADP
# app's paper preset, so a sweep compares both apps on the same data and episodes.
