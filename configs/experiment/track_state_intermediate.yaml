# @package _global_
# Experiment 3 (extension 2): intermediate costs, zero initialisation, |u| <= 5.
# `gps-train -m experiment=track_state_intermediate` sweeps N = 78 and N = 179 in parallel;
# a single run uses N = 78.
defaults:
  - override /env: pendulum_track_state
  - override /init: zeros
env:
  kwargs:
    cost: intermediate
    max_torque: 5.0
algo:
  horizon: 78
hydra:
  sweeper:
    params:
      algo.horizon: 78,179
