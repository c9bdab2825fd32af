# @package _global_
# Gymnasium Hopper-v5 with the sampling planner (MPPI) on a cost that keeps the hopper inside
# the env's healthy region (torso angle |rooty| < 0.2, height > 0.7: the episode ends outside
# it) while it hops forward at a target speed. The env's own reward (1 per healthy step +
# forward velocity - 0.001 |a|^2) scores the episodes.
#   gps-train experiment=hopper
# It does not hop far yet: the planner keeps the torso up for about a second and then leaves
# the healthy region (docs/own_env.md, "Results on MuJoCo envs").
defaults:
  - override /env: gymnasium
  - override /algo: mpc
env:
  id: Hopper-v5
  cost:
    terms:
      - {term: qvel, joint: rootx, target: 2.0, weight: 1.0}     # m/s forward
      - {term: qpos, joint: rooty, weight: 1000.0, terminal_weight: 3000.0}  # torso upright
      - {term: qpos, joint: rootz, target: 1.3, weight: 50.0}    # torso height (m)
      - {term: qvel, joint: rooty, weight: 1.0}
      - {term: ctrl, weight: 0.002}
algo:
  planner: sampling
  window: 50                # 0.4 s
  iterations_per_step: 1
  first_iterations: 3
  sampling:
    method: mppi
    samples: 16
    noise: 0.1
    knots: 6
    interpolation: linear
returns:
  episodes: 10
  seed: 20261220
