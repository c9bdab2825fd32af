"""``gpslab/SUPERball-MJCF-v0``: SUPERball rolling on the ground (flat by default; bumps and a
slope with ``ground=``), as a Gymnasium env and a gpslab :class:`~gpslab.simulator.Simulator`.

Dynamics, observation, reward and episode end at a glance:

- **Action** (m,) in [-1, 1], m = 12 (24 with ``all_actuated``): target rest lengths of the
  actuated cables, mapped linearly onto ``rest_length_range`` (``action_mode="rest_length"``), or
  rest-length velocities mapped onto ``+-motor_speed`` (``action_mode="velocity"``). Each action is
  held for one control period (``control_period`` s, default 0.1 = ``frame_skip`` physics steps).
  The motors move at most ``motor_speed``: in ``rest_length`` mode the motor velocity for a period
  is ``clip((target - r) / control_period, -motor_speed, motor_speed)``.
- **Observation** ``obs="state"`` (default, 72 + m): the 12 rod-end positions relative to the
  centroid (m), their velocities (m/s), both in the heading frame (x along ``heading``, y to
  its left, z up: the same observation for every heading, so a policy learnt for one heading
  rolls along any), and the motor positions = actuated rest lengths (m).
  ``obs="sensors"`` (12 + m): what the robot senses: the 6 bar angles to the vertical (rad,
  from end 2i to end 2i+1), the 6 axial accelerations of the rod IMUs (m/s^2, gravity included,
  of the current state, as ``mj_forward`` computes them) and the motor positions (m).
  :meth:`observation` maps simulator states to these observations (batched), for learning.
  ``obs="robot"`` (36 + m, or 60 + m with ``sensor_tensions``): what a real SUPERball's own
  sensors give, with noise and bias, in the goal frame (x towards ``heading``, z up): each rod's
  axis and angular velocity from its IMU (accelerometer + magnetometer attitude, gyroscope), the
  motor encoders and optionally the cable tensions (:mod:`~gpslab.envs.superball.sensors`
  documents every signal, its units and noise). ``info["position_fix"]`` is the robot's noisy
  position estimate (ranging beacons, 0.1 m), for steering to places (:class:`Waypoints`).
  ``obs="full_state"`` (``state_dim``, float64): the simulator state ``x`` itself (below), i.e.
  :meth:`get_state`. Only this mode's observation is the state (``observation_is_state``);
  ``"state"`` has the same size (84) but is a different vector: rod ends, not rod poses.
  :meth:`state_from_observation` maps ``"full_state"`` observations to states and refuses the
  other modes; in every mode ``info["state"]`` (reset and step) carries the state.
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
physical units: rest lengths (m) or rest-length velocities (m/s); :meth:`action_to_control` and
:meth:`control_to_action` map between them and the normalised actions of :meth:`step`.

Modules: ``env`` (this one), ``cost`` (:class:`SuperballCost`), ``simulator`` (the state chart,
rollouts and Jacobians, mixed into :class:`SuperballEnv`), ``model`` / ``topology`` /
``rotations`` (the MuJoCo model, the six-bar's combinatorics, rotation helpers).
"""

from __future__ import annotations

import os

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from gpslab.envs.superball.cost import SuperballCost
from gpslab.envs.superball.learning import SuperballLearningMixin
from gpslab.envs.superball.model import SuperballModel
from gpslab.envs.superball.params import as_params
from gpslab.envs.superball.randomization import ModelRandomization, apply_model_factors
from gpslab.envs.superball.rotations import _yaw_qpos, heading_frame, unit_heading
from gpslab.envs.superball.sensors import SensorNoise, SensorSuite, robot_features, robot_obs_dim
from gpslab.envs.superball.simulator import SuperballSimulatorMixin
from gpslab.envs.superball.terrain import Ground
from gpslab.threads import rollout_threads
from gpslab.validation import check_horizon, check_positive

__all__ = ["SuperballEnv", "SuperballCost", "OBS_MODES", "ACTION_MODES"]

OBS_MODES = ("state", "sensors", "full_state", "robot")
ACTION_MODES = ("rest_length", "velocity")

# MuJoCo resets the data (to the default pose) after any of these; each is an integration failure
_RESET_WARNINGS = tuple(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC,
                                          mujoco.mjtWarning.mjWARN_BADQVEL,
                                          mujoco.mjtWarning.mjWARN_BADQPOS))


def _reset_count(d) -> int:
    return sum(int(d.warning[w].number) for w in _RESET_WARNINGS)


