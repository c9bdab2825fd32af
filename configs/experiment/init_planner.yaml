# @package _global_
# Thesis 3.5.3: iLQR from a sampling planner's plan, time-varying cost, |u| <= 5.
#   gps-train experiment=init_planner init=rrt seed=3
#   gps-train -m experiment=init_planner init=rrt,sst,zeros 'seed=range(20)'
defaults:
  - override /env: pendulum_track_state
  - override /init: rrt
env:
  kwargs:
    cost: time_varying
    max_torque: 5.0
algo:
  horizon: 137               # used by init=zeros/constant; planners choose their own N
