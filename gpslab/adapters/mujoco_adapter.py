"""Plan on any environment whose physics is MuJoCo: :class:`MujocoAdapter`.

One line plugs a Gymnasium MuJoCo env (``MujocoEnv``, e.g. ``InvertedPendulum-v5``), a
dm_control suite env or a dm_control env wrapped by shimmy (``dm_control/...-v0``) into gpslab's
:class:`gpslab.simulator.Simulator` protocol::

    sim = MujocoAdapter(gymnasium.make("InvertedPendulum-v5"), reward=my_reward)

What it does, and the traps it closes:

* **State**: MuJoCo's physics state ``mjSTATE_PHYSICS`` (qpos, qvel, act, and actuator history
  and plastic state where the model has them), shape (n,). :meth:`set_state` calls
  ``mj_forward`` after ``mj_setState``: without it dm_control's next (legacy) step starts from
  stale derived quantities (a transition error up to 0.8 measured on pendulum/swingup).
* **Transition**: :meth:`step_state` runs ``mujoco.rollout`` over a private pool of ``MjData``
  (the env's own data, episode and step counter are never touched: dm_control ends an episode
  after 1000 of its steps and silently resets to a random state, so a planner that stepped the
  env itself would see row 1000 of a batch jump). One transition is the env's control period:
  ``frame_skip`` MuJoCo steps for Gymnasium, ``control_timestep / timestep`` for dm_control,
  with the control held. Controls are clipped to the actuator limits as MuJoCo clips them.
* **Cost**: the user's :class:`gpslab.costs.Cost`, or ``reward(x, u)`` (batched, cost = -reward,
  :class:`gpslab.adapters.RewardCost`), or, by default, the task's own reward evaluated
  point by point (dm_control: ``task.get_reward`` of the physics state on a private copy of
  the physics; Gymnasium: the env's own ``step`` from the state, its state restored). The
  task's reward is exact but slow (a Python call per point and finite-difference derivatives)
  and often flat or sparse (InvertedPendulum's survival bonus, pendulum/swingup's 8-degree
  indicator), which gives a gradient-based planner nothing to follow: give a smooth ``reward``
  or ``cost`` for planning and keep the task's reward for scoring.
* **Angles**: differences of unlimited hinge joints are wrapped to [-pi, pi)
  (:func:`gpslab.validation.wrap_angle`); models with free or ball joints (quaternions, whose
  tangent space is smaller than qpos) are refused, as the LQ pieces difference states in R^n.

Per transition, measured by ``python -m gpslab.scripts.bench_mpc`` (2-core reference VM, thread
CPU time, one run): pendulum/swingup 1.6 us in a finite-difference batch (300 rows) and 2.9 us
in 10-row line-search batches, against 37 us through dm_control's Python step (set_state, step,
get_state; 27 us for the step alone): 23x and 13x. InvertedPendulum-v5 (RK4, two 20 ms MuJoCo
steps per control period): 13 us against 27 us, 2x: there MuJoCo's own integration is most of
the cost.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from gpslab.adapters.simulator_adapter import RewardCost
from gpslab.costs import Cost
from gpslab.validation import as_array, check_horizon, wrap_angle

__all__ = ["MujocoAdapter", "is_mujoco_env", "mujoco_model"]

_PHYSICS = mujoco.mjtState.mjSTATE_PHYSICS.value
_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
_MAXVAL = 1e10  # MuJoCo's mjMAXVAL: larger qpos/qvel entries count as a diverged simulation


def _dm_control_env(env: Any):
    """The dm_control ``Environment`` behind ``env`` (itself or shimmy's wrapper), or None."""
    for cand in (env, getattr(env, "unwrapped", None)):
        if cand is None:
            continue
        try:
            physics = cand.physics  # shimmy forwards physics and task to its _env
            has_task = cand.task is not None
        except AttributeError:
            continue
        if has_task and callable(getattr(cand, "control_timestep", None)) \
                and hasattr(physics, "model"):
            inner = getattr(cand, "_env", cand)  # shimmy keeps the dm_control env here
            return inner if hasattr(inner, "physics") else cand
    return None


def _gym_mujoco_env(env: Any):
    """The Gymnasium ``MujocoEnv`` behind ``env``, or None."""
    u = getattr(env, "unwrapped", None)
    try:
        from gymnasium.envs.mujoco import MujocoEnv
    except ImportError:  # pragma: no cover (gymnasium without its mujoco extra)
        return None
    return u if isinstance(u, MujocoEnv) else None


def is_mujoco_env(env: Any) -> bool:
    """Whether :class:`MujocoAdapter` can drive ``env`` (a Gymnasium ``MujocoEnv``, a
    dm_control env, or one wrapped by shimmy)."""
    return _gym_mujoco_env(env) is not None or _dm_control_env(env) is not None


def mujoco_model(env: Any) -> mujoco.MjModel:
    """The ``MjModel`` of a Gymnasium MuJoCo env or a dm_control env (shimmy's too); TypeError
    for others."""
    gym_env, dm_env = _gym_mujoco_env(env), _dm_control_env(env)
    if gym_env is not None:
        return gym_env.model
    if dm_env is not None:
        return dm_env.physics.model.ptr
    raise TypeError(f"env must be a Gymnasium MujocoEnv or a dm_control env, got "
                    f"{type(env).__name__}")


class MujocoAdapter:
    """A :class:`gpslab.simulator.Simulator` for an env whose physics is MuJoCo (see the module
    docstring).

    Parameters
    ----------
    env : gymnasium.Env | dm_control Environment
        A Gymnasium ``MujocoEnv`` (wrappers are looked through), a dm_control
        ``control.Environment`` or shimmy's ``DmControlCompatibilityV0`` around one.
    cost : gpslab.costs.Cost, optional
        The planning cost on (x (B, n), u (B, m)).
    reward, terminal_reward : callable, optional
        ``reward(x (B, n), u (B, m)) -> (B,)`` (``terminal_reward(x) -> (B,)``), batched unless
        ``batched_reward=False``; the cost is ``-reward`` (:class:`RewardCost`). Neither given:
        the task's own reward (see the module docstring).
    state_from_observation : callable (obs (..., d)) -> (..., n), optional
        The map ``predict`` uses. Default: Gymnasium envs whose observation is exactly
        (qpos, qvel) (``observation_structure``) declare ``observation_is_state``; others
        have no map (use ``predict_state`` with :meth:`get_state`).
    observation : callable (x (..., n)) -> obs (..., obs_dim), optional
        The (flattened) observation the env's ``step`` returns in state x, batched over
        leading dimensions: what MDGPS trains its network on where the observation is not the
        state (not needed where ``observation_is_state``). Exposed as ``self.observation``.
    horizon : int, optional
        Default optimisation horizon; default the episode length (spec's
        ``max_episode_steps``, or dm_control's step limit: its time limit / control period).
    nthread : int >= 0
        Threads of the ``mujoco.rollout`` pool (0: the calling thread).

    Attributes
    ----------
    state_dim, action_dim, dt, action_low, action_high, cost, horizon : the protocol's.
    model : mujoco.MjModel (the env's, read only here); n_substeps : MuJoCo steps per transition.
    kind : "gymnasium" or "dm_control".  env : the env given (algorithms evaluate on it).
    adapter_id : the registered recipe that built it (:func:`gpslab.adapters.make_adapter`),
        or None.
    """

    adapter_id: str | None = None

    def __init__(self, env: Any, *, cost: Cost | None = None, reward: Callable | None = None,
                 terminal_reward: Callable | None = None, batched_reward: bool = True,
                 state_from_observation: Callable | None = None,
                 observation: Callable | None = None, horizon: int | None = None,
                 nthread: int = 0):
        gym_env, dm_env = _gym_mujoco_env(env), _dm_control_env(env)
        if gym_env is None and dm_env is None:
            raise TypeError(f"env must be a Gymnasium MujocoEnv, a dm_control Environment or "
                            f"shimmy's wrapper of one, got {type(env).__name__}; for other envs "
                            "use gpslab.adapters.SimulatorAdapter")
        if isinstance(nthread, bool) or not isinstance(nthread, (int, np.integer)) or nthread < 0:
            raise ValueError(f"nthread must be an integer >= 0, got {nthread!r}")
        self.env = env
        if gym_env is not None:
            self.kind = "gymnasium"
            self._owner = gym_env
            self.model, self._data = gym_env.model, gym_env.data
            self.n_substeps = int(gym_env.frame_skip)
            self.dt = float(gym_env.dt)
        else:
            self.kind = "dm_control"
            self._owner = dm_env
            self._check_dm_task(dm_env)
            physics = dm_env.physics
            self.model, self._data = physics.model.ptr, physics.data.ptr
            ratio = float(dm_env.control_timestep()) / float(self.model.opt.timestep)
            self.n_substeps = int(round(ratio))
            if abs(ratio - self.n_substeps) > 1e-6 or self.n_substeps < 1:
                raise ValueError(f"dm_control control_timestep / timestep = {ratio} is not an "
                                 "integer number of MuJoCo steps")
            self.dt = float(dm_env.control_timestep())
        m = self.model
        #: why this model's states have no difference in R^n (free/ball joints), or None:
        #: derivative-based algorithms refuse such a simulator with this message
        self.difference_error = self._check_model(m)
        self.state_dim = int(mujoco.mj_stateSize(m, _PHYSICS))
        self._full_dim = int(mujoco.mj_stateSize(m, _FULL))
        self.action_dim = int(m.nu)
        if self.action_dim == 0:
            raise ValueError("the model has no actuators (nu = 0): nothing to control")
        limited = np.asarray(m.actuator_ctrllimited, dtype=bool)
        rng = np.asarray(m.actuator_ctrlrange, dtype=float).reshape(-1, 2)
        self.action_low = np.where(limited, rng[:, 0], -np.inf)
        self.action_high = np.where(limited, rng[:, 1], np.inf)
        # unlimited hinge joints are angles that wind: their differences are wrapped
        hinge = mujoco.mjtJoint.mjJNT_HINGE.value
        dims = [int(m.jnt_qposadr[j]) for j in range(m.njnt)
                if m.jnt_type[j] == hinge and not m.jnt_limited[j]]
        self.angle_dims = np.asarray(dims, dtype=int)
        if horizon is None:
            spec = getattr(env, "spec", None)
            horizon = getattr(spec, "max_episode_steps", None)
            if horizon is None and dm_env is not None:  # its time limit in control steps
                limit = float(getattr(dm_env, "_step_limit", float("inf")))
                horizon = int(limit) if np.isfinite(limit) else None
        self.horizon = None if horizon is None else check_horizon("horizon", horizon)
        self._setup_observation_map(gym_env, state_from_observation)
        if observation is not None:
            if not callable(observation):
                raise TypeError(f"observation must be callable or None, got "
                                f"{type(observation).__name__}")
            self.observation = observation
        self.cost = self._make_cost(cost, reward, terminal_reward, batched_reward)
        # the private pool: copies of the env's data (mocap, applied forces as they are now)
        self.nthread = int(nthread)
        self._pool = [copy.copy(self._data) for _ in range(max(1, self.nthread))]
        self._rollout = mj_rollout.Rollout(nthread=self.nthread)
        self._bufs: dict[int, tuple] = {}
        # the clock after one transition from time 0, as MuJoCo computes it (checked exactly)
        self._clocks: dict[int, np.ndarray] = {}
        self._t_end = float(self._clock(1)[0])

    # -- construction helpers ---------------------------------------------------------------------
    @staticmethod
    def _check_dm_task(dm_env) -> None:
        try:
            from dm_control.rl import control
            from dm_control.suite import base
        except ImportError:  # pragma: no cover
            return
        if not isinstance(dm_env, control.Environment):
            raise ValueError(f"dm_control {type(dm_env).__name__} is not supported (composer "
                             "environments step callbacks besides the physics); use a suite "
                             "(control.Environment) task")
        task = dm_env.task
        for hook in ("before_step", "after_step"):
            if getattr(type(task), hook) is not getattr(base.Task, hook):
                raise ValueError(f"dm_control task {type(task).__name__} overrides {hook}, so its "
                                 "actions are not plain actuator controls; MujocoAdapter cannot "
                                 "reproduce its step")

    @staticmethod
    def _check_model(m) -> str | None:
        """Refuse models the adapter cannot step; return why states of this model have no
        difference in R^n (free or ball joints), or None."""
        if m.npluginstate:
            raise ValueError("models with plugin state are not supported")
        ball, free = mujoco.mjtJoint.mjJNT_BALL.value, mujoco.mjtJoint.mjJNT_FREE.value
        quat = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT.value, j) or f"#{j}"
                for j in range(m.njnt) if m.jnt_type[j] in (ball, free)]
        if not quat:
            return None
        return (f"joints {quat} are free or ball joints (quaternions): their state difference "
                "lives in a smaller tangent space, which the LQ pieces do not handle; "
                "derivative-based planning (iLQR, MPC with planner=ilqr, MDGPS) needs hinge and "
                "slide joints. The sampling planner (MPC planner='sampling') needs no state "
                "differences and plans on this model")

    def _setup_observation_map(self, gym_env, fn) -> None:
        if fn is not None:
            if not callable(fn):
                raise TypeError(f"state_from_observation must be callable, got "
                                f"{type(fn).__name__}")
            self.state_from_observation = fn
            self.observation_is_state = False
            return
        m = self.model
        structure = getattr(gym_env, "observation_structure", None) if gym_env is not None else None
        self.observation_is_state = bool(
            isinstance(structure, dict) and set(structure) == {"qpos", "qvel"}
            and structure["qpos"] == m.nq and structure["qvel"] == m.nv
            and self.state_dim == m.nq + m.nv)

    def _make_cost(self, cost, reward, terminal_reward, batched) -> Cost:
        if cost is not None:
            if reward is not None:
                raise ValueError("give cost or reward, not both")
            if not isinstance(cost, Cost):
                raise TypeError(f"cost must be a gpslab.costs.Cost, got {type(cost).__name__}")
            return cost
        if reward is None:
            if terminal_reward is not None:
                raise ValueError("terminal_reward needs reward (the task's reward has no "
                                 "separate terminal term)")
            reward, terminal_reward, batched = self._task_reward()
        return RewardCost(reward, self.state_dim, self.action_dim, terminal_reward=terminal_reward,
                          batched=batched, horizon=self.horizon)

    def _task_reward(self):
        """The task's own reward as per-point functions (see the module docstring)."""
        if self.kind == "dm_control":
            physics = self._owner.physics.copy(share_model=True)
            task = self._owner.task

            def state_reward(x):
                mujoco.mj_setState(physics.model.ptr, physics.data.ptr, x, _PHYSICS)
                physics.forward()
                return float(task.get_reward(physics))

            # dm_control rewards the state after each step: l_t = -r(x_t), l_T = -r(x_T)
            return (lambda x, u: state_reward(x)), state_reward, False

        def transition_reward(x, u):
            saved = self.get_state()
            try:
                self.set_state(x)
                return float(self._owner.step(np.asarray(u, dtype=float))[1])
            finally:
                self.set_state(saved)

        return transition_reward, None, False

    # -- Simulator protocol -----------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """The env's physics state (qpos, qvel, act, ...), shape (n,) (a copy)."""
        out = np.empty(self.state_dim)
        mujoco.mj_getState(self.model, self._data, out, _PHYSICS)
        return out

    def set_state(self, state) -> None:
        """Set the env's physics state from shape (n,), then ``mj_forward`` (derived quantities
        up to date, as dm_control's next step and the env's observation need)."""
        x = as_array("state", state, shape=(self.state_dim,))
        mujoco.mj_setState(self.model, self._data, np.ascontiguousarray(x), _PHYSICS)
        mujoco.mj_forward(self.model, self._data)

    def reset(self, *, seed: int | None = None):
        """Reset the env (dm_control: re-seeding its task's generator when ``seed`` is given)."""
        if self.kind == "gymnasium" or hasattr(self.env, "observation_space"):
            return self.env.reset(seed=seed)
        if seed is not None:
            self._owner.task.random.seed(int(seed))
        return self.env.reset()

    def _buffers(self, B: int):
        """Rollout input/output arrays for a batch of B rows, made once per batch size (a
        planner calls with a few sizes, thousands of times)."""
        buf = self._bufs.get(B)
        if buf is None:
            full = np.zeros((B, self._full_dim))  # column 0, the time, stays 0
            ctrl = np.empty((B, self.n_substeps, self.action_dim))
            out = np.empty((B, self.n_substeps, self._full_dim))
            buf = (full, ctrl, out, np.empty((B, self.n_substeps, 0)), [self.model] * B)
            if len(self._bufs) < 64:
                self._bufs[B] = buf
        return buf

    def step_state(self, x, u) -> np.ndarray:
        """Batched transition (B, n), (B, m) -> (B, n) through ``mujoco.rollout`` on the private
        pool: ``n_substeps`` MuJoCo steps with the (clipped) control held. A row whose
        integration fails (MuJoCo's divergence reset) comes back NaN."""
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        x2 = x.reshape(1, -1) if single else x
        if x2.ndim != 2 or x2.shape[1] != self.state_dim:
            raise ValueError(f"x must have {self.state_dim} columns, got shape {x.shape}")
        B = x2.shape[0]
        u2 = np.asarray(u, dtype=float).reshape(B, self.action_dim)
        full, ctrl, out, sensordata, models = self._buffers(B)
        full[:, 1:] = x2
        # MuJoCo clamps controls to ctrlrange itself; clipping here keeps the two in step
        np.minimum(np.maximum(u2[:, None, :], self.action_low), self.action_high, out=ctrl)
        self._rollout.rollout(models, self._pool, full, ctrl, skip_checks=True,
                              nstep=self.n_substeps, state=out, sensordata=sensordata)
        y = out[:, -1, 1:].copy()
        # MuJoCo resets a simulation whose state is NaN or beyond mjMAXVAL (1e10) at the start of
        # its next step and goes on (its clock restarts): such rows are NaN here (one cheap
        # test for the whole batch first; NaN compares False)
        clock = out[:, -1, 0]
        if not ((clock == self._t_end).all() and np.abs(x2).max() <= _MAXVAL
                and np.abs(y).max() <= _MAXVAL):
            ok = (clock == self._t_end) & (np.abs(x2).max(axis=1) <= _MAXVAL) \
                & (np.abs(y).max(axis=1) <= _MAXVAL)
            y[~ok] = np.nan
        return y[0] if single else y

    def rollout(self, x0, u) -> np.ndarray:
        """Batched open-loop rollout (B, n), (B, T, m) -> (B, T+1, n) in ONE ``mujoco.rollout``
        call (``T * n_substeps`` MuJoCo steps per row, each control held for its period, clipped
        to the actuator limits): what a sampling planner's candidates need, without a Python
        round trip per time step. Rows whose integration fails (MuJoCo's divergence reset) are
        NaN from the failed step on."""
        x0 = np.asarray(x0, dtype=float)
        u = np.asarray(u, dtype=float)
        if x0.ndim != 2 or x0.shape[1] != self.state_dim:
            raise ValueError(f"x0 must have shape (B, {self.state_dim}), got {x0.shape}")
        B = x0.shape[0]
        if u.ndim != 3 or u.shape[0] != B or u.shape[2] != self.action_dim or u.shape[1] < 1:
            raise ValueError(f"u must have shape ({B}, T, {self.action_dim}) with T >= 1, got "
                             f"{u.shape}")
        T, k = u.shape[1], self.n_substeps
        full = np.zeros((B, self._full_dim))  # column 0, the time, starts at 0
        full[:, 1:] = x0
        ctrl = np.repeat(np.clip(u, self.action_low, self.action_high), k, axis=1)
        out = np.empty((B, T * k, self._full_dim))
        models = [self.model] * B
        self._rollout.rollout(models, self._pool, full, ctrl, skip_checks=True, nstep=T * k,
                              state=out, sensordata=np.empty((B, T * k, 0)))
        X = np.empty((B, T + 1, self.state_dim))
        X[:, 0] = x0
        X[:, 1:] = out[:, k - 1::k, 1:]
        # a reset (divergence) restarts MuJoCo's clock: compare with an undisturbed clock
        ok = (out[:, k - 1::k, 0] == self._clock(T)) & (np.abs(X[:, 1:]) <= _MAXVAL).all(axis=-1)
        ok &= (np.abs(x0) <= _MAXVAL).all(axis=1)[:, None]
        if not ok.all():
            bad = np.cumsum(~ok, axis=1) > 0  # from the first failed step on
            X[:, 1:][bad] = np.nan
            X[~np.isfinite(x0).all(axis=1)] = np.nan
        return X

    def _clock(self, T: int) -> np.ndarray:
        """MuJoCo's clock after each of T control periods from time 0 (as it accumulates it),
        made once per T by a probe rollout of zero (clipped) controls from the pool's state."""
        clocks = self._clocks
        if T not in clocks:
            k = self.n_substeps
            full = np.zeros((1, self._full_dim))
            ctrl = np.zeros((1, T * k, self.action_dim))
            np.clip(ctrl, self.action_low, self.action_high, out=ctrl)
            out = np.empty((1, T * k, self._full_dim))
            probe = np.empty(self.state_dim)
            mujoco.mj_getState(self.model, self._pool[0], probe, _PHYSICS)
            full[0, 1:] = probe
            self._rollout.rollout([self.model], self._pool, full, ctrl, skip_checks=True,
                                  nstep=T * k, state=out, sensordata=np.empty((1, T * k, 0)))
            clocks[T] = out[0, k - 1::k, 0].copy()
        return clocks[T]

    def state_difference(self, x1, x0) -> np.ndarray:
        """``x1 - x0`` with the unlimited hinge angles wrapped to [-pi, pi). Raises
        ``ValueError`` (:attr:`difference_error`) for models with free or ball joints."""
        if self.difference_error is not None:
            raise ValueError(self.difference_error)
        d = np.asarray(x1, dtype=float) - np.asarray(x0, dtype=float)
        if self.angle_dims.size:
            d[..., self.angle_dims] = wrap_angle(d[..., self.angle_dims])
        return d

    def __repr__(self) -> str:
        return (f"MujocoAdapter({self.kind}, n={self.state_dim}, m={self.action_dim}, "
                f"dt={self.dt}, n_substeps={self.n_substeps})")
