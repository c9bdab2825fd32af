"""From a composed ``gps-train`` configuration to the objects a run needs: the settings
record, the env, the initialisation (a planner's plan), the training conditions and a
policy-search algorithm's reset distribution. Every value is checked here, before any work
starts; a wrong key or value raises :class:`ConfigError` naming it.

An algorithm's :meth:`~gpslab.algos.base.BaseAlgorithm.from_config` is built from these
pieces: :func:`algo_settings` (its ``algo`` node as its settings class), the builders of the
``init`` and ``conditions`` nodes it reads, and :func:`construct` (the constructor call with
seed, verbosity and run folder).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("gps-train")

#: ``init.kind`` values that run a kinodynamic planner
PLANNER_KINDS = ("rrt", "sst")


class ConfigError(ValueError):
    """A configuration value or key is wrong; raised before any work starts."""


def build_settings(algo_cls, algo_cfg: dict[str, Any]):
    """``algo_cls.settings_class`` from the ``algo`` node (its ``name`` removed); a wrong key or
    value raises :class:`ConfigError` naming it, before any work starts."""
    try:
        return algo_cls.settings_class.from_dict(algo_cfg, where="algo.")
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None


def _settings_fields() -> dict[str, set[str]]:
    """Algorithm name -> its settings' field names, from the settings nodes registered with
    Hydra (``algo/<name>_settings``; no algorithm module is imported)."""
    from hydra.core.config_store import ConfigStore

    import gpslab.configs  # noqa: F401  (registers the settings nodes)

    out = {}
    for file, node in ConfigStore.instance().repo.get("algo", {}).items():
        if file.endswith("_settings.yaml"):
            fields = set(node.node.keys()) - {"name"}
            out[str(node.node.get("name", file.removesuffix("_settings.yaml")))] = fields
    return out


def drop_foreign_keys(algo_cls, algo_cfg: dict[str, Any]) -> dict[str, Any]:
    """``algo_cfg`` without the keys that are options of another registered algorithm but not
    of ``algo_cls`` (logged): ``gps-train experiment=superball algo=ppo`` keeps the
    experiment's task (env, conditions, evaluation, shared options such as ``horizon``) and
    leaves its MDGPS options out. A key no algorithm knows still fails, naming it."""
    name = algo_cls.name
    fields = _settings_fields()
    own = set(algo_cls.settings_class.field_names())
    foreign = set().union(*(f for other, f in fields.items() if other != name)) - own
    dropped = sorted(k for k in algo_cfg if k in foreign)
    if dropped:
        log.info("algo=%s: the experiment's options %s belong to other algorithms and are not "
                 "used", name, ", ".join(f"algo.{k}" for k in dropped))
    return {k: v for k, v in algo_cfg.items() if k not in dropped}


def algo_settings(cfg: DictConfig, algo_cls, **changes: Any):
    """The settings record of ``cfg.algo`` for ``algo_cls`` (its ``name`` and the options of
    other algorithms left out), with ``changes`` applied; :class:`ConfigError` naming a wrong
    key or value."""
    algo_cfg = OmegaConf.to_container(cfg.algo, resolve=True)
    algo_cfg.pop("name", None)
    algo_cfg = drop_foreign_keys(algo_cls, algo_cfg)
    algo_cfg.update(changes)
    return build_settings(algo_cls, algo_cfg)


def construct(algo_cls, env, settings, cfg: DictConfig, run_dir: str | Path | None,
              **init: Any):
    """``algo_cls(env, settings=..., seed=cfg.seed, verbose=cfg.verbose, log_dir=run_dir,
    checkpoint=run_dir / algo_cls.checkpoint_file, **init)``; a value only the env can judge
    (a condition's shape, say) becomes a :class:`ConfigError`."""
    if run_dir is not None and algo_cls.checkpoint_file is not None:
        init.setdefault("checkpoint", Path(run_dir) / algo_cls.checkpoint_file)
    try:
        return algo_cls(env, settings=settings, seed=int(cfg.seed), verbose=int(cfg.verbose),
                        log_dir=None if run_dir is None else str(run_dir), **init)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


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
    """The env of ``cfg.env``: ``gymnasium.make(cfg.env.id, **cfg.env.kwargs, **overrides)``,
    or, with ``env.kind`` (``gymnasium``, ``dm_control``, ``mjcf``: configs/env/<kind>.yaml), an
    env gpslab did not write together with the simulator its algorithms plan on and the
    ``env.cost`` terms (:func:`gpslab.adapters.configured.make_planning_env`). Bad values raise
    :class:`ConfigError` naming the key."""
    import gymnasium

    import gpslab  # noqa: F401  (registers the env ids)

    kwargs = OmegaConf.to_container(cfg.env.get("kwargs", {}), resolve=True) or {}
    kwargs.update(overrides)
    kind = cfg.env.get("kind")
    if kind is not None:
        return _planning_env(cfg, kind, kwargs)
    if cfg.env.id not in gymnasium.registry:
        raise ConfigError(f"env.id {cfg.env.id!r} is not a registered Gymnasium id")
    try:
        return gymnasium.make(cfg.env.id, **kwargs)
    except (TypeError, ValueError) as exc:  # an unknown kwarg or a bad value
        raise ConfigError(_kwarg_error(cfg.env.id, kwargs, exc)) from None


def _kwarg_error(env_id, kwargs: dict, exc: Exception) -> str:
    # Gymnasium appends "was raised from the environment creator ... with kwargs (...)"
    msg = str(exc).split(" was raised from the environment creator")[0]
    key = next((k for k in sorted(kwargs, key=len, reverse=True) if msg.startswith(f"{k} ")),
               None)
    return f"{f'env.kwargs.{key}' if key else 'env.kwargs'} rejected by {env_id}: {msg}"


def _planning_env(cfg: DictConfig, kind: str, kwargs: dict):
    """``env.kind`` set: :func:`gpslab.adapters.configured.make_planning_env` of the node."""
    from gpslab.adapters.configured import KINDS, make_planning_env

    node = OmegaConf.to_container(cfg.env, resolve=True)
    known = {"kind", "id", "kwargs", "cost", "xml", "nthread", "max_episode_steps"}
    extra = sorted(set(node) - known)
    if extra:
        raise ConfigError(f"env.{extra[0]} is not an option of env={kind} (options: "
                          f"{sorted(known)})")
    if kind not in KINDS:
        raise ConfigError(f"env.kind must be one of {list(KINDS)}, got {kind!r}")
    nthread = node.get("nthread", 0)
    if isinstance(nthread, bool) or not isinstance(nthread, int) or nthread < 0:
        raise ConfigError(f"env.nthread must be an integer >= 0, got {nthread!r}")
    steps = node.get("max_episode_steps")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        raise ConfigError(f"env.max_episode_steps must be an integer >= 1 or null, got {steps!r}")
    try:
        return make_planning_env(kind, node.get("id"), kwargs=kwargs, cost=node.get("cost"),
                                 xml=node.get("xml"), nthread=nthread, max_episode_steps=steps)
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        if " was raised from the environment creator" in msg:
            msg = _kwarg_error(node.get("id") or kind, kwargs, exc)
        raise ConfigError(msg if msg.startswith(("env.", "cost ")) else f"env: {msg}") from None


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
    initial states; ``{resets: [options, ...]}``: the states of ``env.reset(seed=seed,
    options=options)`` (e.g. SUPERball's resting faces, ``{face: 2}``); or an int C: the states
    of C draws of the env's own reset distribution, ``env.reset(seed=seed + c)`` for c < C (an
    env gpslab did not write, e.g. dm_control's random starts)."""
    from gpslab.simulator import as_simulator

    raw = cfg.get("conditions")
    if raw is None:
        raise ConfigError("conditions must be given for algo=mdgps (a list of initial states)")
    if isinstance(raw, int) and not isinstance(raw, bool):
        from gpslab.algos.mdgps.init import condition_states

        try:
            raw = condition_states(raw, env, as_simulator(env), int(cfg.seed)).tolist()
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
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
            states.append(info["state"] if "state" in info else as_simulator(env).get_state())
        raw = states
    try:
        x0s = np.asarray(raw if isinstance(raw, list) else
                         OmegaConf.to_container(raw, resolve=True), dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"conditions must be a list of states (numbers): {exc}") from None
    n = int(as_simulator(env).state_dim)  # through its adapter for an env gpslab did not write
    if x0s.ndim != 2 or x0s.shape[1] != n or not np.all(np.isfinite(x0s)):
        raise ConfigError(f"conditions must be a list of finite states of length {n}, got "
                          f"shape {x0s.shape}")
    return x0s


#: the file a planner-initialised run keeps its plan in, in its run folder
PLAN_FILE = "plan.safetensors"


def trajectory_init(cfg: DictConfig, env, settings, algo_cls, run_dir: str | Path | None = None,
                    *, saved_plan: bool = False):
    """The ``init`` node of a trajectory optimiser (iLQR, MPC): ``(init kwargs, settings, env)``.

    ``init.kind: constant`` folds ``init.value`` into the settings' ``init_value``; a
    planner's plan (``rrt``/``sst``, :func:`build_init`) sets the horizon when it chose it, and
    the env is re-made with that horizon (its time-varying cost weights follow N). The plan is
    saved to ``run_dir / PLAN_FILE`` before training; with ``saved_plan`` (a resumed run) that
    file is read back instead of planning again (deterministic, but it need not be made twice).
    """
    plan_file = None if run_dir is None else Path(run_dir) / PLAN_FILE
    kind = (cfg.get("init") or {}).get("kind")
    if saved_plan and kind in PLANNER_KINDS and plan_file is not None:
        init_kwargs, plan_horizon = _saved_plan(plan_file)
    else:
        init_kwargs, plan_horizon = build_init(cfg, env)
        plan = init_kwargs.get("init")
        if plan_file is not None and hasattr(plan, "info") and hasattr(plan, "save"):
            plan_file.parent.mkdir(parents=True, exist_ok=True)
            plan.save(plan_file)  # before training: a resumed run starts from it again
            plan.info["plan_path"] = str(plan_file)
    if "init_value" in init_kwargs:
        settings = build_settings(algo_cls, {**settings.to_dict(),
                                             "init_value": init_kwargs.pop("init_value")})
    if plan_horizon is not None and plan_horizon != getattr(settings, "horizon", plan_horizon):
        settings = settings.replace(horizon=plan_horizon)
        env = make_env(cfg, horizon=plan_horizon)
    return init_kwargs, settings, env


def _saved_plan(path: Path) -> tuple[dict[str, Any], int]:
    """The ``init`` kwargs of a resumed planner-initialised run: the plan it saved before
    training, and its horizon."""
    from gpslab.serialization import PolicyFileError
    from gpslab.trajectory import Trajectory

    if not path.is_file():
        raise ConfigError(f"the run's plan {str(path)!r} is missing (it is written before "
                          "training; without it the resumed run would not be the same)")
    try:
        traj = Trajectory.load(path)
    except PolicyFileError as exc:
        raise ConfigError(f"the run's plan does not load: {exc}") from None
    traj.info["plan_path"] = str(path)
    return {"init": traj}, traj.horizon
