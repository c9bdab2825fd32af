# @package _global_
# Thesis 4.4.1: MDGPS on the pendulum, a global network policy trained from local controllers
# initialised by RRT plans and iLQR (the thesis setting), time-varying cost, |u| <= 5.
#   gps-train experiment=pendulum_mdgps seed=0
defaults:
  - override /env: pendulum_track_state
  - override /algo: mdgps
env:
  kwargs:
    cost: time_varying
    max_torque: 5.0
# 9 training conditions (thesis 4.4.1 shows conditions 0..8): theta_0 evenly in pi/2 +- 0.4
conditions:
  - [1.170796, 0.0]
  - [1.270796, 0.0]
  - [1.370796, 0.0]
  - [1.470796, 0.0]
  - [1.570796, 0.0]
  - [1.670796, 0.0]
  - [1.770796, 0.0]
  - [1.870796, 0.0]
  - [1.970796, 0.0]
# success: the network alone, via predict, on held-out starts drawn from the same range (never
# the training conditions; their own seed), within 0.1 rad and 0.5 rad/s of upright at the end
evaluation:
  starts: 20
  low: [1.170796, 0.0]
  high: [1.970796, 0.0]
  seed: 20261215
  angle_tol: 0.1
  speed_tol: 0.5
algo:
  init: rrt
  # the C-step's epsilon (mean KL per step), not the default 0.2: a small step lets MDGPS
  # recover from the first C-step (docs/mdgps.md, "Why these settings")
  kl_step: 0.05
