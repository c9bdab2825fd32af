"""The observation an env gpslab did not write returns in a given simulator state, batched: the
map ``observation(x)`` MDGPS trains its network on (its samples are simulator states; the
network acts on what the env's ``step`` returns).

:func:`env_observation` builds it from the env's own code, with no re-implementation: the
adapter writes each state into the env's physics (``set_state``, which runs ``mj_forward``), and
the env computes its observation there:

- a Gymnasium MuJoCo env: its ``_get_obs()``;
- a dm_control task through shimmy: ``task.get_observation(physics)``, converted as shimmy
  converts it, and flattened as :class:`gymnasium.wrappers.FlattenObservation` flattens it
  when that wrapper is on the env (``env=dm_control`` puts it there).

The env's own state is put back afterwards. One row is one ``mj_forward`` (about 10-50 us on
the pendulum-to-cartpole models here): cheap against the planner that produced the row.
Quantities MuJoCo computes during a step from the previous state (a Gymnasium env that
observes ``qfrc_constraint``, say) are taken at the state itself, the value the next step
starts from.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np

__all__ = ["env_observation"]


def _flattened(env: Any) -> bool:
    """Whether a FlattenObservation wrapper sits in the env's wrapper chain."""
    from gymnasium.wrappers import FlattenObservation

    e = env
    while isinstance(e, gymnasium.Wrapper):
        if isinstance(e, FlattenObservation):
            return True
        e = e.env
    return False


def _one_observation(env: Any) -> Callable[[], np.ndarray] | None:
    """The env's observation of its current physics, as one flat float array, or None when
    the env has no such method gpslab knows."""
    inner = env.unwrapped
    dm = getattr(inner, "_env", None)
    if dm is not None and hasattr(dm, "task") and hasattr(dm, "physics"):  # shimmy dm_control
        from shimmy.utils.dm_env import dm_obs2gym_obs

        space, flat = inner.observation_space, _flattened(env)

        def dm_obs() -> np.ndarray:
            obs = dm_obs2gym_obs(dm.task.get_observation(dm.physics))
            if flat:
                return np.asarray(gymnasium.spaces.flatten(space, obs), dtype=float)
            if isinstance(obs, dict):
                raise ValueError("a dm_control env's dict observation needs env=dm_control's "
                                 "FlattenObservation for a network to act on it")
            return np.asarray(obs, dtype=float).reshape(-1)

        return dm_obs
    get = getattr(inner, "_get_obs", None)
    if callable(get):
        return lambda: np.asarray(get(), dtype=float).reshape(-1)
    return None


def env_observation(env: Any, sim: Any) -> Callable[[np.ndarray], np.ndarray] | None:
    """A batched ``observation(x (..., n)) -> obs (..., d)`` of the env ``env`` whose physics
    the adapter ``sim`` reads and writes (module docstring); None when the env has no
    observation method gpslab knows (MDGPS then says so when it needs one)."""
    one = _one_observation(env)
    if one is None:
        return None

    def observation(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        rows = x.reshape(-1, x.shape[-1])
        saved = sim.get_state()
        try:
            out = []
            for row in rows:
                sim.set_state(row)
                out.append(one())
        finally:
            sim.set_state(saved)
        return np.stack(out).reshape(x.shape[:-1] + (-1,))

    return observation
