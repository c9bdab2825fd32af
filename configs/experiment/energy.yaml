# @package _global_
# Experiment 5 (thesis 3.5.4): track the upright state's energy manifold, then let the pendulum
# swing passively and check that it reaches upright within one period (analysis: energy_passive).
defaults:
  - override /env: pendulum_energy
  - override /init: zeros
env:
  kwargs:
    max_torque: 5.0
algo:
  horizon: 300
analysis: energy_passive
