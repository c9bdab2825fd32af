# @package _global_
# The MDGPS pendulum experiment with model-free initial controllers (zero gains, a constant
# mean and exploration noise; no planner, no simulator derivatives): every transition is a
# sampled rollout, for the sample-efficiency comparison with direct policy search.
#   gps-train experiment=pendulum_mdgps_modelfree seed=0
defaults:
  # algo.init=mpc instead of the model-free start: closed-loop MPC from each condition, no
  # init_value, no task knowledge (docs/mdgps.md, "MPC-guided")
  - /mpc@algo.mpc: pendulum_track_state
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
  init: modelfree
  init_value: -1.25          # (N m) a small mean torque the way these starts fall: one swing each
  samples_per_condition: 3   # 3 x 9 conditions x 9 iterations x 180 steps = 43,740 transitions,
  iterations: 9              # within the 46k budget
  max_step_mult: 3.0         # not 10: the C-step stays where the network can follow it
# How these values were chosen (on tuning seeds only): docs/mdgps.md, "Why these settings".