def _int_arg(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


class SuperballEnv(SuperballSimulatorMixin, SuperballLearningMixin, gym.Env):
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
    obs : ``"state"`` (default), ``"sensors"``, ``"full_state"`` (the simulator state) or
        ``"robot"`` (the robot's own sensors); see the module docstring.
    heading : float (rad, 0 = +x) or (2,) direction; the direction the reward asks to roll
        (the goal; :meth:`set_heading` changes it at any step).
    sensor_noise : SensorNoise or dict of its fields, optional; the noise of ``obs="robot"``.
    sensor_tensions : bool, ``obs="robot"`` also observes the 24 cable tensions.
    horizon : int, steps per episode (default 300 = 30 s).
    velocity_weight, ctrl_cost_weight : float, the cost weights (see :class:`SuperballCost`).
    reset_noise_scale : float >= 0, uniform noise half-width on reset (m, m/s).
    render_mode : None or ``"rgb_array"``; ``width``, ``height`` in pixels.
    nthread : int, threads of the ``mujoco.rollout`` pool (default: the CPU count, at most 8
        and at most ``OMP_NUM_THREADS`` when that is set, as gps-train's ``threads`` does for
        each job of a parallel sweep).
    xml_dir : path, optional; if given the MJCF (with the resting poses as keyframes) is
        written there on construction (see :meth:`export_xml`).
    ground : Ground or dict of its fields, optional
        The terrain (:class:`~gpslab.envs.superball.terrain.Ground`: ``bumps`` m, ``bump_width``
        m, ``slope_deg``, ``slope_direction`` rad, ``flat_radius`` m, ``size`` m, ``resolution``
        m, ``seed``); ``None`` (default) is the flat plane. The robot starts on a flat disc at
        z = 0; the rough ground (a height field) blends in outside it.
    randomize : ModelRandomization or dict of its fields, optional
        Domain randomisation (:mod:`~gpslab.envs.superball.randomization`): ranges of factors
        on rod mass, cable stiffness and pretension, motor speed, friction, sensor noise;
        every ``reset`` draws a model from ``np_random`` and applies it in place (the draw
        is ``info["model_factors"]`` and ``model_factors``). ``None`` (default): the
        nominal model, and ``np_random`` is not used for it.

    Attributes
    ----------
    state_dim, action_dim : int
        n = 2 nv + na (84 for v1) and m (12, or 24 with ``all_actuated``).
    observation_is_state : bool
        True only for ``obs="full_state"``, whose observation is the simulator state.
    jacobian_transitions : int
        Cost of ONE point of :meth:`dynamics_jacobians` (default arguments: forward
        differences) in control-period transitions' worth of physics steps:
        ``1 + (2 nv + na) + nu + 1`` (116 for v1: nv = 36, na = 12, nu = 30: 24 cable actuators and
        6 spin dampers, see ``SuperballParams.spin_damping``). At each of the
        ``frame_skip`` physics steps of the period, ``mjd_transitionFD`` steps once at the
        nominal point, once per state perturbation (``2 nv + na``) and once per control
        (``nu``; at a control limit it steps backwards instead of forwards, still once), and
        the method then advances with one ``mj_step``. Checked against MuJoCo's source
        (``mjd_stepFD`` in ``engine_derivative_fd.c``) and by counting: its control callback
        (``mujoco.set_mjcb_control``) fires ``frame_skip * jacobian_transitions`` times per
        point, as does the step timer of the Jacobian's ``MjData``
        (``tests/test_superball.py``). ``centered=True`` costs about twice as many.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, params=None, *, control_period: float | None = None,
                 frame_skip: int | None = None,
                 action_mode: str = "rest_length", obs: str = "state", heading=0.0,
                 horizon: int = 300, velocity_weight: float = 1.0, ctrl_cost_weight: float = 0.1,
                 reset_noise_scale: float = 0.0, render_mode: str | None = None,
                 width: int = 640, height: int = 480, nthread: int | None = None,
                 xml_dir: str | os.PathLike | None = None, sensor_noise=None,
                 sensor_tensions: bool = False, ground=None, randomize=None):
        self.params = as_params(params)
        self.ground = Ground.from_value(ground)
        self.randomization = ModelRandomization.from_value(randomize)
        self.model_factors: dict[str, float] | None = None  # set by apply_model_factors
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
        if obs in ("sensors", "robot") and not p.imu:
            raise ValueError(f"obs={obs!r} needs the rod IMUs (params.imu=True)")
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
        self.heading = unit_heading(heading)
        self._heading0 = self.heading.copy()  # every reset restores it (set_heading changes it)
        # world -> heading frame (x along the heading, y to its left, z up): the "state"
        # observation is the same for every heading, as the physics is
        self._heading_frame = heading_frame(self.heading)
        self.width = _int_arg("width", width, 1)
        self.height = _int_arg("height", height, 1)
        self.nthread = (rollout_threads() if nthread is None
                        else _int_arg("nthread", nthread, 1))

        # model and data
        self.sb = SuperballModel(p, ground=self.ground)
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
        self.observation_is_state = obs == "full_state"
        # physics steps per Jacobian point, in control periods (see the class docstring)
        self.jacobian_transitions = 1 + (2 * self._nv + self._na) + self._nu + 1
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

        if not isinstance(sensor_tensions, (bool, np.bool_)):
            raise ValueError(f"sensor_tensions must be True or False, got {sensor_tensions!r}")
        noise = SensorNoise.from_value(sensor_noise)
        if obs != "robot" and (sensor_noise is not None or sensor_tensions):
            raise ValueError(f"sensor_noise and sensor_tensions are options of obs='robot', "
                             f"got obs={obs!r}")
        self.sensor_tensions = bool(sensor_tensions)
        self.sensors = SensorSuite(noise, self.sb.sensor_slices) if obs == "robot" else None
        self._readings = None
        # spaces
        self.action_space = spaces.Box(-1.0, 1.0, shape=(m_act,), dtype=np.float32)
        obs_dim = {"state": 72 + m_act, "sensors": 12 + m_act, "full_state": self.state_dim,
                   "robot": robot_obs_dim(m_act, self.sensor_tensions)}[obs]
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
        self.set_heading(self._heading0)  # the goal of the construction: nothing leaks across
        if self.randomization is not None:  # this episode's model, before its pose is set
            apply_model_factors(self, self.randomization.draw(self.np_random))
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
        if self.sensors is not None:  # this episode's sensor biases, the filter at rest
            self.sensors.reset(self.data.sensordata, self.np_random,
                               scale=(self.model_factors or {}).get("sensor_noise", 1.0))
        obs = self._observation()
        info = self._info(False)
        if self.model_factors is not None:
            info["model_factors"] = dict(self.model_factors)
        return obs, info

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
        if self.sensors is None:
            mujoco.mj_step(self.model, d, self.frame_skip)
        else:  # the IMUs are read (and filtered) at every physics step
            self.sensors.draw_period(self.np_random, self.frame_skip)
            for _ in range(self.frame_skip):
                mujoco.mj_step(self.model, d)
                self.sensors.imu_step(d.sensordata, self.params.timestep)
        self._t += 1
        unstable = self._unstable()
        if unstable:  # roll back to the last good state: never return NaN
            self._set_raw(qpos0, qvel0, act0)
        else:
            self._x = self._chart_now()
            if self.obs_mode in ("sensors", "robot"):  # sensors and tensions of this state,
                mujoco.mj_forward(self.model, d)      # not of the last physics step; "robot"
                # keeps its IMU sample of that last step (2 ms old: a sensor pipeline's latency)
            self._refresh()
        truncated = bool(unstable or self._t >= self.horizon)
        obs = self._observation()
        info = self._info(unstable)
        info["reward_forward"] = float(self.cost.forward_reward(x[None])[0])
        info["reward_ctrl"] = reward - info["reward_forward"]
        return obs, reward, False, truncated, info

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

    def _observation(self, read: bool = True) -> np.ndarray:
        if self.obs_mode == "full_state":
            return self._x.copy()
        d = self.data
        act = d.act[: self.action_dim]
        if self.obs_mode == "state":
            return self.privileged_observation()
        if self.obs_mode == "robot":  # noisy readings of this state, in the goal frame
            if read or self._readings is None:
                self._readings = self.sensors.read(act, self.sb.cable_tensions(d),
                                                   self._P.mean(axis=0), self.np_random)
            return robot_features(self._readings, self._heading_frame, self.sensor_tensions)
        angles = np.arccos(np.clip(self._zax[:, 2], -1.0, 1.0))
        axial = d.sensordata[self._imu].reshape(6, 3)[:, 2]
        return np.concatenate([angles, axial, act])

    def state_from_observation(self, observation: np.ndarray) -> np.ndarray:
        """Observations (..., state_dim) of ``obs="full_state"`` -> simulator states (..., n).

        A float64 copy: that mode's observation is the state. The ``"state"`` and ``"sensors"``
        observations are not, and cannot be inverted (rod ends relative to the centroid lose
        the centroid's position and each rod's spin about its own axis; the sensors lose more),
        so they raise ``ValueError`` instead of guessing.
        """
        if not self.observation_is_state:
            raise ValueError(
                f"obs={self.obs_mode!r} observations are not the simulator state and cannot be "
                f"inverted to it; make the env with obs='full_state', or read the state from "
                f"info['state'] (reset and step) or env.unwrapped.get_state()")
        try:
            x = np.array(observation, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"observation must be an array of numbers, got "
                            f"{type(observation).__name__}") from None
        if x.ndim == 0 or x.shape[-1] != self.state_dim:
            raise ValueError(f"observation must have shape (..., {self.state_dim}), got "
                             f"{x.shape}")
        return x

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
        info = {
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
        if self._readings is not None:
            info["position_fix"] = self._readings.position.copy()
        return info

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
