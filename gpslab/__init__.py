"""gpslab: optimal control and guided policy search on Gymnasium/MuJoCo environments.

Importing :mod:`gpslab` registers the project's Gymnasium environments (ids under the
``gpslab/`` namespace); the modules behind them are imported only when an env is made.

Package map (the repository keeps the design card's top-level folders)::

    gpslab.envs     <- envs/      environments and their task costs
    gpslab.algos    <- algos/     LQR family, iLQR/DDP, planners, (MDGPS, baselines)
    gpslab.scripts  <- scripts/   command-line entry points (gps-train, benchmarks)
    gpslab.configs  <- configs/   Hydra YAML shipped as package data

Shared plumbing lives at the namespace root, one small module each:
:mod:`gpslab.simulator` (the simulator protocol and finite-difference derivatives),
:mod:`gpslab.costs` (trajectory cost objects), :mod:`gpslab.serialization` (pickle-free
policy/checkpoint files), :mod:`gpslab.logger` (logger setup) and :mod:`gpslab.validation`
(argument checks shared by every boundary).
"""

from gpslab.envs import register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["__version__", "register_envs"]
