"""Registered adapters: one call from an env (or its id) to a simulator with a planning cost.

=================================  ==================  ==========================================
env id                             adapter             planning cost (reward = -cost)
=================================  ==================  ==========================================
``Pendulum-v1``                    SimulatorAdapter    the env's own reward (smooth already)
``InvertedPendulum-v5``            MujocoAdapter       pole angle, cart offset, velocities, force
``dm_control/pendulum-swingup-v0`` MujocoAdapter       ``1 - cos(angle)`` plus small terms
=================================  ==================  ==========================================

Each recipe also gives the maps between states and the env's observations where they differ
(``state_from_observation`` for ``predict``; ``observation(x)``, batched, for MDGPS's network,
which is trained on the observations ``step`` would return at the sampled states).
``InvertedPendulum-v5``'s observation is its state (``observation_is_state``).

The last two tasks reward a flat survival bonus and an 8-degree indicator: gradient-based
planners need the smooth costs below, and returns are scored with the task's own reward.
``make_adapter`` tags the simulator with ``adapter_id`` (the env id), which ``MPC.save`` stores
so that ``MPC.load`` can re-make the env and the same adapter without ``env=``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from gpslab.adapters.simulator_adapter import SimulatorAdapter
from gpslab.validation import wrap_angle

__all__ = ["ADAPTERS", "Recipe", "dm_pendulum_observation", "dm_pendulum_reward",
           "inverted_pendulum_reward", "make_adapter", "make_env", "pendulum_v1_observation",
           "pendulum_v1_reward", "pendulum_v1_step"]


# -- planning rewards (batched: x (B, n), u (B, m) -> (B,)) ---------------------------------------
def pendulum_v1_reward(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Gymnasium ``Pendulum-v1``'s reward (theta = 0 upright there, state (theta, theta_dot))."""
    return -(wrap_angle(x[:, 0]) ** 2 + 0.1 * x[:, 1] ** 2 + 0.001 * u[:, 0] ** 2)


