# @package _global_
# Optuna over PPO's main hyperparameters on Pendulum-v1 (Hydra's Optuna sweeper, TPE, seeded):
#   gps-train -m experiment=pendulum_v1 algo=ppo +tune=ppo_pendulum_v1
# 20 trials with a tuning seed, scored on held-out episodes no reported run is scored on.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

objective: held_out_return_mean
seed: 1000
returns:
  seed: 31000000
algo:
  total_timesteps: 100000
  eval_freq: 0
hydra:
  sweeper:
    direction: maximize
    study_name: ppo_pendulum_v1
    n_trials: 20
    n_jobs: 1
    sampler:
      seed: 0
    params:
      algo.learning_rate: tag(log, interval(0.0001, 0.003))
      algo.n_steps: choice(256, 512, 1024)
      algo.gamma: choice(0.9, 0.95, 0.98, 0.99)
      algo.gae_lambda: choice(0.9, 0.95, 0.98)
      algo.ent_coef: tag(log, interval(0.00001, 0.01))
