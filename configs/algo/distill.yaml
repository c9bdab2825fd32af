# gpslab.algos.Distill: DAgger from a privileged teacher (a network on the simulator's state)
# into a student network on the env's own observation (the robot's sensors).
# Defaults and types: gpslab.algos.distill_settings.DistillSettings (algo/distill_settings).
#   gps-train experiment=superball_robot seed=0
defaults:
  - distill_settings
  - _self_
