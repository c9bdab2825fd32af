# dm_control cartpole/swingup (through shimmy) with a planning cost written as terms on the
# model's joints (docs/own_env.md, "Results on MuJoCo envs"); the task's own reward scores.
defaults:
  - dm_control
  - _self_
id: dm_control/cartpole-swingup-v0
nthread: 2            # the rollout pool's threads: both cores of the reference machine
cost:
  terms:
    - {term: qpos, joint: hinge_1, norm: cosine, weight: 1.0}   # 0: upright
    - {term: qpos, joint: slider, weight: 0.2}
    - {term: qvel, joint: hinge_1, weight: 0.005}
    - {term: qvel, joint: slider, weight: 0.02}
    - {term: ctrl, weight: 0.02}
