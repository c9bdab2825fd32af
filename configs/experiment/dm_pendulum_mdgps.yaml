# @package _global_
# MPC-guided MDGPS on dm_control pendulum/swingup (docs/mdgps.md, "MPC-guided"): a network
# distilled from receding-horizon iLQR (the recipe mpc/dm_pendulum.yaml, scripts/mpc_returns.py's
# MPC for this env) with no hand-given start: init=mpc and teacher=mpc (MPC relabels the states
# the network visits). The network alone scores the 1000-step episodes.
#   gps-train experiment=dm_pendulum_mdgps
defaults:
  - /mpc@algo.mpc: dm_pendulum
  - override /env: dm_control
  - override /algo: mdgps
env:
  id: dm_control/pendulum-swingup-v0   # its registered adapter: the smooth cost, the observation
conditions: 8              # env resets with seeds seed, ..., seed + 7 (random angles)
algo:
  horizon: 300             # 6 s per sample at 50 Hz: the swing-up and the start of the hold
  init: mpc
  teacher: mpc
  iterations: 6
  samples_per_condition: 1
  init_var: 0.05           # (N m^2) the network's exploration: std 0.22 of [-1, 1]
  hidden: [64, 64]
  policy_iterations: 2000
  batch_size: 256
returns:
  episodes: 10
  seed: 20261220
output:
  plots: false
