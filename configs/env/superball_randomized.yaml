# gpslab/SUPERball-MJCF-v0 with domain randomisation: superball.yaml's env, with a new model drawn
# at every reset (gpslab.envs.superball.randomization.ModelRandomization). Each range [low, high]
# holds multiplicative factors on the nominal parameters (docs/superball.md), drawn uniformly;
# [1.0, 1.0] (or leaving a key out) keeps the nominal value. These are the training ranges;
# evaluate beyond them with ModelRandomization(...).scaled(1.5) (each bound 1.5x further from 1).
id: gpslab/SUPERball-MJCF-v0
kwargs:
  horizon: ${algo.horizon}   # the episode is the sample length
  obs: state                 # state (rod ends about the centroid, velocities, motors) | sensors
  action_mode: rest_length
  heading: 0.0               # roll along +x
  velocity_weight: 1.0       # cost: -velocity along the heading ...
  ctrl_cost_weight: 0.1      # ... + this x mean squared normalised rest-length change
  nthread: null              # mujoco.rollout threads (null: the cores, at most 8)
  ground: null               # the flat plane (see superball.yaml for rough terrain)
  randomize:
    rod_mass: [0.9, 1.1]           # rod mass and inertia (3.5 kg nominal)
    active_stiffness: [0.8, 1.2]   # actuated cables' spring constant (3150 N/m), rest lengths kept
    passive_stiffness: [0.8, 1.2]  # passive cables' spring constant (1000 N/m), rest lengths kept
    pretension: [0.8, 1.2]         # every cable's stretch at the ideal geometry (sets rest lengths)
    motor_speed: [0.8, 1.2]        # the motors' top speed (0.25 m/s)
    friction: [0.6, 1.5]           # rod-floor and rod-rod sliding friction (1.0)
    sensor_noise: [0.5, 2.0]       # the sensors' noise levels (obs=robot)
