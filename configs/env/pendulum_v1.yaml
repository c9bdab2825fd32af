# Gymnasium's own classic-control Pendulum-v1 (gpslab did not write it; theta = 0 is upright,
# |u| <= 2, 200-step episodes, random resets): gpslab's algorithms drive it through its
# registered adapter (gpslab.adapters: the env's own step, its reward as the cost;
# docs/own_env.md). It takes no horizon: the episode is its own TimeLimit of 200 steps.
id: Pendulum-v1
kwargs: {}
