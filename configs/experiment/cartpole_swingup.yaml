# @package _global_
# dm_control cartpole/swingup (through shimmy) with the sampling planner, its cost written as
# terms on the model's joints (env/dm_cartpole.yaml; docs/own_env.md, "Results on MuJoCo
# envs"): the pole starts hanging; the task's reward (upright x centred x small control x small
# velocity, at most 1 per 10 ms step) scores the 1000-step episodes.
#   gps-train experiment=cartpole_swingup
# The planner's settings are the recipe mpc/cartpole_swingup.yaml (also MDGPS's teacher in
# experiment=cartpole_mdgps).
defaults:
  - /mpc@algo: cartpole_swingup
  - override /env: dm_cartpole
  - override /algo: mpc
returns:
  episodes: 10
  seed: 20261220
