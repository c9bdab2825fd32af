"""From a ``gps-train`` configuration to the objects a run needs: the algorithm registry, the
settings record, the env, the initialisation (a planner's plan), the training conditions and a
policy-search algorithm's reset distribution. Every value is checked here, before any work
starts; a wrong key or value raises :class:`ConfigError` naming it."""

from __future__ import annotations

import importlib
import logging
import time
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("gps-train")

#: algorithm name in ``algo.name`` -> "module:Class". A registered class follows the
#: contract of :class:`gpslab.algos.base.BaseAlgorithm`: ``settings_class`` (the options of
#: ``algo.*``), the constructor ``Cls(env, settings=..., seed=, verbose=, log_dir=, **init)``,
#: ``learn(progress_bar=)``, ``save``, ``predict``, ``summary()`` and ``plot_data()``.
ALGORITHMS = {
    "ilqr": "gpslab.algos.ilqr:ILQR",
    "mdgps": "gpslab.algos.mdgps:MDGPS",
    "mpc": "gpslab.algos.mpc:MPC",
    "ppo": "gpslab.algos.ppo:PPO",
}

#: the light settings classes of the algorithms (no torch or numba import), for
#: :func:`drop_foreign_keys`
SETTINGS = {
    "ilqr": "gpslab.algos.ilqr_settings:ILQRSettings",
    "mdgps": "gpslab.algos.mdgps.settings:MDGPSSettings",
    "mpc": "gpslab.algos.mpc_settings:MPCSettings",
    "ppo": "gpslab.algos.ppo_settings:PPOSettings",
}

#: ``init.kind`` values that run a kinodynamic planner
PLANNER_KINDS = ("rrt", "sst")


class ConfigError(ValueError):
    """A configuration value or key is wrong; raised before any work starts."""


def _resolve(spec: str):
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


def build_settings(algo_cls, algo_cfg: dict[str, Any]):
    """``algo_cls.settings_class`` from the ``algo`` node (its ``name`` removed); a wrong key or
    value raises :class:`ConfigError` naming it, before any work starts."""
    try:
        return algo_cls.settings_class.from_dict(algo_cfg, where="algo.")
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None


def drop_foreign_keys(name: str, algo_cfg: dict[str, Any]) -> dict[str, Any]:
    """``algo_cfg`` without the keys that are options of another registered algorithm but not
    of ``name`` (logged): ``gps-train experiment=superball algo=ppo`` keeps the experiment's
    task (env, conditions, evaluation, shared options such as ``horizon``) and leaves its
    MDGPS options out. A key no algorithm knows still fails, naming it."""
    own = set(_resolve(SETTINGS[name]).field_names()) if name in SETTINGS else set(algo_cfg)
    foreign = set().union(*(_resolve(spec).field_names() for other, spec in SETTINGS.items()
                            if other != name)) - own
    dropped = sorted(k for k in algo_cfg if k in foreign)
    if dropped:
        log.info("algo=%s: the experiment's options %s belong to other algorithms and are not "
                 "used", name, ", ".join(f"algo.{k}" for k in dropped))
    return {k: v for k, v in algo_cfg.items() if k not in dropped}


def build_reset_options(cfg: DictConfig, env) -> list[dict[str, Any]] | None:
    """The reset distribution of the experiment's ``conditions`` for a policy-search
    algorithm: ``{resets: [options, ...]}`` as given, a list of states as ``{"state": x}``
    options (checked as :func:`build_conditions` checks them); None without ``conditions``
    (the env's own reset distribution, e.g. Gymnasium's ``Pendulum-v1``)."""
    raw = cfg.get("conditions")
    if raw is None:
        return None
    if isinstance(raw, DictConfig) and "resets" in raw:
        build_conditions(cfg, env)  # the same checks: every option resets the env
        return [dict(o) for o in OmegaConf.to_container(raw.resets, resolve=True)]
    return [{"state": x.tolist()} for x in build_conditions(cfg, env)]