def inverted_pendulum_reward(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Smooth stand-in for ``InvertedPendulum-v5``'s survival bonus (pole within 0.2 rad):
    state (cart x, pole angle, their velocities), action the cart force in [-3, 3]."""
    return -(x[:, 1] ** 2 + 0.01 * x[:, 0] ** 2 + 0.01 * x[:, 3] ** 2 + 0.001 * x[:, 2] ** 2
             + 0.001 * u[:, 0] ** 2)


def dm_pendulum_reward(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Smooth stand-in for dm_control ``pendulum/swingup``'s reward (1 within 8 degrees of
    upright, else 0): state (hinge angle, 0 upright; angular velocity), torque in [-1, 1]."""
    return -((1.0 - np.cos(x[:, 0])) + 0.001 * x[:, 1] ** 2 + 0.001 * u[:, 0] ** 2)


# -- the maps between states and the env's observations (batched over leading dimensions) ----------
def pendulum_v1_observation(x: np.ndarray) -> np.ndarray:
    """``Pendulum-v1``'s observation of states x (..., 2) = (theta, theta_dot): (cos theta,
    sin theta, theta_dot) as float32, exactly as its ``step`` and ``reset`` compute it."""
    x = np.asarray(x, dtype=float)
    return np.stack([np.cos(x[..., 0]), np.sin(x[..., 0]), x[..., 1]], axis=-1).astype(np.float32)


def dm_pendulum_observation(x: np.ndarray) -> np.ndarray:
    """dm_control ``pendulum/swingup``'s flattened observation of states x (..., 2) = (hinge
    angle, angular velocity): orientation (zz, xz) of the pole = (cos, sin) of the angle, then
    the velocity, float64 (to MuJoCo's rounding of the pole's rotation matrix)."""
    x = np.asarray(x, dtype=float)
    return np.stack([np.cos(x[..., 0]), np.sin(x[..., 0]), x[..., 1]], axis=-1)


def _pendulum_obs_to_state(o):
    o = np.asarray(o, dtype=float)
    return np.stack([np.arctan2(o[..., 1], o[..., 0]), o[..., 2]], axis=-1)


def _dm_pendulum_obs_to_state(o):
    # flattened observation: orientation (zz, xz) = (cos, sin) of the hinge angle, velocity
    o = np.asarray(o, dtype=float)
    return np.stack([np.arctan2(o[..., 1], o[..., 0]), o[..., 2]], axis=-1)


# -- the recipes --------------------------------------------------------------------------------------
def pendulum_v1_step(pend: Any) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The batched transition ``(x (B, 2), u (B, 1)) -> x' (B, 2)`` of the ``Pendulum-v1`` env
    ``pend`` (its ``unwrapped``): Gymnasium's own semi-implicit Euler step with its constants,
    the same operations in the same order (tested bit-equal to ``pend.step``), on every row at
    once instead of one env step per row."""
    g, m, ln, dt = float(pend.g), float(pend.m), float(pend.l), float(pend.dt)
    max_torque, max_speed = float(pend.max_torque), float(pend.max_speed)

    def step(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        th, thdot = x[:, 0], x[:, 1]
        u = np.clip(u[:, 0], -max_torque, max_torque)
        newthdot = thdot + (3 * g / (2 * ln) * np.sin(th) + 3.0 / (m * ln**2) * u) * dt
        newthdot = np.clip(newthdot, -max_speed, max_speed)
        return np.stack([th + newthdot * dt, newthdot], axis=1)

    return step


def _pendulum_v1(env: Any):
    pend = env.unwrapped
    if getattr(pend, "state", None) is None:
        env.reset(seed=0)  # Pendulum-v1 has no state before its first reset
    sim = SimulatorAdapter(
        env, get_state=lambda: np.array(pend.state, dtype=float),
        set_state=lambda x: setattr(pend, "state", np.array(x, dtype=float)),
        step_batch=pendulum_v1_step(pend),
        reward=pendulum_v1_reward, angle_dims=[0], state_from_observation=_pendulum_obs_to_state,
        observation=pendulum_v1_observation)
    sim.goal = np.zeros(2)
    # the state box for the planners (init="rrt"/"sst"): theta wraps, |theta_dot| <= max_speed
    sim.state_low = np.array([-np.pi, -float(pend.max_speed)])
    sim.state_high = np.array([np.pi, float(pend.max_speed)])
    return sim


def _inverted_pendulum_v5(env: Any):
    from gpslab.adapters.mujoco_adapter import MujocoAdapter

    sim = MujocoAdapter(env, reward=inverted_pendulum_reward)
    sim.goal = np.zeros(sim.state_dim)
    return sim


def _dm_pendulum_swingup(env: Any):
    from gpslab.adapters.mujoco_adapter import MujocoAdapter

    sim = MujocoAdapter(env, reward=dm_pendulum_reward,
                        state_from_observation=_dm_pendulum_obs_to_state,
                        observation=dm_pendulum_observation)
    sim.goal = np.zeros(2)
    return sim


def _flatten(env):
    from gymnasium.wrappers import FlattenObservation

    return FlattenObservation(env)


class Recipe(NamedTuple):
    """A registered adapter: ``build(env) -> simulator``; ``wrap(env) -> env`` applied by
    :func:`make_env` (e.g. flattening a dict observation so that ``predict`` takes arrays)."""

    build: Callable[[Any], Any]
    wrap: Callable[[Any], Any] | None = None


#: env id -> recipe
ADAPTERS: dict[str, Recipe] = {
    "Pendulum-v1": Recipe(_pendulum_v1),
    "InvertedPendulum-v5": Recipe(_inverted_pendulum_v5),
    "dm_control/pendulum-swingup-v0": Recipe(_dm_pendulum_swingup, _flatten),
}


def make_env(env_id: str, **kwargs: Any):
    """``gymnasium.make(env_id, **kwargs)`` for a registered id, with the recipe's wrapper
    (shimmy is imported for ``dm_control/`` ids, which it registers)."""
    if env_id not in ADAPTERS:
        raise ValueError(f"env_id must be one of {sorted(ADAPTERS)}, got {env_id!r}")
    import gymnasium

    if env_id.startswith("dm_control/"):
        import shimmy  # noqa: F401  (registers the dm_control/ ids)
    env = gymnasium.make(env_id, **kwargs)
    wrap = ADAPTERS[env_id].wrap
    return wrap(env) if wrap is not None else env


def make_adapter(env: Any, **kwargs: Any):
    """The registered adapter of ``env`` (a Gymnasium env or a registered id, made by
    :func:`make_env` with ``kwargs``), tagged with ``adapter_id``.

    An unregistered env whose physics is MuJoCo gets a plain
    :class:`gpslab.adapters.MujocoAdapter` (the task's own reward as the cost);
    anything else raises ``ValueError`` naming the registered ids.
    """
    if isinstance(env, str):
        env = make_env(env, **kwargs)
    elif kwargs:
        raise ValueError(f"kwargs {sorted(kwargs)} are for making an env from its id; the env "
                         "is given")
    spec = getattr(env, "spec", None)
    env_id = getattr(spec, "id", None)
    if env_id in ADAPTERS:
        sim = ADAPTERS[env_id].build(env)
        sim.adapter_id = env_id
        return sim
    from gpslab.adapters.mujoco_adapter import MujocoAdapter, is_mujoco_env

    if is_mujoco_env(env):
        return MujocoAdapter(env)
    raise ValueError(f"no registered adapter for env {env_id!r} (registered: {sorted(ADAPTERS)}); "
                     "build one with SimulatorAdapter or MujocoAdapter")
