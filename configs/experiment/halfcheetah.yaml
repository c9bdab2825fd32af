# @package _global_
# Gymnasium HalfCheetah-v5 run by the sampling planner (MPPI) on a cost of two terms: the
# forward velocity (linear norm, weight -1: the env's forward reward) and the controls (the
# env's 0.1 |a|^2). The env's own reward scores the 1000-step episodes.
#   gps-train experiment=halfcheetah
# Short windows with a knot per step (zero-order hold) did best here (docs/own_env.md).
defaults:
  - override /env: gymnasium
  - override /algo: mpc
env:
  id: HalfCheetah-v5
  cost:
    terms:
      - {term: qvel, joint: rootx, norm: linear, weight: -1.0}
      - {term: ctrl, weight: 0.2}          # 0.5 x 0.2 |u|^2 = the env's control cost
algo:
  planner: sampling
  window: 12                # 0.6 s
  iterations_per_step: 2
  first_iterations: 3
  sampling:
    method: mppi
    samples: 32
    noise: 0.3
    knots: 12               # one per step
    interpolation: zero
returns:
  episodes: 10
  seed: 20261220
