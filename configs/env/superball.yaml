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
  # terrain (null: the flat plane); else a mapping of gpslab.envs.superball.terrain.Ground's
  # fields: bumps (m, peak height), bump_width (m), slope_deg (deg, + = rising along
  # slope_direction), slope_direction (rad, 0 = +x), flat_radius (m, flat start disc), size (m,
  # half-extent), resolution (m per cell), seed; e.g. 'env.kwargs.ground={bumps:0.05}'
  ground: null
  # domain randomisation (null: the nominal model); else ranges [low, high] of factors on the
  # nominal parameters, drawn anew at every reset (gpslab.envs.superball.randomization):
  # rod_mass, active_stiffness, passive_stiffness, pretension, motor_speed, friction,
  # sensor_noise; e.g. env=superball_randomized, or 'env.kwargs.randomize={friction:[0.6,1.5]}'
  randomize: null
