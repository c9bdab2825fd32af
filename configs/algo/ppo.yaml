# gpslab.algos.PPO: stable-baselines3 PPO, the direct-policy-search baseline (thesis 4.3).
# Defaults and types: gpslab.algos.ppo_settings.PPOSettings (registered as algo/ppo_settings);
# this file overrides. Episodes start from the experiment's `conditions`, as GPS's do.
#   gps-train experiment=pendulum_mdgps_modelfree algo=ppo seed=0
defaults:
  - ppo_settings
  - _self_

horizon: 180                 # env steps (1.8 s at 100 Hz, as MDGPS); the env follows it
