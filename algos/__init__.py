"""Algorithms of gpslab: the LQR family (``gpslab.algos.lqr``), iLQR/DDP, receding-horizon
iLQR (MPC), planners, MDGPS, PPO and SAC (stable-baselines3) as the direct-policy-search
baselines, and Distill (DAgger from a privileged teacher onto the robot's own sensors).

The algorithms and their settings are imported lazily (on first attribute access) so that
``import gpslab.algos`` stays cheap: it imports neither torch nor numba. ``SimulatorAdapter``,
``MujocoAdapter`` and ``RewardCost`` live in the core (:mod:`gpslab.adapters`) and are
re-exported here for convenience.
"""

from __future__ import annotations

__all__ = ["Distill", "DistillSettings", "ILQR", "ILQRDivergenceError", "ILQRSettings", "MDGPS",
           "MDGPSSettings", "MPC", "MPCSettings", "MujocoAdapter", "PPO", "PPOSettings",
           "RewardCost", "SAC", "SACSettings", "SimulatorAdapter", "load_policy"]

_LAZY = {
    "Distill": "gpslab.algos.distill",
    "DistillSettings": "gpslab.algos.distill_settings",
    "ILQR": "gpslab.algos.ilqr",
    "ILQRDivergenceError": "gpslab.algos.ilqr",
    "ILQRSettings": "gpslab.algos.ilqr_settings",
    "MDGPS": "gpslab.algos.mdgps.algorithm",
    "MDGPSSettings": "gpslab.algos.mdgps.settings",
    "MPC": "gpslab.algos.mpc",
    "MPCSettings": "gpslab.algos.mpc_settings",
    "PPO": "gpslab.algos.ppo",
    "PPOSettings": "gpslab.algos.ppo_settings",
    "SAC": "gpslab.algos.sac",
    "SACSettings": "gpslab.algos.sac_settings",
    "SimulatorAdapter": "gpslab.adapters",
    "MujocoAdapter": "gpslab.adapters",
    "RewardCost": "gpslab.adapters",
    "load_policy": "gpslab.algos.registry",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'gpslab.algos' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
