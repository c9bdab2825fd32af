"""Adapters: drive environments gpslab did not write through the simulator protocol.

* :class:`SimulatorAdapter` (and :class:`RewardCost`): any Gymnasium env, from user pieces
  (state get/set, a transition or the env's own step, a cost or a reward function);
* :class:`MujocoAdapter`: any env whose physics is MuJoCo (Gymnasium ``MujocoEnv``, dm_control,
  dm_control through shimmy), batched through ``mujoco.rollout`` on a private data pool;
* :func:`make_adapter` and :data:`ADAPTERS`: registered recipes (Gymnasium ``Pendulum-v1``,
  ``InvertedPendulum-v5``, dm_control ``pendulum/swingup``) that build an adapter with a
  smooth planning cost in one call, and that ``MPC.load`` uses to re-make an env.

``MujocoAdapter`` and the recipes are imported on first use (they import mujoco).
"""

from __future__ import annotations

from gpslab.adapters.simulator_adapter import RewardCost, SimulatorAdapter

__all__ = ["ADAPTERS", "MujocoAdapter", "RewardCost", "SimulatorAdapter", "is_mujoco_env",
           "make_adapter"]

_LAZY = {
    "MujocoAdapter": "gpslab.adapters.mujoco_adapter",
    "is_mujoco_env": "gpslab.adapters.mujoco_adapter",
    "ADAPTERS": "gpslab.adapters.recipes",
    "make_adapter": "gpslab.adapters.recipes",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'gpslab.adapters' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
