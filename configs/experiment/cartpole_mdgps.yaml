# @package _global_
# MPC-guided MDGPS on dm_control cartpole/swingup (docs/mdgps.md, "MPC-guided"): a network
# distilled from the sampling planner of experiment=cartpole_swingup (the recipe
# mpc/cartpole_swingup.yaml), with no hand-given start: init=mpc (the planner's closed loops from
# each condition) and teacher=mpc (the planner relabels the states the network visits). The
# network alone, through predict, scores the 1000-step episodes.
#   gps-train experiment=cartpole_mdgps
defaults:
  - /mpc@algo.mpc: cartpole_swingup
  - override /env: dm_cartpole
  - override /algo: mdgps
conditions: 8              # env resets with seeds seed, ..., seed + 7 (the pole hanging)
algo:
  horizon: 400             # 4 s per sample: the swing-up and the start of the hold
  init: mpc
  teacher: mpc
  iterations: 8
  samples_per_condition: 1
  init_var: 0.05           # (control units^2) the network's exploration: std 0.22 of [-1, 1]
  hidden: [128, 128]
  policy_iterations: 2000
  batch_size: 256
returns:
  episodes: 10
  seed: 20261220             # the starts experiment=cartpole_swingup's MPC was scored on
output:
  plots: false