def make_env(cfg: DictConfig, **overrides):
    """``gymnasium.make(cfg.env.id, **cfg.env.kwargs, **overrides)``; bad values raise ValueError."""
    import gymnasium

    import gpslab  # noqa: F401  (registers the env ids)

    kwargs = OmegaConf.to_container(cfg.env.get("kwargs", {}), resolve=True) or {}
    kwargs.update(overrides)
    if cfg.env.id not in gymnasium.registry:
        raise ConfigError(f"env.id {cfg.env.id!r} is not a registered Gymnasium id")
    try:
        return gymnasium.make(cfg.env.id, **kwargs)
    except (TypeError, ValueError) as exc:  # an unknown kwarg or a bad value
        # Gymnasium appends "was raised from the environment creator ... with kwargs (...)"
        msg = str(exc).split(" was raised from the environment creator")[0]
        key = next((k for k in sorted(kwargs, key=len, reverse=True) if msg.startswith(f"{k} ")),
                   None)
        where = f"env.kwargs.{key}" if key else "env.kwargs"
        raise ConfigError(f"{where} rejected by {cfg.env.id}: {msg}") from None


def build_init(cfg: DictConfig, env) -> tuple[dict[str, Any], int | None]:
    """Translate the ``init`` config group into the algorithm's ``init``/``init_value`` kwargs.

    ``zeros`` and ``constant`` are control sequences; ``rrt``/``sst`` run a kinodynamic planner
    (:func:`gpslab.algos.planners.plan`) from the env's reset state, seeded by ``cfg.seed``.
    Returns the kwargs and the horizon the plan imposes (None for control sequences): with
    ``init.horizon: null`` the planner chooses N, as in thesis 3.5.3.
    """
    init = OmegaConf.to_container(cfg.init, resolve=True)
    kind = init.pop("kind", None)
    if kind == "zeros":
        return {"init": "zeros"}, None
    if kind == "constant":
        value = init.pop("value", None)
        return ({"init": "constant"} if value is None
                else {"init": "constant", "init_value": value}), None
    if kind in PLANNER_KINDS:
        from gpslab.algos.planners import plan
        from gpslab.algos.planners.settings import make_settings

        try:
            settings = make_settings(kind, init)
        except ValueError as exc:
            raise ConfigError(f"init: {exc}") from None
        env.reset(seed=int(cfg.seed))
        t0 = time.perf_counter()
        traj = plan(env, planner=kind, seed=int(cfg.seed), settings=settings)
        traj.info["planning_time_s"] = round(time.perf_counter() - t0, 4)
        log.info("%s planner: %d steps in %.2f s", kind.upper(), traj.horizon,
                 traj.info["planning_time_s"])
        return {"init": traj}, traj.horizon
    raise ConfigError(f"init.kind must be one of ['zeros', 'constant', 'rrt', 'sst'], got {kind!r}")


def build_conditions(cfg: DictConfig, env) -> np.ndarray:
    """The training conditions (C, n) of an experiment's top-level ``conditions``: a list of
    initial states, or ``{resets: [options, ...]}``: the states of ``env.reset(seed=seed,
    options=options)`` (e.g. SUPERball's resting faces, ``{face: 2}``)."""
    raw = cfg.get("conditions")
    if raw is None:
        raise ConfigError("conditions must be given for algo=mdgps (a list of initial states)")
    if isinstance(raw, DictConfig):
        resets = raw.get("resets")
        if set(raw.keys()) != {"resets"} or not resets:
            raise ConfigError(f"conditions must be a list of states or {{resets: [reset "
                              f"options, ...]}}, got keys {sorted(raw.keys())}")
        states = []
        for i, opt in enumerate(OmegaConf.to_container(resets, resolve=True)):
            try:
                _, info = env.reset(seed=int(cfg.seed), options=opt)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"conditions.resets[{i}]: {exc}") from None
            states.append(info["state"] if "state" in info else env.unwrapped.get_state())
        raw = states
    try:
        x0s = np.asarray(raw if isinstance(raw, list) else
                         OmegaConf.to_container(raw, resolve=True), dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"conditions must be a list of states (numbers): {exc}") from None
    from gpslab.simulator import as_simulator

    n = int(as_simulator(env).state_dim)  # through its adapter for an env gpslab did not write
    if x0s.ndim != 2 or x0s.shape[1] != n or not np.all(np.isfinite(x0s)):
        raise ConfigError(f"conditions must be a list of finite states of length {n}, got "
                          f"shape {x0s.shape}")
    return x0s
