# @package _global_
# SUPERball as a robot: a network on what a real SUPERball senses (obs=robot: rod IMUs through
# an attitude filter, motor encoders; no positions or velocities), with the goal bearing in its
# frame, distilled by DAgger from the shipped state network on randomised models; then steered
# by Waypoints over a square course, along a line, on wider-ranged models and on rough ground.
#   gps-train experiment=superball_robot seed=0
#   gps-train experiment=superball_robot mode=eval eval.policy=superball_robot
# What it reaches and what it does not: docs/superball_robot.md.
defaults:
  - override /env: superball_randomized
  - override /algo: distill
env:
  kwargs:
    obs: robot
algo:
  expert: superball_mdgps   # the teacher: the shipped state network
  horizon: 300               # 30 s episodes
  iterations: 8
  episodes: 12
robot:
  seconds: 60.0
  course_side: 8.0
  course_seconds: 240.0
  radius: 1.0
  max_turn: 20.0             # deg: goals within this of the direction of travel (Waypoints)
  clockwise: false
  faces: [0, 1, 2, 3, 4, 5, 6, 7]
  models: 20
  model_scale: 1.5           # evaluated on ranges 1.5x the training ranges
  randomize: ${env.kwargs.randomize}
  grounds:                   # 40 m of terrain each way: 60 s downhill reaches ~31 m
    - {bumps: 0.05, size: 40.0}
    - {slope_deg: 5.0, size: 40.0}
    - {slope_deg: -5.0, size: 40.0}
  seed: 20261221
  video_seconds: 0.0
progress_bar: true
