# @package _global_
# Receding-horizon planning on any env (docs/own_env.md): MPC plans online at every control step
# of the env's own episodes; the returns of `returns.episodes` episodes (reset seeds seed, seed +
# 1, ...) are scored by the env's own reward.
#   gps-train experiment=plan env.id=InvertedDoublePendulum-v5
#   gps-train experiment=plan env=dm_control env.id=dm_control/cartpole-swingup-v0 algo.planner=sampling
#   gps-train experiment=plan env=mjcf env.xml=robot.xml algo.planner=sampling
defaults:
  - override /env: gymnasium
  - override /algo: mpc
env:
  id: InvertedPendulum-v5   # any Gymnasium id: env.id=HalfCheetah-v5, ...
returns:
  episodes: 10
  seed: 20261220
