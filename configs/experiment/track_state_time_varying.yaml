# @package _global_
# Experiment 4 (extension 3): intermediate weights ramped by (t/N)^2, zero initialisation, |u| <= 5.
defaults:
  - override /env: pendulum_track_state
  - override /init: zeros
env:
  kwargs:
    cost: time_varying
    max_torque: 5.0
algo:
  horizon: 137
