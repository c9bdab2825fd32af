# @package _global_
# SUPERball rolling locomotion learned with MDGPS (thesis 4.4.2): a 3 x 64 network that rolls
# the robot "off-line", on its own observation, with no planner or controller.
#   gps-train experiment=superball seed=0
#   gps-train -m experiment=superball algo.horizon=30,50,80          # a horizon sweep
#   gps-train resume=outputs/superball/<time>                        # continue a killed run
# Conditions: the 6 belt faces from rest, each also continuing from where a sample of it ended
# in the previous iteration (algo.continue_conditions: 12 conditions, as Zhang et al. 2017).
# Initial controllers: the scripted gait's rollout from each condition as the mean, zero gains,
# exploration noise (algo.init=baseline; its transitions are counted). After iteration 0 the
# samples come from the network (on_policy), and the S-step adds the C-step's change to the
# network's own actions (s_step_targets=residual): a time-varying linear controller is a poor
# copy of a face-switching gait, and pulling the network towards that copy undid it (measured:
# docs/superball.md, "MDGPS").
defaults:
  - override /env: superball
  - override /algo: mdgps
conditions:
  resets: [{face: 0}, {face: 1}, {face: 2}, {face: 5}, {face: 6}, {face: 7}]   # the belt faces
algo:
  horizon: 50                # 5 s at 10 Hz
  init: baseline
  init_var: 0.005            # (m^2) exploration of the rest lengths (std 7 cm of a 0.4 m range)
  continue_conditions: true
  on_policy: true
  s_step_targets: residual
  iterations: 15
  samples_per_condition: 10
  kl_step: 0.2
  max_step_mult: 2.0
  hidden: [64, 64, 64]
  max_clusters: 20
  min_samples_per_cluster: 20
  max_samples: 4
  policy_iterations: 2000
# the network alone, through predict and the env's step, for 60 s from every belt face, both
# passive faces and 10 noisy resets (held out: their own seed); per iteration 20 s from each
# belt face (the learning curve); the mp4 of 20 s; the scripted gait measured alongside
rolling:
  seconds: 60.0
  noisy_resets: 10
  noise_scale: 0.02
  seed: 20261215
  curve_seconds: 20.0
  video_seconds: 20.0
  baseline: true             # also evaluate the scripted gait, the baseline to beat
progress_bar: true
