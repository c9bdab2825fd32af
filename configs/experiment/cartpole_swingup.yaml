# @package _global_
# dm_control cartpole/swingup (through shimmy) with the sampling planner, its cost written as
# terms on the model's joints (docs/own_env.md, "Results on MuJoCo envs"): the pole starts
# hanging; the task's reward (upright x centred x small control x small velocity, at most 1 per
# 10 ms step) scores the 1000-step episodes.
#   gps-train experiment=cartpole_swingup
defaults:
  - override /env: dm_control
  - override /algo: mpc
env:
  id: dm_control/cartpole-swingup-v0
  nthread: 2            # the rollout pool's threads: both cores of the reference machine
  cost:
    terms:
      - {term: qpos, joint: hinge_1, norm: cosine, weight: 1.0}   # 0: upright
      - {term: qpos, joint: slider, weight: 0.2}
      - {term: qvel, joint: hinge_1, weight: 0.005}
      - {term: qvel, joint: slider, weight: 0.02}
      - {term: ctrl, weight: 0.02}
algo:
  planner: sampling
  window: 90            # 0.9 s (100 was 11 ms per 10 ms step here; 90: 8.7 ms, the same returns)
  iterations_per_step: 1
  first_iterations: 3
  sampling:
    method: mppi        # the weighted average: a steadier hold than the best sample alone
    samples: 6
    noise: 0.3
    knots: 3
returns:
  episodes: 10
  seed: 20261220
