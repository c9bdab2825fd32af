# gpslab.algos.PPO: stable-baselines3 PPO, the direct-policy-search baseline (thesis 4.3).
# The defaults of every option come from gpslab.algos.ppo_settings.PPOSettings (registered as
# algo/ppo_settings; its docstring says what changed from rl-baselines3-zoo's tuned Pendulum-v1
# PPO and why); this file only overrides. The reset distribution is the experiment's
# `conditions` (each episode starts from one of them, as the GPS conditions); the learning
# curve uses the experiment's `evaluation` / `rolling` / `returns` node.
#   gps-train experiment=pendulum_mdgps_modelfree algo=ppo seed=0
defaults:
  - ppo_settings
  - _self_

horizon: 180                 # episode length (env steps); the env's horizon follows it
