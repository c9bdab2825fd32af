# iLQR starts from the open-loop plan of kinodynamic SST (Stable Sparse-RRT, thesis 3.5.3),
# run by gpslab's numpy backend (OMPL's SST cannot be constructed from Python).
# Every option, with its default and meaning, is a field of
# gpslab.algos.planners.SSTSettings, registered as init/sst_settings together with
# `kind: sst`; this file only overrides, e.g. `init=sst init.max_iterations=5000`.
# The defaults are the choices of 3.5.3 and need no override here:
# - the plan is deterministic given the run's seed: max_iterations is the budget (SST spends
#   all of it improving the plan's duration), time_budget only a wall-clock safety cap;
# - horizon: null lets the planner choose N;
# - selection_radius / pruning_radius: null resolve to 2 * and 1/2 * goal_tolerance, so that
#   the witness balls are smaller than the goal region.
defaults:
  - sst_settings
  - _self_
