# @package _global_
# Experiment 1 (thesis 3.5.2): constant torque 2 initialisation, N = 240, |u| <= 10,
# intermediate state costs.   gps-train experiment=track_state
defaults:
  - override /env: pendulum_track_state
  - override /init: constant
init:
  value: 2.0
env:
  kwargs:
    cost: intermediate
    max_torque: 10.0
algo:
  horizon: 240
