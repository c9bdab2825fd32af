"""A plain Gymnasium env for any MuJoCo model file: ``gpslab/MJCF-v0``.

For a robot no Gymnasium package wraps: the model's actuators are the controls, the physics
state is the observation, and the task is a cost written as data (:mod:`gpslab.cost_terms`),
which is also the reward (reward = -cost)::

    import gymnasium, gpslab
    env = gymnasium.make("gpslab/MJCF-v0", xml="robot.xml", control_period=0.02,
                         max_episode_steps=500,
                         cost=[{"term": "site_pos", "site": "tip", "axes": "z", "target": 1.0},
                               {"term": "ctrl", "weight": 0.01}])

From the command line: ``gps-train env=mjcf env.xml=robot.xml algo=mpc ...`` (configs/env/mjcf.yaml).

* **Step**: ``frame_skip`` MuJoCo steps of the model's own ``timestep`` with the action held
  (``control_period`` seconds, which must be a whole number of timesteps, sets it). Actions are
  the actuator controls, in ``ctrlrange`` where the actuator is limited (MuJoCo clamps them).
* **Observation**: MuJoCo's physics state ``mjSTATE_PHYSICS`` (qpos, qvel, act, ...), float64:
  the state gpslab's adapter plans on, so ``predict`` needs no observation map.
* **Reward**: ``-cost.running(x_t, u_t, t)`` of the state before the step and the action (the
  cost's terminal terms are a planning device: no episode return includes them). Without a
  cost the reward is 0.
* **Reset**: the model's reference pose (``qpos0``; a ``keyframe`` by name or index when given)
  with uniform noise of ``reset_noise_scale`` on qpos and qvel, drawn from the reset seed.
  ``reset(options={"state": x})`` starts from a physics state x.
* **Episode**: no termination; ``max_episode_steps`` (Gymnasium's TimeLimit) ends it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv

__all__ = ["MjcfEnv"]

_PHYSICS = mujoco.mjtState.mjSTATE_PHYSICS.value


def _frame_skip(model: mujoco.MjModel, frame_skip: int | None, control_period: float | None) -> int:
    ts = float(model.opt.timestep)
    if control_period is not None:
        if not np.isfinite(control_period) or control_period <= 0:
            raise ValueError(f"control_period must be a positive number of seconds, got "
                             f"{control_period!r}")
        ratio = float(control_period) / ts
        k = int(round(ratio))
        if k < 1 or abs(ratio - k) > 1e-6 * max(1.0, ratio):
            raise ValueError(f"control_period {control_period} s is not a whole number of the "
                             f"model's timesteps ({ts} s)")
        if frame_skip is not None and int(frame_skip) != k:
            raise ValueError(f"frame_skip {frame_skip} and control_period {control_period} s "
                             f"disagree (timestep {ts} s)")
        return k
    k = 1 if frame_skip is None else frame_skip
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
    return int(k)


class MjcfEnv(MujocoEnv):
    """Gymnasium env of a MuJoCo model file (see the module docstring).

    Parameters
    ----------
    xml : str or path
        The MJCF (or MJB-free XML) model file; relative paths are from the working directory.
    frame_skip : int >= 1, optional
        MuJoCo steps per control step (default 1, or ``control_period / timestep``).
    control_period : float > 0, optional
        Seconds per control step, a whole number of the model's timesteps.
    cost : list of term mappings, {"terms": [...]}, or None
        The task (:class:`gpslab.cost_terms.TermCost`), checked against the model's names.
    reset_noise_scale : float >= 0
        Half-width of the uniform noise on qpos and qvel at reset.
    keyframe : str, int or None
        Start from this keyframe instead of ``qpos0``.
    render_mode, width, height, camera_name : Gymnasium's MuJoCo rendering options.

    Attributes
    ----------
    cost : the TermCost or None; state_dim : int (the observation size); horizon : None (the
    episode length is the TimeLimit's).
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"]}

    def __init__(self, xml: str | Path, *, frame_skip: int | None = None,
                 control_period: float | None = None, cost: Any = None,
                 reset_noise_scale: float = 0.0, keyframe: str | int | None = None,
                 render_mode: str | None = None, width: int = 480, height: int = 480,
                 camera_name: str | None = None):
        path = Path(xml).expanduser()
        if not path.is_file():
            raise ValueError(f"xml {str(xml)!r} is not a file")
        path = path.resolve()
        try:
            probe = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as exc:  # MuJoCo's own compile error, with its line number
            raise ValueError(f"xml {str(xml)!r} does not compile: {exc}") from None
        if probe.nu == 0:
            raise ValueError(f"xml {str(xml)!r} has no actuators: nothing to control")
        k = _frame_skip(probe, frame_skip, control_period)
        if not np.isfinite(reset_noise_scale) or reset_noise_scale < 0:
            raise ValueError(f"reset_noise_scale must be >= 0, got {reset_noise_scale!r}")
        self._reset_noise_scale = float(reset_noise_scale)
        n = int(mujoco.mj_stateSize(probe, _PHYSICS))
        # Gymnasium checks render_fps against the control period: set per model
        self.metadata = {**type(self).metadata,
                         "render_fps": int(np.round(1.0 / (k * probe.opt.timestep)))}
        obs_space = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
        super().__init__(str(path), k, observation_space=obs_space, render_mode=render_mode,
                         width=width, height=height, camera_name=camera_name)
        self.xml = str(path)
        self.state_dim = n
        self.horizon = None
        self._key = self._keyframe_id(keyframe)
        # the observation is the physics state: gpslab's adapter plans on it directly
        if n == self.model.nq + self.model.nv:
            self.observation_structure = {"qpos": int(self.model.nq), "qvel": int(self.model.nv)}
        self.cost = None
        if cost is not None:
            from gpslab.cost_terms import TermCost

            self.cost = TermCost.from_config(self.model, cost)
        self._t = 0

    def _keyframe_id(self, keyframe) -> int | None:
        if keyframe is None:
            return None
        m = self.model
        if isinstance(keyframe, str):
            kid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY.value, keyframe)
            if kid < 0:
                names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_KEY.value, i)
                         for i in range(m.nkey)]
                raise ValueError(f"keyframe {keyframe!r} is not in the model; its keyframes: "
                                 f"{names}")
            return int(kid)
        if isinstance(keyframe, bool) or not isinstance(keyframe, (int, np.integer)) \
                or not 0 <= keyframe < m.nkey:
            raise ValueError(f"keyframe must be a name or an index in [0, {m.nkey}), got "
                             f"{keyframe!r}")
        return int(keyframe)

    # -- Gymnasium API --------------------------------------------------------------------------
    def _get_obs(self) -> np.ndarray:
        out = np.empty(self.state_dim)
        mujoco.mj_getState(self.model, self.data, out, _PHYSICS)
        return out

    def step(self, action):
        a = np.asarray(action, dtype=float).reshape(self.model.nu)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains non-finite entries: {a.tolist()}")
        x = self._get_obs()
        reward = 0.0
        if self.cost is not None:
            low, high = self.model.actuator_ctrlrange[:, 0], self.model.actuator_ctrlrange[:, 1]
            u = np.where(self.model.actuator_ctrllimited.astype(bool), np.clip(a, low, high), a)
            reward = -float(self.cost.running(x[None], u[None], np.array([self._t]))[0])
        self.do_simulation(a, self.frame_skip)
        self._t += 1
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), reward, False, False, {"t": self._t}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed)
        state = (options or {}).get("state")
        if state is not None:
            x = np.asarray(state, dtype=float).reshape(-1)
            if x.shape != (self.state_dim,) or not np.all(np.isfinite(x)):
                raise ValueError(f"options['state'] must be {self.state_dim} finite numbers, "
                                 f"got shape {x.shape}")
            mujoco.mj_setState(self.model, self.data, x, _PHYSICS)
            mujoco.mj_forward(self.model, self.data)
            obs = self._get_obs()
        return obs, info

    def reset_model(self) -> np.ndarray:
        self._t = 0
        if self._key is not None:
            mujoco.mj_resetDataKeyframe(self.model, self.data, self._key)
            qpos, qvel = self.data.qpos.copy(), self.data.qvel.copy()
        else:
            qpos, qvel = self.init_qpos.copy(), self.init_qvel.copy()
        s = self._reset_noise_scale
        if s > 0:
            qpos = qpos + self.np_random.uniform(-s, s, size=qpos.shape)
            qvel = qvel + self.np_random.uniform(-s, s, size=qvel.shape)
            self._normalise_quaternions(qpos)
        self.set_state(qpos, qvel)
        return self._get_obs()

    def _normalise_quaternions(self, qpos: np.ndarray) -> None:
        m = self.model
        for j in range(m.njnt):
            adr = int(m.jnt_qposadr[j])
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE.value:
                q = qpos[adr + 3:adr + 7]
            elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL.value:
                q = qpos[adr:adr + 4]
            else:
                continue
            q /= np.linalg.norm(q)
