# A plain MuJoCo env of any model file (gpslab/MJCF-v0, gpslab.envs.mjcf): its actuators are the
# controls, its physics state the observation, the cost terms below the task (reward = -cost).
#   gps-train experiment=plan env=mjcf env.xml=path/to/robot.xml env.kwargs.control_period=0.02
kind: mjcf
id: gpslab/MJCF-v0
xml: ???                 # the model file (relative paths from the working directory)
kwargs:
  control_period: null   # seconds per control step, a whole number of the model's timesteps
  frame_skip: null       # or MuJoCo steps per control step (default 1)
  reset_noise_scale: 0.0 # uniform noise on qpos and qvel at reset
  keyframe: null         # start from this keyframe (name or index) instead of qpos0
cost:                    # the task: terms (see env/gymnasium.yaml); default: small controls
  terms:
    - {term: ctrl, weight: 0.001}
nthread: 0
max_episode_steps: 1000
