# A dm_control suite task through shimmy (dm_control/<domain>-<task>-v0), its dict observation
# flattened, planned on through gpslab's MujocoAdapter (docs/own_env.md).
#   gps-train experiment=plan env=dm_control env.id=dm_control/cartpole-swingup-v0
kind: dm_control
id: ???
kwargs: {}
cost: null               # terms (see env/gymnasium.yaml); null: the task's own reward
nthread: 0
max_episode_steps: null  # dm_control's own time limit (1000 control steps for the suite)
