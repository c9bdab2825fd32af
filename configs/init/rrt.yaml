# iLQR starts from the open-loop plan of OMPL's kinodynamic RRT (thesis 3.5.3). Defaults and
# types: gpslab.algos.planners.RRTSettings (registered as init/rrt_settings with `kind: rrt`);
# this file overrides, e.g. `init=rrt init.goal_tolerance=0.05`. The defaults are 3.5.3's:
# max_iterations is the (deterministic) budget, and `horizon: null` lets the planner choose N.
defaults:
  - rrt_settings
  - _self_
