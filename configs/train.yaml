# Primary config of `gps-train`. Pick an experiment with `experiment=<name>` (files in
# experiment/); any value can be overridden on the command line, e.g. `algo.horizon=179`.
# Multirun (`-m`) sweeps run in parallel through the joblib launcher (one job per core) and
# write summary.csv; `hydra/launcher=submitit_slurm` (extra [cluster]) sends them to Slurm,
# `hydra/launcher=ray` (extra [ray]) to a Ray cluster (a local instance without an address).
defaults:
  - env: pendulum_track_state
  - algo: ilqr
  - init: zeros
  - _self_
  - experiment: track_state_final
  - override hydra/launcher: joblib

name: ${hydra:runtime.choices.experiment}
seed: 0              # seeds env reset, planners and the algorithm: same seed, same run
progress_bar: false
verbose: 1
# torch/BLAS/OpenMP threads per job (gpslab/threads.py), so that parallel sweep jobs do not
# oversubscribe the cores. null: a single run keeps the libraries' defaults; a multirun takes the
# launcher's share of the cores (joblib: cores // n_jobs; Ray: remote.num_cpus, default 1;
# submitit: cpus_per_task, default 1), at least 1. An integer >= 1 forces that count.
threads: null
output:
  save_policy: true
  plots: true
  video: false       # mp4 of the closed-loop rollout (needs render_mode rgb_array support)
  video_steps: null  # default: the whole episode
analysis: null       # experiment-specific post-processing (e.g. energy_passive)
objective: null      # the summary.json number gps-train returns to a sweeper (null: final_cost);
                     # +tune=<file> (configs/tune/) sets it and runs Optuna over the settings
resume: null         # a run folder (iLQR, MDGPS, PPO): continue it from its last completed iteration
mode: train          # train | eval: evaluate without training (eval.policy, or the configured algo)
eval:
  policy: null       # a saved policy file to evaluate; null: the algorithm as configured
  episodes: 1        # closed-loop episodes, reset with seeds seed, seed + 1, ...

hydra:
  run:
    dir: outputs/${name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}
  callbacks:
    summary:
      _target_: gpslab.reports.sweep.SweepSummary
  job:
    chdir: false
