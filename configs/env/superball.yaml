# gpslab/SUPERball-MJCF-v0 (docs/superball.md): NASA's SUPERball six-bar tensegrity rolling on
# flat ground; 12 motor-driven cables (actions: target rest lengths), 0.1 s control period.
id: gpslab/SUPERball-MJCF-v0
kwargs:
  horizon: ${algo.horizon}   # the episode is the sample length
  obs: state                 # state (rod ends about the centroid, velocities, motors) | sensors
  action_mode: rest_length
  heading: 0.0               # roll along +x
  velocity_weight: 1.0       # cost: -velocity along the heading ...
  ctrl_cost_weight: 0.1      # ... + this x mean squared normalised rest-length change
  nthread: null              # mujoco.rollout threads (null: the cores, at most 8)
