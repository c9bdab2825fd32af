# @package _global_
# Gymnasium's own Pendulum-v1 (an env gpslab did not write) through its registered adapter:
# MDGPS and PPO on the same env, the same budget, the same measure (the mean return of 20
# held-out episodes, Pendulum-v1's own random resets with seeds 20261215, ...).
#   gps-train experiment=pendulum_v1 seed=0                                    # MDGPS
#   gps-train experiment=pendulum_v1 algo=ppo algo.total_timesteps=100000 seed=0   # PPO
# MDGPS does not learn the swing-up here (its local controllers stay in the basin of falling
# round); the comparison reports it as measured (docs/results.md). Why these algo settings:
# docs/mdgps.md, "Why these settings".
defaults:
  - /mpc@algo.mpc: pendulum_v1   # the MPC of algo.init=mpc / algo.teacher=mpc (docs/mdgps.md)
  - override /env: pendulum_v1
  - override /algo: mdgps
# 8 training conditions drawn from Pendulum-v1's reset distribution (numpy default_rng(12345):
# theta ~ U(-pi, pi), theta_dot ~ U(-1, 1)); theta = 0 is upright there
conditions:
  - [-1.713198, 0.345512]
  - [-1.151341, 0.883606]
  - [1.868402, -0.503509]
  - [1.107441, 0.897762]
  - [-0.684179, 0.334475]
  - [-1.050461, -0.808204]
  - [0.617692, -0.116321]
  - [-1.968307, 0.772960]
returns:
  episodes: 20
  seed: 20261215
algo:
  horizon: 200               # Pendulum-v1's episode (its own TimeLimit)
  init: modelfree
  iterations: 10
  samples_per_condition: 5
  kl_step: 0.05
  on_policy: true
  init_var: 1.0
