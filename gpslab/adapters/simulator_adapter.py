"""Drive an environment gpslab did not define: :class:`SimulatorAdapter`.

gpslab's optimisers consume the :class:`gpslab.simulator.Simulator` protocol (state get/set, a
batched one-step transition, a cost). :class:`SimulatorAdapter` builds it from pieces the
user supplies for any Gymnasium env:

* ``get_state() -> (n,)`` and ``set_state(x)``: the env's full simulator state;
* the transition, one of
  - nothing: the env's own ``step`` is used: for each row of a batch the adapter calls
    ``set_state(x_i)``, ``env.unwrapped.step(u_i)``, ``get_state()`` (and restores the
    env's state afterwards);
  - ``step(x (n,), u (m,)) -> x' (n,)``: a per-point function, looped over the batch;
  - ``step_batch(x (B, n), u (B, m)) -> (B, n)``: a batched function (fastest);
* the objective, one of
  - ``cost``: a :class:`gpslab.costs.Cost`;
  - ``reward(x (B, n), u (B, m)) -> (B,)`` (or per point with ``batched_reward=False``),
    wrapped as :class:`RewardCost` with ``cost = -reward`` and finite-difference
    derivatives; ``terminal_reward(x (B, n)) -> (B,)`` optional.

Cost of the non-batched paths: every transition is one Python call into the env. Measured on
the reference machine (``python -m gpslab.scripts.bench_mpc``, thread CPU time): 11-17 us
per transition for Gymnasium's ``Pendulum-v1`` through this adapter (set_state, the env's
``step``, get_state), 37-55 us for dm_control's ``pendulum/swingup`` the same way. One iLQR
iteration needs ``T * 2 (n + m)`` transitions for the finite-difference Jacobians plus up to
``len(alphas) * T`` for the batched line search, e.g. 1,600 for Pendulum-v1 with T = 100:
20-30 ms per iteration in transitions alone. For an env whose physics is MuJoCo use
:class:`gpslab.adapters.MujocoAdapter` instead (batched through ``mujoco.rollout``:
2-3 us per transition on pendulum/swingup).

Example: Gymnasium's own ``Pendulum-v1`` adapted and planned on with iLQR, in
docs/own_env.md ("any Gymnasium env").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gpslab.costs import Cost
from gpslab.validation import as_array, check_horizon, check_positive, wrap_angle

__all__ = ["RewardCost", "SimulatorAdapter"]


class RewardCost(Cost):
    """A :class:`gpslab.costs.Cost` from a reward function: ``l(x, u, t) = -reward(x, u)``.

    Parameters
    ----------
    reward : callable
        ``reward(x (B, n), u (B, m)) -> (B,)``; with ``batched=False`` a per-point
        ``reward(x (n,), u (m,)) -> float`` called in a loop.
    state_dim, action_dim : int
    terminal_reward : callable, optional
        ``terminal_reward(x (B, n)) -> (B,)`` (per point when not batched); the terminal cost
        is its negative (default 0).
    horizon : int, optional
    fd_eps : float
        Step of the finite-difference gradient and Hessian (the base class's batched
        central differences: ``B * (1 + 2d + 4d^2)`` reward calls per derivative
        evaluation, d = n + m).
    """

    def __init__(self, reward: Callable, state_dim: int, action_dim: int, *,
                 terminal_reward: Callable | None = None, batched: bool = True,
                 horizon: int | None = None, fd_eps: float = 1e-4):
        if not callable(reward):
            raise TypeError(f"reward must be callable, got {type(reward).__name__}")
        if terminal_reward is not None and not callable(terminal_reward):
            raise TypeError(f"terminal_reward must be callable or None, got "
                            f"{type(terminal_reward).__name__}")
        self.reward = reward
        self.terminal_reward = terminal_reward
        self.batched = bool(batched)
        self.state_dim = check_horizon("state_dim", state_dim)
        self.action_dim = check_horizon("action_dim", action_dim)
        self.horizon = None if horizon is None else check_horizon("horizon", horizon)
        self.fd_eps = check_positive("fd_eps", fd_eps)

    def running(self, x, u, t):
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        if self.batched:
            r = np.asarray(self.reward(x, u), dtype=float).reshape(x.shape[0])
        else:
            r = np.array([float(self.reward(xi, ui)) for xi, ui in zip(x, u, strict=True)])
        return -r

    def terminal(self, x):
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if self.terminal_reward is None:
            return np.zeros(x.shape[0])
        if self.batched:
            return -np.asarray(self.terminal_reward(x), dtype=float).reshape(x.shape[0])
        return -np.array([float(self.terminal_reward(xi)) for xi in x])


class SimulatorAdapter:
    """A :class:`gpslab.simulator.Simulator` assembled from user-supplied pieces.

    Parameters
    ----------
    env : gymnasium.Env, optional
        The environment (used for its own ``step`` when neither ``step`` nor ``step_batch``
        is given, for the action limits and ``dt`` when not given, and kept as ``self.env``
        so that algorithms can return it from ``get_env`` and evaluate on it).
    get_state : callable () -> (n,)
    set_state : callable (x (n,)) -> None
    step : callable (x (n,), u (m,)) -> x' (n,), optional
        Per-point transition (looped over a batch by :meth:`step_state`).
    step_batch : callable (x (B, n), u (B, m)) -> (B, n), optional
        Batched transition; takes precedence over ``step``.
    cost : gpslab.costs.Cost, optional
    reward, terminal_reward : callable, optional
        Used when ``cost`` is not given: see :class:`RewardCost` (``cost = -reward``).
    batched_reward : bool
        Whether ``reward`` / ``terminal_reward`` take batches (default) or single points.
    action_low, action_high : (m,), optional
        Control limits; default the env's Box action space bounds.
    dt : float, optional
        Seconds per step; default ``env.unwrapped.dt`` when it exists, else 1.
    horizon : int, optional
        Default horizon for optimisers; default the env's ``spec.max_episode_steps``.
    state_difference : callable (a, b) -> a - b, optional
        Tangent-space difference; default plain subtraction (after wrapping ``angle_dims``).
    angle_dims : sequence of int, optional
        State components that are angles (rad): their differences are wrapped to [-pi, pi).
        Needed whenever states recovered from observations (``atan2``) can differ by whole
        turns from the simulator's own unwrapped angle (Pendulum-v1's ``state[0]``).
    state_from_observation : callable (obs (..., obs_dim)) -> (..., n), optional
        So that ``predict`` can take the env's observations.
    observation : callable (x (..., n)) -> obs (..., obs_dim), optional
        The observation the env's ``step`` returns in state x (same values and dtype), for
        envs whose observation is not the state: MDGPS trains its network on it (the
        network's inputs at the sampled states), iLQR's ``init=<policy>`` feeds it to the
        policy. Batched over leading dimensions unless ``batched_observation=False`` (then a
        per-state ``observation(x (n,)) -> (obs_dim,)``, looped over a batch). Exposed as
        :meth:`observation` (taking (n,) or (..., n) either way); absent when not given.
    batched_observation : bool
        Whether ``observation`` takes batches (default) or single states.

    The adapter calls only the supplied functions; with the env's own ``step`` it restores
    the env's state after every batch, so :meth:`step_state` leaves the env as it was.

    ``adapter_id``: the registered recipe that built it
    (:func:`gpslab.adapters.make_adapter`), or None.
    """

    adapter_id: str | None = None

    def __init__(self, env: Any = None, *, get_state: Callable, set_state: Callable,
                 step: Callable | None = None, step_batch: Callable | None = None,
                 cost: Cost | None = None, reward: Callable | None = None,
                 terminal_reward: Callable | None = None, batched_reward: bool = True,
                 action_low=None, action_high=None, dt: float | None = None,
                 horizon: int | None = None, state_difference: Callable | None = None,
                 angle_dims=(), state_from_observation: Callable | None = None,
                 observation: Callable | None = None, batched_observation: bool = True):
        for name, fn in (("get_state", get_state), ("set_state", set_state)):
            if not callable(fn):
                raise TypeError(f"{name} must be callable, got {type(fn).__name__}")
        for name, fn in (("step", step), ("step_batch", step_batch),
                         ("state_difference", state_difference),
                         ("state_from_observation", state_from_observation),
                         ("observation", observation)):
            if fn is not None and not callable(fn):
                raise TypeError(f"{name} must be callable or None, got {type(fn).__name__}")
        if step is None and step_batch is None and env is None:
            raise ValueError("give env (to use its own step), step or step_batch")
        if state_difference is not None and len(angle_dims):
            raise ValueError("give state_difference or angle_dims, not both")
        self.env = env
        self._get_state, self._set_state = get_state, set_state
        self._step, self._step_batch = step, step_batch
        self._diff = state_difference
        if state_from_observation is not None:
            self.state_from_observation = state_from_observation
        if observation is not None:
            self._observation_fn = observation
            self._batched_observation = bool(batched_observation)
            self.observation = self._observe  # the protocol's optional observation(x)

        x = as_array("get_state()", get_state(), ndim=1)
        self.state_dim = int(x.shape[0])
        dims = np.asarray(angle_dims, dtype=int).reshape(-1)
        if np.any((dims < 0) | (dims >= self.state_dim)):
            raise ValueError(f"angle_dims must index the state (n = {self.state_dim}), got "
                             f"{list(angle_dims)}")
        self.angle_dims = dims
        space = getattr(env, "action_space", None) if env is not None else None
        if action_low is None or action_high is None:
            if space is None or not hasattr(space, "low"):
                raise ValueError("action_low and action_high must be given when the env has no "
                                 "Box action space")
        low = as_array("action_low", space.low if action_low is None else action_low,
                       ndim=None, finite=False).reshape(-1)
        high = as_array("action_high", space.high if action_high is None else action_high,
                        ndim=None, finite=False).reshape(-1)
        if low.shape != high.shape or np.any(low > high) or np.any(np.isnan(low + high)):
            raise ValueError(f"action_low {low} and action_high {high} must have one shape and "
                             "satisfy low <= high")
        self.action_dim = int(low.shape[0])
        self.action_low, self.action_high = low, high
        if dt is None:
            dt = getattr(getattr(env, "unwrapped", env), "dt", 1.0) if env is not None else 1.0
        self.dt = check_positive("dt", dt)
        if horizon is None and env is not None and getattr(env, "spec", None) is not None:
            horizon = env.spec.max_episode_steps
        self.horizon = None if horizon is None else check_horizon("horizon", horizon)
        if cost is None:
            if reward is None:
                raise ValueError("give cost (a gpslab.costs.Cost) or reward (a function)")
            cost = RewardCost(reward, self.state_dim, self.action_dim,
                              terminal_reward=terminal_reward, batched=batched_reward,
                              horizon=self.horizon)
        elif not isinstance(cost, Cost):
            raise TypeError(f"cost must be a gpslab.costs.Cost, got {type(cost).__name__}")
        self.cost = cost

    # -- Simulator protocol ---------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """The env's state, shape (n,) (a copy)."""
        return np.array(self._get_state(), dtype=float).reshape(self.state_dim)

    def set_state(self, state) -> None:
        """Set the env's state from shape (n,)."""
        self._set_state(np.array(state, dtype=float).reshape(self.state_dim))

    def reset(self, *, seed: int | None = None):
        """Reset the env (when there is one) so that :meth:`get_state` is its start state."""
        if self.env is not None:
            return self.env.reset(seed=seed)
        return None

    def step_state(self, x, u) -> np.ndarray:
        """Batched transition (B, n), (B, m) -> (B, n); controls clipped to the limits.

        Without ``step_batch`` this loops over the rows in Python (one env step each) and
        restores the env's state at the end.
        """
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        x2 = np.atleast_2d(x)
        u2 = np.asarray(u, dtype=float).reshape(x2.shape[0], self.action_dim)
        u2 = np.clip(u2, self.action_low, self.action_high)
        if self._step_batch is not None:
            out = np.asarray(self._step_batch(x2, u2), dtype=float).reshape(x2.shape)
            return out[0] if single else out
        out = np.empty_like(x2)
        saved = self._get_state()
        saved = None if saved is None else np.array(saved, dtype=float)
        try:
            for i in range(x2.shape[0]):  # a non-batched simulator: one call per point
                if self._step is not None:
                    out[i] = np.asarray(self._step(x2[i], u2[i]), dtype=float).reshape(-1)
                else:
                    self._set_state(x2[i].copy())
                    self.env.unwrapped.step(u2[i].copy())
                    out[i] = np.asarray(self._get_state(), dtype=float).reshape(-1)
        finally:
            if saved is not None:
                self._set_state(saved)
        return out[0] if single else out

    def _observe(self, x) -> np.ndarray:
        """The env's observation of states x (n,) or (..., n) -> (obs_dim,) or (..., obs_dim),
        by the supplied ``observation`` (its dtype kept: the env's own)."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != self.state_dim:
            raise ValueError(f"x must have shape (..., {self.state_dim}), got {x.shape}")
        flat = x.reshape(-1, self.state_dim)
        fn = self._observation_fn
        if self._batched_observation:
            out = np.asarray(fn(flat))
            if out.ndim != 2 or out.shape[0] != flat.shape[0]:
                raise ValueError(f"observation(x) of a batch of {flat.shape[0]} states returned "
                                 f"shape {out.shape}, expected ({flat.shape[0]}, obs_dim); give "
                                 "batched_observation=False for a per-state map")
        else:
            out = np.stack([np.asarray(fn(xi.copy())).reshape(-1) for xi in flat])
        return out.reshape(x.shape[:-1] + out.shape[-1:])

    def state_difference(self, x1, x0) -> np.ndarray:
        """``x1 - x0``: the supplied ``state_difference``, else subtraction with the
        ``angle_dims`` wrapped to [-pi, pi)."""
        if self._diff is not None:
            return np.asarray(self._diff(np.asarray(x1, dtype=float),
                                         np.asarray(x0, dtype=float)), dtype=float)
        d = np.asarray(x1, dtype=float) - np.asarray(x0, dtype=float)
        if self.angle_dims.size:
            d[..., self.angle_dims] = wrap_angle(d[..., self.angle_dims])
        return d
