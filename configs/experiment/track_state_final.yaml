# @package _global_
# Experiment 2 (thesis 3.5.2.1, extension 1) - the default of `gps-train`: zero initialisation,
# final-state cost only, N = 137, |u| <= 5.
defaults:
  - override /env: pendulum_track_state
  - override /init: zeros
env:
  kwargs:
    cost: final_only
    max_torque: 5.0
algo:
  horizon: 137
