"""``gpslab/SUPERball-MJCF-v0``: SUPERball rolling on flat ground, as a Gymnasium env and a
gpslab :class:`~gpslab.simulator.Simulator`.

Dynamics, observation, reward and episode end at a glance:

- **Action** (m,) in [-1, 1], m = 12 (24 with ``all_actuated``): target rest lengths of the
  actuated cables, mapped linearly onto ``rest_length_range`` (``action_mode="rest_length"``), or
  rest-length velocities mapped onto ``+-motor_speed`` (``action_mode="velocity"``). Each action is
  held for one control period (``control_period`` s, default 0.1 = ``frame_skip`` physics steps).
  The motors move at most ``motor_speed``: in ``rest_length`` mode the motor velocity for a period
  is ``clip((target - r) / control_period, -motor_speed, motor_speed)``.
- **Observation** ``obs="state"`` (default, 72 + m): the 12 rod-end positions relative to the
  centroid (m), their velocities (m/s), the motor positions = actuated rest lengths (m).
  ``obs="sensors"`` (12 + m): what the robot senses: the 6 bar angles to the vertical (rad,
  from end 2i to end 2i+1), the 6 axial accelerations of the rod IMUs (m/s^2, gravity included,
  sampled in the last physics step) and the motor positions (m).
- **Reward** ``-cost.running(x_t, u_t, t)`` with :class:`SuperballCost`: the centroid velocity
  along ``heading`` in the state before the step, minus a small actuation cost.
- **Episode**: never terminates; truncates after ``horizon`` steps, or at once (with
  ``info["sim_unstable"] = True``, the state rolled back to the last good one) if the physics blows
  up.
- **Reset** to the cached resting pose on closed face ``options["face"]`` (0-7; random if
  omitted), turned so that the belt gait rolls along ``heading``; ``options["state"]`` sets a
  full state instead. ``reset_noise_scale`` adds uniform noise to rod positions (m) and
  velocities (m/s, rad/s).

Simulator state ``x`` (``state_dim = 2 nv + na = 84`` for v1): per rod its centre position (m) and
orientation as a rotation vector (rad), i.e. ``qpos`` with each quaternion replaced by its rotation
vector (36); then MuJoCo's ``qvel`` (36: per rod linear velocity in the world frame and angular
velocity in the rod frame); then ``act`` (the motor positions, m). This is a minimal chart of
MuJoCo's full physics state (time aside): ``x + dx`` is meaningful for any small ``dx``, so finite
differences on :meth:`step_state` and :meth:`dynamics_jacobians` (MuJoCo's ``mjd_transitionFD``
chained over the control period, mapped into the chart) agree. :meth:`state_difference` is the
chart difference with rotation vectors re-wrapped to the representative nearest ``x0``;
:meth:`tangent_difference` gives MuJoCo's own tangent-space difference
(``mj_differentiatePos``, body-frame rotations). Controls ``u`` for the simulator methods are in
physical units: rest lengths (m) or rest-length velocities (m/s).
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from mujoco import rollout as mj_rollout

from gpslab.costs import Cost, RunningDerivatives
from gpslab.envs.superball.model import SuperballModel, SuperballParams, _yaw_qpos
from gpslab.envs.superball.rotations import (
    quat_to_rotvec,
    right_jacobian,
    rotvec_to_quat,
    wrap_rotvec_near,
)
from gpslab.validation import as_array, check_horizon, check_positive

__all__ = ["SuperballEnv", "SuperballCost", "OBS_MODES", "ACTION_MODES"]

OBS_MODES = ("state", "sensors")
ACTION_MODES = ("rest_length", "velocity")

# MuJoCo resets the data (to the default pose) after any of these; each is an integration failure
_RESET_WARNINGS = tuple(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC,
                                          mujoco.mjtWarning.mjWARN_BADQVEL,
                                          mujoco.mjtWarning.mjWARN_BADQPOS))


def _reset_count(d) -> int:
    return sum(int(d.warning[w].number) for w in _RESET_WARNINGS)
_ROLLOUT_BUDGET = 1 << 15  # physics steps per mujoco.rollout call (bounds its output buffer)


class SuperballCost(Cost):
    """Running cost of rolling along a heading (reward = -cost).

    ``l(x, u, t) = -w_v * h . v_c(x) + w_u * mean_j ((u_j - u_ref_j) / span_j)^2``

    where ``v_c`` is the horizontal centroid velocity (m/s, the mean of the six rods' linear
    velocities: equal masses), ``h`` the unit heading (2,), ``u_ref`` the nominal control (nominal
    rest lengths, or zero velocity) and ``span`` the control range per cable. No terminal cost.
    Derivatives are analytic (the cost is linear in x and quadratic in u).

    Parameters
    ----------
    state_dim, action_dim : int
    heading : (2,) unit vector
    u_ref, u_span : (m,) arrays in control units
    velocity_weight, ctrl_weight : float >= 0
    vel_index : (6, 3) int, indices of the rods' linear velocities in x
    """

    def __init__(self, state_dim: int, action_dim: int, heading, u_ref, u_span,
                 velocity_weight: float = 1.0, ctrl_weight: float = 0.1, vel_index=None):
        self.state_dim = int(state_dim)
        self.action_dim = int(action_dim)
        self.heading = np.asarray(heading, dtype=float)
        self.u_ref = np.asarray(u_ref, dtype=float)
        self.u_span = np.asarray(u_span, dtype=float)
        self.velocity_weight = float(velocity_weight)
        self.ctrl_weight = float(ctrl_weight)
        self.vel_index = np.asarray(vel_index)
        # l is linear in x: gradient w.r.t. x is this constant vector
        g = np.zeros(self.state_dim)
        for i in range(6):
            g[self.vel_index[i, :2]] -= self.velocity_weight * self.heading / 6.0
        self._gx = g
        self._wu = 2.0 * self.ctrl_weight / (self.action_dim * self.u_span**2)

    def centroid_velocity(self, x: np.ndarray) -> np.ndarray:
        """Centroid velocity (B, 3) in m/s from states (B, n)."""
        x = np.atleast_2d(x)
        return x[:, self.vel_index].mean(axis=1)

    def running(self, x: np.ndarray, u: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        """(B, n), (B, m), (B,) -> (B,)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        forward = x @ self._gx
        du = (u - self.u_ref) / self.u_span
        return forward + (self.ctrl_weight / self.action_dim) * np.sum(du * du, axis=1)

    def forward_reward(self, x: np.ndarray) -> np.ndarray:
        """Velocity term ``w_v h . v_c`` (B,) of the reward."""
        return -(np.atleast_2d(x) @ self._gx)

    def running_derivatives(self, x, u, t=None) -> RunningDerivatives:
        """Analytic derivatives (see :class:`gpslab.costs.RunningDerivatives`)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        B, n, m = x.shape[0], self.state_dim, self.action_dim
        l = self.running(x, u, t)
        l_x = np.broadcast_to(self._gx, (B, n)).copy()
        l_u = self._wu * (u - self.u_ref)
        l_uu = np.broadcast_to(np.diag(np.broadcast_to(self._wu, (m,))), (B, m, m)).copy()
        return RunningDerivatives(l, l_x, l_u, np.zeros((B, n, n)), l_uu, np.zeros((B, m, n)))


def _as_params(params) -> SuperballParams:
    if params is None:
        return SuperballParams()
    if isinstance(params, SuperballParams):
        return params
    if isinstance(params, Mapping):
        fields = set(SuperballParams.__dataclass_fields__)
        unknown = sorted(set(params) - fields)
        if unknown:
            raise ValueError(f"params has unknown field(s) {unknown}; known: {sorted(fields)}")
        kw = dict(params)
        if "rest_length_range" in kw:
            kw["rest_length_range"] = tuple(kw["rest_length_range"])
        return SuperballParams(**kw)
    raise TypeError(f"params must be a SuperballParams or a mapping, got {type(params).__name__}")


def _int_arg(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


class SuperballEnv(gym.Env):
    """SUPERball rolling locomotion (see the module docstring for the full specification).

    Parameters
    ----------
    params : SuperballParams or dict of its fields, optional
        Model parameters (rod geometry, cable stiffness/pretension, motors, timestep, ...).
    control_period : float, s
        Time per ``step`` (default 0.1); must be a multiple of ``params.timestep``.
    frame_skip : int, optional
        Physics steps per ``step``, instead of ``control_period`` (giving both is an error).
    action_mode : ``"rest_length"`` (default) or ``"velocity"``.
    obs : ``"state"`` (default) or ``"sensors"``.
    heading : float (rad, 0 = +x) or (2,) direction; the direction the reward asks to roll.
    horizon : int, steps per episode (default 300 = 30 s).
    velocity_weight, ctrl_cost_weight : float, the cost weights (see :class:`SuperballCost`).
    reset_noise_scale : float >= 0, uniform noise half-width on reset (m, m/s).
    render_mode : None or ``"rgb_array"``; ``width``, ``height`` in pixels.
    nthread : int, threads of the ``mujoco.rollout`` pool (default: CPU count, at most 8).
    xml_dir : path, optional; if given the MJCF (with the resting poses as keyframes) is
        written there on construction (see :meth:`export_xml`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, params=None, *, control_period: float | None = None,
                 frame_skip: int | None = None,
                 action_mode: str = "rest_length", obs: str = "state", heading=0.0,
                 horizon: int = 300, velocity_weight: float = 1.0, ctrl_cost_weight: float = 0.1,
                 reset_noise_scale: float = 0.0, render_mode: str | None = None,
                 width: int = 640, height: int = 480, nthread: int | None = None,
                 xml_dir: str | os.PathLike | None = None):
        self.params = _as_params(params)
        p = self.params
        if frame_skip is not None and control_period is not None:
            raise ValueError("give control_period or frame_skip, not both "
                             f"(got {control_period!r} and {frame_skip!r})")
        if frame_skip is not None:
            self.frame_skip = _int_arg("frame_skip", frame_skip, 1)
        else:
            cp = check_positive("control_period", 0.1 if control_period is None else control_period)
            fs = int(round(cp / p.timestep))
            if fs < 1 or abs(fs * p.timestep - cp) > 1e-9 * max(1.0, cp):
                raise ValueError(f"control_period must be a positive multiple of the timestep "
                                 f"{p.timestep}, got {control_period!r}")
            self.frame_skip = fs
        if obs not in OBS_MODES:
            raise ValueError(f"obs must be one of {OBS_MODES}, got {obs!r}")
        if obs == "sensors" and not p.imu:
            raise ValueError("obs='sensors' needs the rod IMUs (params.imu=True)")
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.obs_mode = obs
        self.action_mode = action_mode
        self.render_mode = render_mode
        self.horizon = check_horizon("horizon", horizon)
        self.reset_noise_scale = check_positive("reset_noise_scale", reset_noise_scale,
                                                allow_zero=True)
        h = np.asarray(heading, dtype=float)
        if h.ndim == 0:
            if not np.isfinite(h):
                raise ValueError(f"heading must be finite, got {heading!r}")
            h = np.array([np.cos(h), np.sin(h)])
        elif h.shape != (2,) or not np.all(np.isfinite(h)) or np.linalg.norm(h) < 1e-12:
            raise ValueError(f"heading must be an angle (rad) or a non-zero (2,) vector, "
                             f"got {heading!r}")
        self.heading = h / np.linalg.norm(h)
        self.width = _int_arg("width", width, 1)
        self.height = _int_arg("height", height, 1)
        self.nthread = (min(os.cpu_count() or 1, 8) if nthread is None
                        else _int_arg("nthread", nthread, 1))

        # model and data
        self.sb = SuperballModel(p)
        self.model = self.sb.model
        vis = self.model.vis.global_  # the offscreen buffer must hold the requested frame
        vis.offwidth, vis.offheight = max(vis.offwidth, self.width), max(vis.offheight, self.height)
        self.data = mujoco.MjData(self.model)
        m_act = self.sb.n_active
        self.n_active = m_act
        self.dt = self.frame_skip * p.timestep
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.dt)))
        self._nv, self._na, self._nu = self.model.nv, self.model.na, self.model.nu
        self.state_dim = 2 * self._nv + self._na
        self.action_dim = m_act
        self._nstate = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        if self._nstate != 1 + self.model.nq + self._nv + self._na:
            raise RuntimeError("unexpected mjSTATE_FULLPHYSICS layout")
        lo, hi = p.rest_length_range
        self.nominal_rest = self.sb.nominal_rest[self.sb.active_cables].copy()
        if action_mode == "rest_length":
            self.action_low = np.full(m_act, lo)
            self.action_high = np.full(m_act, hi)
            u_ref = self.nominal_rest
        else:
            self.action_low = np.full(m_act, -p.motor_speed)
            self.action_high = np.full(m_act, p.motor_speed)
            u_ref = np.zeros(m_act)
        # chart layout: per rod [pos(3), rotvec(3)] (36), qvel (36), act (na)
        self._vel_index = 36 + 6 * np.arange(6)[:, None] + np.arange(3)[None, :]
        self.cost = SuperballCost(self.state_dim, m_act, self.heading, u_ref,
                                  self.action_high - self.action_low,
                                  check_positive("velocity_weight", velocity_weight,
                                                 allow_zero=True),
                                  check_positive("ctrl_cost_weight", ctrl_cost_weight,
                                                 allow_zero=True),
                                  self._vel_index)

        # resting poses turned to the heading
        qs, acts = self.sb.rest_poses()
        yaw = float(np.arctan2(self.heading[1], self.heading[0]))
        self._rest_qpos = np.stack([_yaw_qpos(q, yaw) for q in qs])
        self._rest_act = acts

        # spaces
        self.action_space = spaces.Box(-1.0, 1.0, shape=(m_act,), dtype=np.float32)
        obs_dim = (72 if obs == "state" else 12) + m_act
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)

        self._imu = self.sb.sensor_slices.get("imu")
        self._roller = None
        self._roll_data: list[mujoco.MjData] = []
        self._jac_data = None
        self._renderer = None
        self._t = 0
        self._nbad = 0
        self._x = None
        if xml_dir is not None:
            self.export_xml(xml_dir)
        self._set_raw(self._rest_qpos[0], np.zeros(self._nv), self._rest_act[0])

    # ============================================================================ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset to a resting pose; returns ``(obs, info)``.

        ``options``: ``"face"`` (int 0-7, the closed face on the ground; random if omitted) or
        ``"state"`` ((n,) simulator state).
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"face", "state"})
        if unknown:
            raise ValueError(f"options has unknown key(s) {unknown}; known: ['face', 'state']")
        if options.get("state") is not None:
            self.set_state(options["state"])
        else:
            face = options.get("face")
            if face is None:
                face = int(self.np_random.integers(8))
            elif (isinstance(face, bool) or not isinstance(face, (int, np.integer))
                  or not 0 <= face < 8):
                raise ValueError(f"face must be an integer in [0, 8), got {face!r}")
            qpos = self._rest_qpos[int(face)].copy()
            qvel = np.zeros(self._nv)
            if self.reset_noise_scale > 0:
                s = self.reset_noise_scale
                q = qpos.reshape(6, 7)
                q[:, :3] += self.np_random.uniform(-s, s, size=(6, 3))
                qvel += self.np_random.uniform(-s, s, size=self._nv)
            self._set_raw(qpos, qvel, self._rest_act[int(face)])
        self._t = 0
        return self._observation(), self._info(False)

    def step(self, action):
        """Apply a normalised action (m,) in [-1, 1] for one control period."""
        a = np.asarray(action, dtype=float)
        if a.shape != (self.action_dim,):
            raise ValueError(f"action must have shape ({self.action_dim},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("action contains non-finite entries (NaN or inf)")
        u = self.action_to_control(np.clip(a, -1.0, 1.0))
        d = self.data
        x = self._x
        reward = -float(self.cost.running(x[None], u[None], np.array([self._t]))[0])
        qpos0, qvel0, act0 = d.qpos.copy(), d.qvel.copy(), d.act.copy()
        d.ctrl[: self.action_dim] = self._motor_velocity(u[None], d.act[None])[0]
        mujoco.mj_step(self.model, d, self.frame_skip)
        self._t += 1
        unstable = self._unstable()
        if unstable:  # roll back to the last good state: never return NaN
            self._set_raw(qpos0, qvel0, act0)
        else:
            self._x = self._chart_now()
            self._refresh()
        truncated = bool(unstable or self._t >= self.horizon)
        info = self._info(unstable)
        info["reward_forward"] = float(self.cost.forward_reward(x[None])[0])
        info["reward_ctrl"] = reward - info["reward_forward"]
        return self._observation(), reward, False, truncated, info

    def render(self):
        """RGB frame (height, width, 3) uint8 from the tracking camera (``"rgb_array"`` mode)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode='rgb_array'")
            return None
        return self.render_frame()

    def render_frame(self, camera: str = "track") -> np.ndarray:
        """Render the current state from ``camera``: (height, width, 3) uint8 (needs a GL
        context: ``MUJOCO_GL=egl`` headless)."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render()

    def close(self):
        """Release the renderer and the rollout thread pool."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._roller is not None:
            self._roller.close()
            self._roller = None

    # ================================================================================ helpers
    def action_to_control(self, action: np.ndarray) -> np.ndarray:
        """Normalised action (..., m) in [-1, 1] -> control in physical units (m or m/s)."""
        a = np.asarray(action, dtype=float)
        return self.action_low + 0.5 * (a + 1.0) * (self.action_high - self.action_low)

    def control_to_action(self, u: np.ndarray) -> np.ndarray:
        """Control in physical units (..., m) -> normalised action in [-1, 1] (clipped)."""
        u = np.asarray(u, dtype=float)
        a = 2.0 * (u - self.action_low) / (self.action_high - self.action_low) - 1.0
        return np.clip(a, -1.0, 1.0)

    def _motor_velocity(self, u: np.ndarray, act: np.ndarray) -> np.ndarray:
        """Motor velocities (B, m) in m/s held over a control period, from controls u (B, m)
        (clipped to the limits) and motor positions act (B, m)."""
        u = np.clip(u, self.action_low, self.action_high)
        if self.action_mode == "velocity":
            return u
        vmax = self.params.motor_speed
        return np.clip((u - act[:, : self.action_dim]) / self.dt, -vmax, vmax)

    def _set_raw(self, qpos, qvel, act) -> None:
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        d.act[:] = act
        mujoco.mj_forward(self.model, d)
        self._nbad = _reset_count(d)
        self._x = self._chart_now()
        self._refresh()

    def _unstable(self) -> bool:
        d = self.data
        nbad = _reset_count(d)
        if nbad != self._nbad:  # MuJoCo reset the data after bad accelerations/velocities/positions
            self._nbad = nbad
            return True
        vv = float(np.dot(d.qvel, d.qvel))
        pp = float(np.dot(d.qpos, d.qpos))
        # NaN, or rods flying apart / spinning absurdly fast: the integration has failed
        return not (vv < 1e6 and pp < 1e8)

    def _refresh(self) -> None:
        """Recompute kinematics for the current qpos (mj_step leaves ``xpos``/``xmat`` one
        physics step behind) and cache rod-end positions/velocities and rod axes."""
        d = self.data
        mujoco.mj_kinematics(self.model, d)
        R = d.xmat[self.sb.rod_body]  # (6, 9) row-major: columns are the body axes
        xax, yax, zax = R[:, 0::3], R[:, 1::3], R[:, 2::3]
        v = d.qvel.reshape(6, 6)
        # end velocity: v_c -+ half * R (w_body x e_z), w_body x e_z = (w_y, -w_x, 0)
        dv = (0.5 * self.params.rod_length) * (v[:, 4:5] * xax - v[:, 3:4] * yax)
        V = np.empty((6, 2, 3))
        V[:, 0] = v[:, :3] - dv
        V[:, 1] = v[:, :3] + dv
        self._P = d.site_xpos[self.sb.end_site]
        self._V = V.reshape(12, 3)
        self._zax = zax

    def _ends(self):
        """Rod-end positions (12, 3) m and velocities (12, 3) m/s, rod axes (6, 3)."""
        return self._P, self._V, self._zax

    def _observation(self) -> np.ndarray:
        d = self.data
        act = d.act[: self.action_dim]
        if self.obs_mode == "state":
            P, V = self._P, self._V
            return np.concatenate([(P - P.sum(axis=0) / 12.0).ravel(), V.ravel(), act])
        angles = np.arccos(np.clip(self._zax[:, 2], -1.0, 1.0))
        axial = d.sensordata[self._imu].reshape(6, 3)[:, 2]
        return np.concatenate([angles, axial, act])

    def ground_triangle(self, nodes: np.ndarray | None = None) -> int:
        """Index (0-19) of the icosahedron face nearest the ground (its highest node lowest);
        0-7 are the closed faces (see :class:`~gpslab.envs.superball.model.Topology`)."""
        if nodes is None:
            nodes = self._P
        return int(np.argmin(nodes[self.sb.topology.triangles, 2].max(axis=1)))

    def _info(self, unstable: bool) -> dict:
        d = self.data
        P, V = self._P, self._V
        tri = self.ground_triangle(P)
        return {
            "state": self._x.copy(),
            "centroid": P.sum(axis=0) / 12.0,
            "centroid_velocity": V.sum(axis=0) / 12.0,
            "ground_triangle": tri,
            "face": tri if tri < 8 else -1,
            "tensions": self.sb.cable_tensions(d),
            "motor_positions": d.act[: self.action_dim].copy(),
            "sim_unstable": bool(unstable),
            "time": self._t * self.dt,
        }

    @property
    def belt_faces(self) -> np.ndarray:
        """The 6 closed faces of the actuated belt (indices into the closed faces 0-7)."""
        return self.sb.topology.belt_faces.copy()

    def export_xml(self, path) -> str:
        """Write the MJCF (resting poses as keyframes ``face0``-``face7``) to ``path`` (a file or
        a directory, which gets ``superball.xml``); returns the file written."""
        qs, acts = self._rest_qpos, self._rest_act
        return self.sb.export_xml(path, keyframes={f"face{f}": (qs[f], acts[f])
                                                   for f in range(8)})

    # ========================================================================= simulator API
    def _chart_now(self) -> np.ndarray:
        """The simulator state (n,) of ``self.data`` (per-rod MuJoCo calls: faster than numpy
        on six quaternions)."""
        d = self.data
        x = np.empty(self.state_dim)
        qpos = d.qpos
        for i in range(6):
            x[6 * i:6 * i + 3] = qpos[7 * i:7 * i + 3]
            mujoco.mju_quat2Vel(x[6 * i + 3:6 * i + 6], qpos[7 * i + 3:7 * i + 7], 1.0)
        x[36:36 + self._nv] = d.qvel
        x[36 + self._nv:] = d.act
        return x

    def _chart(self, qpos, qvel, act) -> np.ndarray:
        B = qpos.shape[0]
        q = qpos.reshape(B, 6, 7)
        pr = np.concatenate([q[..., :3], quat_to_rotvec(q[..., 3:])], axis=-1).reshape(B, 36)
        return np.concatenate([pr, qvel, act], axis=1)

    def _split(self, x):
        B = x.shape[0]
        pr = x[:, :36].reshape(B, 6, 6)
        qpos = np.concatenate([pr[..., :3], rotvec_to_quat(pr[..., 3:])], axis=-1).reshape(B, 42)
        return qpos, x[:, 36:36 + self._nv], x[:, 36 + self._nv:]

    def mujoco_state(self, x: np.ndarray) -> np.ndarray:
        """Simulator states (B, n) -> MuJoCo ``mjSTATE_FULLPHYSICS`` vectors (B, 1+nq+nv+na),
        time 0."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        qpos, qvel, act = self._split(x)
        return np.concatenate([np.zeros((x.shape[0], 1)), qpos, qvel, act], axis=1)

    def state_from_mujoco(self, s: np.ndarray) -> np.ndarray:
        """MuJoCo ``mjSTATE_FULLPHYSICS`` vectors (B, nstate) -> simulator states (B, n)."""
        s = np.atleast_2d(s)
        nq = self.model.nq
        return self._chart(s[:, 1:1 + nq], s[:, 1 + nq:1 + nq + self._nv],
                           s[:, 1 + nq + self._nv:])

    def get_state(self) -> np.ndarray:
        """Copy of the full simulator state (n,) (see the module docstring for the layout)."""
        return self._x.copy()

    def set_state(self, state: np.ndarray) -> None:
        """Set the full simulator state from (n,)."""
        x = as_array("state", state, shape=(self.state_dim,))
        qpos, qvel, act = self._split(x[None])
        self._set_raw(qpos[0], qvel[0], act[0])

    def state_difference(self, x1: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """``x1 - x0`` in the state chart (..., n), rotation vectors of x1 re-wrapped to the
        representative nearest x0's (so a rod turning through pi does not jump)."""
        x1 = np.asarray(x1, dtype=float)
        x0 = np.asarray(x0, dtype=float)
        x0b = np.broadcast_to(x0, np.broadcast_shapes(x0.shape, x1.shape))
        out = (x1 - x0b).copy()
        lead = out.shape[:-1]
        r1 = x1[..., :36].reshape(x1.shape[:-1] + (6, 6))[..., 3:]
        r0 = x0b[..., :36].reshape(lead + (6, 6))[..., 3:]
        dr = wrap_rotvec_near(r1, r0) - r0
        o = out[..., :36].reshape(lead + (6, 6))
        o[..., 3:] = dr
        out[..., :36] = o.reshape(lead + (36,))
        return out

    def tangent_difference(self, x1: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """MuJoCo's tangent-space difference (B, 2nv+na): ``mj_differentiatePos`` of the
        positions (body-frame rotation vectors), then velocity and act differences."""
        x1 = np.atleast_2d(x1)
        x0 = np.broadcast_to(np.atleast_2d(x0), x1.shape)
        q1, _, _ = self._split(x1)
        q0, _, _ = self._split(x0)
        out = np.asarray(x1 - x0, dtype=float).copy()
        dq = np.zeros(self._nv)
        for b in range(x1.shape[0]):
            mujoco.mj_differentiatePos(self.model, dq, 1.0, q0[b], q1[b])
            out[b, :36] = dq
        return out

    def _pool(self):
        if self._roller is None:
            nt = self.nthread
            self._roller = mj_rollout.Rollout(nthread=0 if nt == 1 else nt)
            self._roll_data = [mujoco.MjData(self.model) for _ in range(nt)]
        return self._roller

    def _simulate(self, s0: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Roll MuJoCo states s0 (B, nstate) through motor velocities vel (B, T, m), each held
        for ``frame_skip`` steps; return the states at the control instants (B, T, nstate)."""
        roller = self._pool()
        B, T, _ = vel.shape
        fs = self.frame_skip
        out = np.empty((B, T, self._nstate))
        tseg = max(1, min(T, _ROLLOUT_BUDGET // fs))
        bseg = max(1, min(B, _ROLLOUT_BUDGET // (fs * tseg)))
        models = [self.model] * bseg
        h = float(self.model.opt.timestep)
        for b0 in range(0, B, bseg):
            b1 = min(B, b0 + bseg)
            init = np.array(s0[b0:b1])
            # The time slot carries a clock: MuJoCo silently resets a diverging state to the
            # default pose (and its time to 0) inside mujoco.rollout, which shows up as a break
            # in the clock. Such rows become NaN from the reset on (never a plausible-looking
            # teleported state).
            init[:, 0] = 1.0
            dead = np.zeros(b1 - b0, dtype=bool)
            for t0 in range(0, T, tseg):
                t1 = min(T, t0 + tseg)
                n = (t1 - t0) * fs
                ctrl = np.zeros((b1 - b0, n, self._nu))
                ctrl[:, :, : self.action_dim] = np.repeat(vel[b0:b1, t0:t1], fs, axis=1)
                buf = np.empty((b1 - b0, n, self._nstate))
                roller.rollout(models[: b1 - b0], self._roll_data, init, ctrl, skip_checks=True,
                               nstep=n, initial_warmstart=None, state=buf, sensordata=None)
                clock = init[:, :1] + h * np.arange(1, n + 1)[None]
                broke = np.abs(buf[:, :, 0] - clock) > 1e-6
                broke |= ~np.all(np.isfinite(buf), axis=2)
                broke = np.logical_or.accumulate(broke | dead[:, None], axis=1)
                buf[broke] = np.nan
                dead = broke[:, -1]
                out[b0:b1, t0:t1] = buf[:, fs - 1::fs]
                init = np.ascontiguousarray(buf[:, -1])
                init[dead] = s0[b0:b1][dead]  # keep the pool's inputs valid; outputs stay NaN
                init[dead, 0] = 1.0
        out[:, :, 0] = 0.0  # time is not part of the simulator state
        return out

    def step_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Batched transition over one control period: x (B, n), u (B, m) -> x' (B, n).

        ``u`` in physical units (clipped to ``action_low/high`` as the env clips); runs on
        ``mujoco.rollout`` (multi-threaded); the env's own state is untouched. A row whose
        integration fails (MuJoCo's bad position/velocity/acceleration reset) comes back NaN,
        so optimisers reject it instead of accepting a teleported state.
        """
        x = as_array("x", x, ndim=2, shape=(None, self.state_dim))
        u = as_array("u", u, ndim=2, shape=(x.shape[0], self.action_dim))
        return self.rollout(x, u[:, None, :])[:, 1]

    def rollout(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Open-loop rollouts: x0 (B, n), controls u (B, T, m) -> states (B, T+1, n).

        One ``mujoco.rollout`` call per memory-bounded chunk, on a thread pool kept for the
        env's lifetime. In ``rest_length`` mode the bounded-speed motor positions depend only on
        the controls, so the motor velocities for the whole horizon are computed up front.
        """
        x0 = as_array("x0", x0, ndim=2, shape=(None, self.state_dim))
        u = as_array("u", u, ndim=3, shape=(x0.shape[0], None, self.action_dim))
        B, T, m = u.shape
        act = x0[:, 36 + self._nv: 36 + self._nv + m].copy()
        vel = np.empty((B, T, m))
        lo, hi = self.params.rest_length_range
        for t in range(T):
            vel[:, t] = self._motor_velocity(u[:, t], act)
            act = np.clip(act + self.dt * vel[:, t], lo, hi)
        s = self._simulate(self.mujoco_state(x0), vel)
        out = np.empty((B, T + 1, self.state_dim))
        out[:, 0] = x0
        nq = self.model.nq
        flat = s.reshape(B * T, -1)
        out[:, 1:] = self._chart(flat[:, 1:1 + nq], flat[:, 1 + nq:1 + nq + self._nv],
                                 flat[:, 1 + nq + self._nv:]).reshape(B, T, -1)
        return out

    def _chart_jacobian(self, x: np.ndarray) -> np.ndarray:
        """(n, n) map from chart perturbations to MuJoCo tangent perturbations at x (n,)."""
        M = np.eye(self.state_dim)
        J = right_jacobian(x[:36].reshape(6, 6)[:, 3:])
        for i in range(6):
            M[6 * i + 3:6 * i + 6, 6 * i + 3:6 * i + 6] = J[i]
        return M

    def dynamics_jacobians(self, x: np.ndarray, u: np.ndarray, *, eps: float = 1e-6,
                           centered: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians of :meth:`step_state` at B points: A (B, n, n), B (B, n, m).

        MuJoCo's ``mjd_transitionFD`` at every physics step of the control period, chained
        (``A = A_K ... A_1``, ``B = sum_k A_K ... A_{k+1} B_k``), composed with the motor map
        (``rest_length`` mode: d vel / d u = 1 / control_period where the motor is not
        saturated) and mapped from MuJoCo's tangent space into the state chart. Costs about
        ``frame_skip * (2 nv + na + nu + 1)`` physics steps per point (one thread).
        """
        x = as_array("x", x, ndim=2, shape=(None, self.state_dim))
        u = as_array("u", u, ndim=2, shape=(x.shape[0], self.action_dim))
        n, m, nu = self.state_dim, self.action_dim, self._nu
        if self._jac_data is None:
            self._jac_data = mujoco.MjData(self.model)
        d = self._jac_data
        Ak = np.zeros((n, n))
        Bk = np.zeros((n, nu))
        A_out = np.empty((x.shape[0], n, n))
        B_out = np.empty((x.shape[0], n, m))
        vmax = self.params.motor_speed
        act_cols = 2 * self._nv + np.arange(m)
        for b in range(x.shape[0]):
            qpos, qvel, act = self._split(x[b:b + 1])
            mujoco.mj_resetData(self.model, d)
            d.qpos[:], d.qvel[:], d.act[:] = qpos[0], qvel[0], act[0]
            vel = self._motor_velocity(u[b:b + 1], act)[0]
            d.ctrl[:m] = vel
            A = np.eye(n)
            Bt = np.zeros((n, nu))
            for _ in range(self.frame_skip):
                mujoco.mjd_transitionFD(self.model, d, eps, centered, Ak, Bk, None, None)
                A = Ak @ A
                Bt = Ak @ Bt + Bk
                mujoco.mj_step(self.model, d)
            Bc = Bt[:, :m]
            uc = np.clip(u[b], self.action_low, self.action_high)
            inside = (u[b] >= self.action_low) & (u[b] <= self.action_high)
            if self.action_mode == "rest_length":
                raw = (uc - act[0, :m]) / self.dt
                g = ((np.abs(raw) < vmax) & inside) / self.dt
                Bu = Bc * g
                A[:, act_cols] -= Bc * ((np.abs(raw) < vmax) / self.dt)
            else:
                Bu = Bc * inside
            x_out = self._chart(d.qpos[None], d.qvel[None], d.act[None])[0]
            M_in = self._chart_jacobian(x[b])
            M_out = self._chart_jacobian(x_out)
            A_out[b] = np.linalg.solve(M_out, A @ M_in)
            B_out[b] = np.linalg.solve(M_out, Bu)
        return A_out, B_out
