# Primary config of `gps-train`. Pick an experiment with `experiment=<name>` (files in
# experiment/); any value can be overridden on the command line, e.g. `algo.horizon=179`.
# Multirun (`-m`) sweeps run in parallel through the joblib launcher (one job per core) and
# write summary.csv; `hydra/launcher=submitit_slurm` (extra [cluster]) sends them to Slurm.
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
output:
  save_policy: true
  plots: true
  video: false       # mp4 of the closed-loop rollout (needs render_mode rgb_array support)
  video_steps: null  # default: the whole episode
analysis: null       # experiment-specific post-processing (e.g. energy_passive)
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
      _target_: gpslab.scripts.callbacks.SweepSummary
  job:
    chdir: false
