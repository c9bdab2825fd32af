# @package _global_
# Optuna over SAC's main hyperparameters on Pendulum-v1 (Hydra's Optuna sweeper, TPE, seeded):
#   gps-train -m experiment=pendulum_v1 algo=sac +tune=sac_pendulum_v1
# 20 trials (about the configurations MDGPS's settings were chosen from), each a training run
# with a tuning seed on held-out episodes no reported run is scored on; the best trial's
# settings go into the comparison, which reports fresh seeds (0-4) on its own episodes.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

objective: held_out_return_mean
seed: 1000                   # training seed of every trial (the reported runs use 0-4)
returns:
  seed: 31000000             # held-out resets of the trials (the reported runs: 20261215)
algo:
  total_timesteps: 20000     # rl-zoo's budget for Pendulum-v1
  eval_freq: 0
hydra:
  sweeper:
    direction: maximize
    study_name: sac_pendulum_v1
    n_trials: 20
    n_jobs: 1
    sampler:
      seed: 0
    params:
      algo.learning_rate: tag(log, interval(0.0001, 0.003))
      algo.batch_size: choice(64, 128, 256)
      algo.gamma: choice(0.95, 0.98, 0.99)
      algo.tau: tag(log, interval(0.002, 0.05))
      algo.train_freq: choice(1, 4)
