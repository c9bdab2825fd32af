"""Gymnasium environments of gpslab, registered under the ``gpslab/`` namespace.

``import gpslab`` registers them (the table :data:`gpslab.ENV_IDS` of id -> entry-point
string, kept beside the package root so that registering imports no env module); the module
behind an id is imported only when it is made::

    import gymnasium, gpslab
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", horizon=137, max_torque=5.0)

``gymnasium.make("gpslab:gpslab/Pendulum-energy-v0")`` (or ``"gpslab.envs:..."``) works without
importing gpslab first. tests/test_layers.py checks that every entry point names a class here.
"""

from __future__ import annotations

from gpslab import ENV_IDS, register_envs

__all__ = ["ENV_IDS", "register_envs"]
