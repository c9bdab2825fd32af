"""gpslab: optimal control and guided policy search on Gymnasium/MuJoCo environments.

Importing :mod:`gpslab` registers the project's Gymnasium environments (ids under the
``gpslab/`` namespace, :data:`ENV_IDS`); the modules behind them are imported only when an env
is made::

    import gymnasium, gpslab
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", horizon=137, max_torque=5.0)

``gymnasium.make("gpslab:gpslab/Pendulum-energy-v0")`` imports gpslab itself first (Gymnasium's
``module:id`` form; Gymnasium 1.x loads no plugins and imports no namespace by itself).

Package map (the repository keeps the design card's top-level folders)::

    gpslab.envs     <- envs/      environments and their task costs
    gpslab.algos    <- algos/     LQR family, iLQR/DDP, planners, MDGPS, baselines
    gpslab.scripts  <- scripts/   command-line entry points (gps-train, benchmarks)
    gpslab.configs  <- configs/   Hydra YAML shipped as package data
    gpslab.policies <- gpslab/policies/   trained policy files shipped as package data, by name

The core lives at the namespace root and imports neither ``gpslab.algos`` nor ``gpslab.envs``
(tests/test_layers.py checks it): :mod:`gpslab.simulator` (the simulator protocol and
finite-difference derivatives), :mod:`gpslab.adapters` (simulators for envs gpslab did not
write), :mod:`gpslab.lq`, :mod:`gpslab.backward`, :mod:`gpslab.sampling`, :mod:`gpslab.costs`,
:mod:`gpslab.cost_terms` (costs written as terms on a MuJoCo model's names, with
:mod:`gpslab.cost_spec` and :mod:`gpslab.kinematics`),
:mod:`gpslab.state_feedback` (SB3's ``predict`` for state-feedback policies),
:mod:`gpslab.serialization` (pickle-free policy/checkpoint files), :mod:`gpslab.logger` and
:mod:`gpslab.validation` (argument checks shared by every boundary) and
:mod:`gpslab.policies` (the shipped policy files, by name; loading one with the class its header
names is :func:`gpslab.algos.load_policy`, above the algorithms).
"""

import gymnasium

__version__ = "0.1.0"

__all__ = ["ENV_IDS", "__version__", "register_envs"]

#: Gymnasium id -> entry point ("module:class") of every env in :mod:`gpslab.envs`. Strings, so
#: that registering them imports no env module (Gymnasium imports one when its id is made).
ENV_IDS = {
    "gpslab/Pendulum-track-state-v0": "gpslab.envs.pendulum:PendulumTrackStateEnv",
    "gpslab/Pendulum-energy-v0": "gpslab.envs.pendulum:PendulumEnergyEnv",
    "gpslab/Pendulum-custom-behavior-v0": "gpslab.envs.pendulum:PendulumCustomBehaviorEnv",
    "gpslab/SUPERball-MJCF-v0": "gpslab.envs.superball:SuperballEnv",
    # SUPERball whose actions are corrections to the scripted gait (a residual-policy baseline)
    "gpslab/SUPERball-gait-residual-v0": "gpslab.envs.superball.residual:SuperballGaitResidualEnv",
    "gpslab/MJCF-v0": "gpslab.envs.mjcf:MjcfEnv",  # any MuJoCo model file (env=mjcf)
}


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` with Gymnasium (idempotent: ids already in the
    registry are left as they are)."""
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            # Episode length is the env's own horizon kwarg, so no TimeLimit wrapper is added.
            gymnasium.register(id=env_id, entry_point=entry_point)


register_envs()
