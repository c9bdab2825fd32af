# iLQR starts from the open-loop plan of OMPL's kinodynamic SST (thesis 3.5.3).
# The plan is deterministic given the run's seed (max_iterations is the budget; time_budget
# is only a wall-clock safety cap). horizon: null lets the planner choose N (the env and the
# algorithm then use the plan's length); an integer pads/truncates the plan to it.
kind: sst
goal_tolerance: 0.1      # weighted-L1 radius of the goal region
max_iterations: 20000    # tree extensions
time_budget: 30.0        # s
goal_bias: 0.05
min_duration: 1          # steps a sampled control is held
max_duration: 20
horizon: null
selection_radius: null     # SST best-near radius; null: 2 * goal_tolerance
pruning_radius: null       # SST witness radius; null: goal_tolerance / 2
