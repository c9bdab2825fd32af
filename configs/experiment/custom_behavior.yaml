# @package _global_
# Experiment 6 (thesis 3.5.5): swing within |theta| <= pi/4 with |theta_dot| ~ 1, N = 167.
# Sweep: gps-train -m experiment=custom_behavior 'algo.horizon=range(180,191)'
defaults:
  - override /env: pendulum_custom_behavior
  - override /init: zeros
algo:
  horizon: 167
