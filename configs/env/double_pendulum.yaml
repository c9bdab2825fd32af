# Gymnasium's InvertedDoublePendulum-v5 (MuJoCo; a cart with two hinged poles, 20 Hz control)
# with a planning cost written as terms on the model's joints: the poles upright, the cart near
# the centre, small velocities and force. The env's own reward (alive bonus less distance and
# velocity penalties; the episode ends when the tip drops below 1 m) scores.
defaults:
  - gymnasium
  - _self_
id: InvertedDoublePendulum-v5
cost:
  terms:
    - {term: qpos, joint: hinge, weight: 1.0}      # 0: upright
    - {term: qpos, joint: hinge2, weight: 1.0}
    - {term: qpos, joint: slider, weight: 0.05}
    - {term: qvel, joint: hinge, weight: 0.01}
    - {term: qvel, joint: hinge2, weight: 0.01}
    - {term: qvel, joint: slider, weight: 0.01}
    - {term: ctrl, weight: 0.01}
