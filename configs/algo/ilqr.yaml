# gpslab.algos.ILQR: iLQR (DDP with second_order: true), thesis chapter 3. Defaults and types:
# gpslab.algos.ilqr_settings.ILQRSettings (registered as algo/ilqr_settings); this file overrides.
defaults:
  - ilqr_settings
  - _self_

horizon: 137                 # T control steps (N of thesis experiment 2); the env follows it
