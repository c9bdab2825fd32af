"""Gymnasium environments of gpslab, registered under the ``gpslab/`` namespace.

``import gpslab`` registers them; the module behind an id is imported only when it is made::

    import gymnasium, gpslab
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", horizon=137, max_torque=5.0)

``gymnasium.make("gpslab.envs:gpslab/Pendulum-energy-v0")`` works without importing gpslab first.
"""

from __future__ import annotations

import gymnasium

__all__ = ["ENV_IDS", "register_envs"]

ENV_IDS = {
    "gpslab/Pendulum-track-state-v0": "gpslab.envs.pendulum:PendulumTrackStateEnv",
    "gpslab/Pendulum-energy-v0": "gpslab.envs.pendulum:PendulumEnergyEnv",
    "gpslab/Pendulum-custom-behavior-v0": "gpslab.envs.pendulum:PendulumCustomBehaviorEnv",
    "gpslab/SUPERball-MJCF-v0": "gpslab.envs.superball:SuperballEnv",
}


def register_envs() -> None:
    """Register every gpslab env id with Gymnasium (idempotent)."""
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            # Episode length is the env's own horizon kwarg, so no TimeLimit wrapper is added.
            gymnasium.register(id=env_id, entry_point=entry_point)


register_envs()
