# iLQR starts from the open-loop plan of OMPL's kinodynamic RRT (thesis 3.5.3).
# Every option, with its default and meaning, is a field of
# gpslab.algos.planners.RRTSettings, registered as init/rrt_settings together with
# `kind: rrt`; this file only overrides, e.g. `init=rrt init.goal_tolerance=0.05`.
# The defaults are the choices of 3.5.3 and need no override here:
# - the plan is deterministic given the run's seed: max_iterations is the budget, time_budget
#   only a wall-clock safety cap;
# - horizon: null lets the planner choose N (the env and the algorithm then use the plan's
#   length); an integer pads/truncates the plan to it.
defaults:
  - rrt_settings
  - _self_
