# @package _global_
# SUPERball rolling locomotion learned with MDGPS (thesis 4.4.2): a 3 x 64 network that rolls
# the robot "off-line", on its own observation, with no planner or controller.
#   gps-train experiment=superball seed=0
#   gps-train -m experiment=superball algo.horizon=30,50,80          # a horizon sweep
#   gps-train resume=outputs/superball/<time>                        # continue a killed run
# Why these settings, and what was measured on the way: docs/superball.md, "Why these settings".
defaults:
  - override /env: superball
  - override /algo: mdgps
conditions:
  resets: [{face: 0}, {face: 1}, {face: 2}, {face: 5}, {face: 6}, {face: 7}]   # the belt faces
algo:
  horizon: 50                # 5 s at 10 Hz
  init: baseline             # the scripted gait's rollout as the mean (counted), zero gains
  init_var: 0.005            # (m^2) exploration of the rest lengths (std 7 cm of a 0.4 m range)
  continue_conditions: true  # each face also from where its sample ended: 12 conditions
  on_policy: true            # after iteration 0 the samples come from the network
  s_step_targets: residual   # own action + the C-step's change: a linear copy of the gait is poor
  iterations: 15
  samples_per_condition: 10
  kl_step: 0.2
  max_step_mult: 2.0
  hidden: [64, 64, 64]
  max_clusters: 20
  min_samples_per_cluster: 20
  max_samples: 4
  policy_iterations: 2000    # (policy_holdout=0.1 stops S-steps early: 2.4x faster S-steps,
                             #  but a weaker network in the one run measured, docs/benchmarks.md)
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
