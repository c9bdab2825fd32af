# gpslab.algos.SAC: stable-baselines3 SAC, the off-policy direct-policy-search baseline.
# Defaults and types: gpslab.algos.sac_settings.SACSettings (registered as algo/sac_settings);
# this file overrides. Episodes start from the experiment's `conditions`, as GPS's and PPO's do.
#   gps-train experiment=pendulum_v1 algo=sac algo.total_timesteps=20000 seed=0
defaults:
  - sac_settings
  - _self_

horizon: 180                 # env steps (1.8 s at 100 Hz, as MDGPS); the env follows it
