"""Algorithms of gpslab: the LQR family (``gpslab.algos.lqr``), iLQR/DDP, receding-horizon
iLQR (MPC), planners, MDGPS, and PPO (stable-baselines3) as the direct-policy-search baseline.

``ILQR``, ``ILQRSettings``, ``ILQRDivergenceError``, ``MPC``, ``MPCSettings``,
``SimulatorAdapter``, ``MujocoAdapter`` and ``RewardCost`` are imported lazily
(on first attribute access) so that ``import gpslab.algos`` stays cheap and does not compile
numba kernels.
"""

from __future__ import annotations

__all__ = ["ILQR", "ILQRDivergenceError", "ILQRSettings", "MDGPS", "MDGPSSettings", "MPC",
           "MPCSettings", "MujocoAdapter", "PPO", "PPOSettings", "RewardCost", "SimulatorAdapter"]

_LAZY = {
    "ILQR": "gpslab.algos.ilqr",
    "ILQRDivergenceError": "gpslab.algos.ilqr",
    "ILQRSettings": "gpslab.algos.ilqr_settings",
    "MDGPS": "gpslab.algos.mdgps.algorithm",
    "MDGPSSettings": "gpslab.algos.mdgps.settings",
    "MPC": "gpslab.algos.mpc",
    "MPCSettings": "gpslab.algos.mpc_settings",
    "PPO": "gpslab.algos.ppo",
    "PPOSettings": "gpslab.algos.ppo_settings",
    "SimulatorAdapter": "gpslab.algos.adapters",
    "MujocoAdapter": "gpslab.algos.adapters",
    "RewardCost": "gpslab.algos.adapters",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'gpslab.algos' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
