# @package _global_
# MPC-guided MDGPS on SUPERball from all 8 resting faces (docs/mdgps.md, "MPC-guided"): the
# six belt faces and the two passive ones, where the scripted gait cannot start. No hand-given
# start: each face's initial controller is the sampling planner's closed loop from it (the
# recipe mpc/superball.yaml, experiment=superball_mpc's planner); the rest is
# experiment=superball's MDGPS. The network alone, through predict, rolls for 60 s from
# every face (and noisy resets).
#   gps-train experiment=superball_allfaces seed=0
# Measured so far: the network does not roll (the sampling planner's controls are not a state
# function the network fits from these samples; docs/mdgps.md, "MPC-guided", what the failures
# say). Kept as the experiment the next attempt starts from.
defaults:
  - /mpc@algo.mpc: superball
  - override /env: superball
  - override /algo: mdgps
conditions:
  resets: [{face: 0}, {face: 1}, {face: 2}, {face: 3}, {face: 4}, {face: 5}, {face: 6}, {face: 7}]
algo:
  horizon: 50                # 5 s at 10 Hz
  init: mpc                  # the planner's closed loop from each face (zero gains: it has none)
  init_var: 0.005            # (m^2) exploration of the rest lengths (std 7 cm of a 0.4 m range)
  continue_conditions: true  # each face also from where its sample ended: 16 conditions
  on_policy: true            # after iteration 0 the samples come from the network
  s_step_targets: residual   # own action + the C-step's change
  iterations: 15
  samples_per_condition: 10
  kl_step: 0.2
  max_step_mult: 2.0
  hidden: [64, 64, 64]
  max_clusters: 20
  min_samples_per_cluster: 20
  max_samples: 4
  policy_iterations: 2000
rolling:
  seconds: 60.0
  noisy_resets: 10
  noise_scale: 0.02
  seed: 20261215
  curve_seconds: 20.0
  curve_faces: all           # the curve and the kept network see every training face
  video_seconds: 0.0
  baseline: false
progress_bar: true
