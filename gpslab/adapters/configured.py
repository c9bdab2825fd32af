"""Envs gpslab did not write, made from a few plain values (what ``gps-train env=...`` composes).

Three kinds, each giving a Gymnasium env that carries the simulator gpslab's algorithms plan on
(:class:`PlanningEnv`; :func:`gpslab.simulator.as_simulator` finds it through wrappers):

=============  =====================================================  ========================
kind           env                                                    simulator
=============  =====================================================  ========================
gymnasium      ``gymnasium.make(id, **kwargs)``                       registered recipe, or
                                                                      :class:`MujocoAdapter`
dm_control     shimmy's ``dm_control/<domain>-<task>-v0``, flattened  :class:`MujocoAdapter`
mjcf           ``gpslab/MJCF-v0`` of a model file (``xml``)           :class:`MujocoAdapter`
=============  =====================================================  ========================

The planning cost is ``cost`` (terms, :class:`gpslab.cost_terms.TermCost`, checked against the
model's names before any work) when given; else a registered recipe's smooth cost, else the
task's own reward (slow and often flat: see :mod:`gpslab.adapters.mujoco_adapter`). The env's
own reward still scores every episode; for ``mjcf`` the cost is the task, so the reward is
``-cost``.

Where the observation is not the state, the simulator gets the env's own observation of a state
(:func:`gpslab.adapters.observations.env_observation`), which MDGPS's network is trained on.
"""

from __future__ import annotations

from typing import Any

import gymnasium

__all__ = ["KINDS", "PlanningEnv", "make_planning_env"]

#: the env kinds of :func:`make_planning_env`
KINDS = ("gymnasium", "dm_control", "mjcf")
#: the registered id of the model-file env (:class:`gpslab.envs.mjcf.MjcfEnv`)
MJCF_ID = "gpslab/MJCF-v0"


class PlanningEnv(gymnasium.Wrapper):
    """A Gymnasium env together with the simulator algorithms plan on (``planning_simulator``).

    Everything a Gymnasium user does (reset with seeds and options, step, render, spec) is the
    wrapped env's; :func:`gpslab.simulator.as_simulator` returns ``planning_simulator``, whose
    state is the wrapped env's own physics (an adapter reads and writes the env's data).
    """

    def __init__(self, env: gymnasium.Env, simulator: Any):
        super().__init__(env)
        self.planning_simulator = simulator

    def __repr__(self) -> str:
        return f"PlanningEnv({self.env!r}, {self.planning_simulator!r})"


def _mujoco_adapter(env, cost, nthread: int):
    from gpslab.adapters.mujoco_adapter import MujocoAdapter, mujoco_model

    if cost is None:
        return MujocoAdapter(env, nthread=nthread)
    from gpslab.cost_terms import TermCost

    return MujocoAdapter(env, cost=TermCost.from_config(mujoco_model(env), cost), nthread=nthread)


def make_planning_env(kind: str, env_id: str | None = None, *, kwargs: dict | None = None,
                      cost: Any = None, xml: str | None = None, nthread: int = 0,
                      max_episode_steps: int | None = None) -> PlanningEnv:
    """The env of ``kind`` (see the module docstring) with its planning simulator.

    Parameters
    ----------
    kind : "gymnasium" | "dm_control" | "mjcf"
    env_id : the Gymnasium id (``gymnasium``; ``dm_control``: ``dm_control/<domain>-<task>-v0``);
        ignored for ``mjcf``.
    kwargs : the env's own keyword arguments (``gymnasium.make``; ``mjcf``: MjcfEnv's, e.g.
        ``control_period``, ``reset_noise_scale``, ``keyframe``).
    cost : cost terms (a list of mappings or ``{"terms": [...]}``) or None.
    xml : the model file of ``mjcf``.
    nthread : threads of the adapter's ``mujoco.rollout`` pool (0: the calling thread).
    max_episode_steps : episode length (Gymnasium's TimeLimit) for ``mjcf`` (default 1000)
        or to override a registered env's.
    """
    if kind not in KINDS:
        raise ValueError(f"env.kind must be one of {list(KINDS)}, got {kind!r}")
    kwargs = dict(kwargs or {})
    limit = {} if max_episode_steps is None else {"max_episode_steps": int(max_episode_steps)}
    if kind == "mjcf":
        import gpslab  # noqa: F401  (registers gpslab/MJCF-v0)

        if not xml:
            raise ValueError("env.xml must name the model file of env=mjcf")
        env = gymnasium.make(MJCF_ID, xml=str(xml), cost=cost, **kwargs,
                             **(limit or {"max_episode_steps": 1000}))
        from gpslab.adapters.mujoco_adapter import MujocoAdapter

        inner = env.unwrapped
        sim = (MujocoAdapter(env, cost=inner.cost, nthread=nthread) if inner.cost is not None
               else MujocoAdapter(env, reward=lambda x, u: 0.0 * x[:, 0], nthread=nthread))
        return PlanningEnv(env, sim)
    if not env_id:
        raise ValueError(f"env.id must name the env of env={kind}")
    if kind == "dm_control":
        import shimmy  # noqa: F401  (registers the dm_control/ ids)

        if not str(env_id).startswith("dm_control/"):
            raise ValueError(f"env.id of env=dm_control must be 'dm_control/<domain>-<task>-v0', "
                             f"got {env_id!r}")
    if env_id not in gymnasium.registry:
        near = sorted(k for k in gymnasium.registry if str(env_id).split("-")[0].lower()
                      in k.lower())[:8]
        raise ValueError(f"env.id {env_id!r} is not a registered Gymnasium id"
                         + (f" (similar: {near})" if near else ""))
    env = gymnasium.make(env_id, **kwargs, **limit)
    if kind == "dm_control":
        from gymnasium.wrappers import FlattenObservation

        env = FlattenObservation(env)
    from gpslab.adapters.mujoco_adapter import is_mujoco_env
    from gpslab.adapters.recipes import ADAPTERS

    if cost is None and env_id in ADAPTERS:
        sim = ADAPTERS[env_id].build(env)
        sim.adapter_id = env_id
        return PlanningEnv(env, sim)
    if not is_mujoco_env(env):
        raise ValueError(f"env {env_id!r} is not a MuJoCo env and has no registered adapter "
                         f"({sorted(ADAPTERS)}); cost terms need a MuJoCo model")
    sim = _mujoco_adapter(env, cost, nthread)
    if not getattr(sim, "observation_is_state", False) and \
            not callable(getattr(sim, "observation", None)):
        from gpslab.adapters.observations import env_observation

        fn = env_observation(env, sim)  # MDGPS's network trains on the env's observations
        if fn is not None:
            sim.observation = fn
    return PlanningEnv(env, sim)
