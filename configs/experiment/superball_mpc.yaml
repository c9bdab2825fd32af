# @package _global_
# SUPERball rolled by receding-horizon planning with the sampling planner (no network, no
# scripted gait): the planner finds the contractions that tip the robot off a face, the two
# passive faces included, and keeps it rolling along the heading. The task's cost (centroid
# velocity along the heading, small rest-length changes) is the env's own.
#   gps-train experiment=superball_mpc
# About 0.9 s of planning per 0.1 s control step on 2 cores: a planner study, not a real-time
# controller (docs/superball.md).
defaults:
  - /mpc@algo: superball     # the sampling planner's recipe (also experiment=superball_allfaces')
  - override /env: superball
  - override /algo: mpc
algo:
  horizon: 300               # the env's episode (30 s at 10 Hz)
# from every closed face (the 6 belt faces and the 2 passive ones), 20 s each
rolling:
  seconds: 20.0
  noisy_resets: 0
  curve_seconds: 0.0
  video_seconds: 0.0
  baseline: false
output:
  plots: false
