# @package _global_
# The MDGPS pendulum experiment with model-free initial controllers (zero gains, a constant
# mean and exploration noise; no planner, no simulator derivatives): every transition is a
# sampled rollout, for the sample-efficiency comparison with direct policy search.
#   gps-train experiment=pendulum_mdgps_modelfree seed=0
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
  init: modelfree
  # A small constant mean torque in the direction the pendulum falls from these starts (all
  # theta_0 > 0 fall towards theta < 0): with 0 the first C-steps settle, for the lower starts,
  # into a two-pump swing that runs out of time (~1 rad short at T); with -2.5 the upper starts
  # overshoot; with -5 every start spins over and stays stuck. -1.25 puts all 9 starts in the
  # one-swing basin. This is a choice about the task (the sign of the fall), said here.
  init_value: -1.25
  # 3 samples x 9 iterations = 43,740 transitions (the budget is 46k)
  samples_per_condition: 3
  iterations: 9
  # the step multiplier capped at 3 (default 10): with 10, the C-step moved the controllers
  # further than the network could follow and a good network was lost (S-step loss 0.1 -> 4 at
  # step_mult ~8); with 3 the tuning seeds kept 100 % to the end
  max_step_mult: 3.0
# Tuned on training seeds 10/11 with evaluation.seed=777 only (never the reported ones): with
# these settings 90 % held-out success first at 14.6k transitions on both, 100 % kept to the end
# (defaults: 10 % after 81k). Reported figures (seeds 0/1/2, the evaluation seed above):
# docs/mdgps.md.
