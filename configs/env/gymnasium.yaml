# Any Gymnasium env by its id, planned on through gpslab's adapters (docs/own_env.md): a MuJoCo
# env (HalfCheetah-v5, Hopper-v5, InvertedDoublePendulum-v5, ...) through MujocoAdapter, or one
# with a registered recipe (Pendulum-v1, InvertedPendulum-v5).
#   gps-train experiment=plan env.id=InvertedDoublePendulum-v5 env.cost=...
kind: gymnasium
id: ???                  # the Gymnasium id
kwargs: {}               # gymnasium.make keyword arguments
# the planning cost: a list of terms on the model's joints, sites, bodies, sensors and controls
# (gpslab.cost_terms: term, joint/site/body/sensor/actuator, norm, target, weight,
# terminal_weight); null: the recipe's smooth cost, else the task's own reward. The env's own
# reward scores the episodes either way.
cost: null
nthread: 0               # threads of the adapter's mujoco.rollout pool (0: the calling thread)
max_episode_steps: null  # null: the env's own TimeLimit
