"""``gps-train``: run one experiment (or a Hydra multirun sweep) and write its outputs.

Usage::

    gps-train                                   # experiment 2: final-cost swing-up, N = 137
    gps-train experiment=track_state            # any file of configs/experiment/
    gps-train experiment=track_state algo.horizon=300 env.kwargs.max_torque=8
    gps-train -m experiment=track_state_final algo.horizon=78,137,179   # parallel sweep
    gps-train --cfg job                         # print the composed config and exit
    gps-train experiment=pendulum_v1 algo=mpc mode=eval eval.episodes=10   # MPC, planning online
    gps-train mode=eval eval.policy=outputs/.../policy.safetensors eval.episodes=10
    gps-train experiment=superball mode=eval eval.policy=superball_mdgps   # a shipped policy

Each run writes to its Hydra run folder (``outputs/<experiment>/<time>/``): the saved policy
(``policy.safetensors``, pickle-free), ``progress.csv`` and TensorBoard logs, ``summary.json``
(final cost, final state error, iterations, env steps, wall time), phase/control/cost plots
for pendulum tasks and, with ``output.video=true``, an mp4 of the closed-loop rollout.
A multirun also writes ``summary.csv`` (one row per job) in the sweep folder.

``eval.policy`` is a policy file, or the name of a policy shipped inside the package
(:mod:`gpslab.policies`, e.g. ``superball_mdgps``: found in the installed package, so it works
after ``pip install gpslab`` without a clone). A file of that path wins over a shipped name; a
value that is neither is refused with the shipped names listed.

iLQR and MDGPS runs write ``checkpoint.safetensors`` after every iteration, PPO runs
``checkpoint.zip`` every ``algo.checkpoint_freq`` env steps (atomically: temp file, fsync,
rename); ``gps-train resume=<run dir>`` continues a killed run in its folder with its saved
configuration, from the last completed iteration (from the start when it was killed before
its first checkpoint).

The script is thin and knows no algorithm by name: compose config -> make the env ->
``get_algorithm(cfg.algo.name).from_config(cfg, env, run_dir=...)`` (or ``resume_from_config``)
-> ``learn`` with the reports' learning curves -> the reports the experiment names
(:mod:`gpslab.reports`) -> save. Every value is checked before any work starts.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

import gpslab.policies
from gpslab.algos.config import ConfigError, algo_settings, make_env
from gpslab.serialization import policy_path, write_text

log = logging.getLogger("gps-train")

#: the resolved configuration of a run, in its folder (``resume=`` reads it back)
RUN_CONFIG = "run_config.yaml"


def _checked(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` with a ``ValueError`` or ``TypeError`` turned into a
    :class:`ConfigError` (one line naming the key)."""
    try:
        return fn(*args, **kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None


def _prepare(cfg: DictConfig):
    """The algorithm class and the report classes of ``cfg``, every value checked before
    any env or planner work."""
    from gpslab.algos.registry import get_algorithm
    from gpslab.reports import reports_for

    if cfg.get("mode", "train") not in ("train", "eval"):
        raise ConfigError(f"mode must be 'train' or 'eval', got {cfg.get('mode')!r}")
    for key in ("seed", "verbose"):
        if isinstance(cfg.get(key), bool) or not isinstance(cfg.get(key), int):
            raise ConfigError(f"{key} must be an integer, got {cfg.get(key)!r}")
    algo_cls = _checked(get_algorithm, cfg.algo.get("name"))
    algo_settings(cfg, algo_cls)  # the settings, checked
    return algo_cls, _checked(reports_for, cfg)


def _build(cfg: DictConfig, algo_cls, env, run_dir: Path):
    """The algorithm: a saved policy (``mode=eval eval.policy=...``), a resumed run's
    checkpoint (``resume=``), or a new one from the config."""
    from gpslab.serialization import PolicyFileError

    policy = cfg.get("eval", {}).get("policy") if cfg.get("mode") == "eval" else None
    if policy is not None:
        file = _policy_file(str(policy))
        try:
            return algo_cls.load(file, env=env)
        except ValueError as exc:  # a missing, foreign or mismatched file
            hint = ""
            if not Path(file).exists() and not ({"/"} & set(file)):
                hint = (f" (nor is it the name of a shipped policy: eval.policy=<name> takes one "
                        f"of {gpslab.policies.names()})")
            raise ConfigError(f"eval.policy: {exc}{hint}") from None
    resume = cfg.get("resume")
    if resume is not None and algo_cls.checkpoint_file is None:
        raise ConfigError(f"resume: algo.name={algo_cls.name!r} keeps no checkpoint (resume "
                          "works for the algorithms that do, e.g. ilqr, mdgps, ppo)")
    if resume is not None and (run_dir / algo_cls.checkpoint_file).is_file():
        try:
            algo = algo_cls.resume_from_config(cfg, env, run_dir)
        except (PolicyFileError, ValueError) as exc:
            raise ConfigError(f"resume={resume!s}: {exc}") from None
        p = algo.progress()
        log.info("resuming %s at %s of %s %s", run_dir, p["done"], p["total"] or "open", p["unit"])
        return algo
    if resume is not None:
        log.info("resume=%s: no %s there (the run was killed before its first one): starting it "
                 "from the beginning", run_dir, algo_cls.checkpoint_file)
    run_dir.mkdir(parents=True, exist_ok=True)
    if resume is None:  # a resumed run that starts again keeps its file
        write_text(run_dir / RUN_CONFIG, OmegaConf.to_yaml(cfg, resolve=True))
    return _checked(algo_cls.from_config, cfg, env, run_dir=run_dir)


def _policy_file(policy: str) -> str:
    """``eval.policy`` as the file to load (:func:`gpslab.policies.resolve`: an existing file
    as given, with or without its ``.safetensors`` suffix, else the shipped policy of that
    name); else as given, and the loader says that it does not exist."""
    try:
        file = gpslab.policies.resolve(policy)
    except ValueError:
        return policy
    return policy if file in (Path(policy), policy_path(policy)) else str(file)


def _callback(curves: dict[str, Any]):
    """The reports' learning curves as one ``learn`` callback (None without any)."""
    if len(curves) <= 1:
        return next(iter(curves.values()), None)
    from stable_baselines3.common.callbacks import BaseCallback, ConvertCallback

    return [c if isinstance(c, BaseCallback) else ConvertCallback(c) for c in curves.values()]


def run(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Run the experiment described by ``cfg``, writing outputs to ``run_dir``; return the summary.

    ``mode=eval`` evaluates instead of training: the policy file ``eval.policy`` (loaded with
    the configured env), or the configured algorithm as constructed (MPC plans online)."""
    from gpslab.reports import RunContext
    from gpslab.threads import threads_in_use

    run_dir = Path(run_dir)
    algo_cls, report_classes = _prepare(cfg)
    env = make_env(cfg)
    algo = _build(cfg, algo_cls, env, run_dir)
    # the env the algorithm works on (a planner may have re-made it with the horizon it chose)
    ctx = RunContext(cfg, getattr(algo, "env", None) or env, algo, run_dir)
    reports = [r(ctx) for r in report_classes]
    for r in reports:
        _checked(r.check)
    env_id = getattr(getattr(env, "spec", None), "id", None) or cfg.env.get("id")  # the env made
    summary: dict[str, Any] = {"experiment": cfg.get("name"), "env_id": env_id,
                               "algo": algo_cls.name, "seed": int(cfg.seed)}
    if cfg.get("mode") == "eval":
        summary.update(mode="eval", policy=cfg.get("eval", {}).get("policy"))
        t0 = time.perf_counter()
        # the episodes first: the algorithm's own figures (MPC's ms per step) are theirs
        episodes = {k: v for r in reports if r.always for k, v in r.evaluate().items()}
        summary.update(algo.summary())
        for r in reports:  # the experiment's measure
            if not r.always:
                summary.update(r.evaluate())
        summary.update(episodes, wall_time_s=round(time.perf_counter() - t0, 4))
    else:
        curves = {r.key: c for r in reports if (c := _checked(r.callback)) is not None}
        ctx.curves = curves
        t0 = time.perf_counter()
        algo.learn(progress_bar=bool(cfg.progress_bar), callback=_callback(curves))
        summary.update(algo.summary(), wall_time_s=round(time.perf_counter() - t0, 4),
                       threads=threads_in_use())  # torch/BLAS threads
        if cfg.output.save_policy:  # before the reports: a report that fails loses no training
            summary["policy_path"] = str(algo.save(run_dir / "policy.safetensors"))
        for r in reports:
            summary.update(r.after_training())
        # figures an algorithm has only once it has acted (MPC's planning time and
        # transitions per control step, over the reports' episodes)
        summary.update({k: v for k, v in algo.summary().items() if k not in summary})
        if cfg.output.save_policy:  # again: with what the reports' episodes added (MPC's stats)
            summary["policy_path"] = str(algo.save(run_dir / "policy.safetensors"))
    run_dir.mkdir(parents=True, exist_ok=True)
    write_text(run_dir / "summary.json", json.dumps(summary, indent=2))
    cost, p = summary.get("final_cost"), algo.progress()
    log.info("final cost %.6g after %s %s; outputs in %s", float("nan") if cost is None else cost,
             p["done"], p["unit"], run_dir)
    return summary


def resume_config(cfg: DictConfig) -> tuple[DictConfig, Path]:
    """``resume=<run dir>``: that run's own resolved configuration (``run_config.yaml``) and its
    folder, where the resumed run keeps writing; ``progress_bar`` and ``verbose`` come from the
    command line."""
    run_dir = Path(str(cfg.resume))
    path = run_dir / RUN_CONFIG
    if not path.is_file():
        raise ConfigError(f"resume={run_dir!s}: no {RUN_CONFIG} there (not a gps-train run "
                          f"folder, or the run was started before resume existed)")
    saved = OmegaConf.load(path)
    saved.resume = str(run_dir)
    saved.progress_bar, saved.verbose = cfg.progress_bar, cfg.verbose
    return saved, run_dir


@hydra.main(version_base="1.3", config_path="pkg://gpslab.configs", config_name="train")
def main(cfg: DictConfig) -> float:
    """Console entry point (``gps-train``); returns the final cost, or the summary value that
    ``objective`` names (for Hydra's sweepers: ``+tune=<file>`` runs Optuna on it)."""
    from hydra.core.hydra_config import HydraConfig

    from gpslab.threads import apply_thread_limits

    try:
        run_dir = HydraConfig.get().runtime.output_dir
        if cfg.get("resume") is not None:  # the run's own config, its thread count among them
            cfg, run_dir = resume_config(cfg)
        apply_thread_limits(cfg, error=ConfigError)  # before any work: sweep jobs share the cores
        objective = cfg.get("objective")
        if objective is not None and not isinstance(objective, str):
            raise ConfigError(f"objective must be a key of summary.json or null, got "
                              f"{objective!r}")
        summary = run(cfg, run_dir)
        if objective is not None:
            value = summary.get(objective)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                known = sorted(k for k, v in summary.items()
                               if isinstance(v, (int, float)) and not isinstance(v, bool))
                raise ConfigError(f"objective {objective!r} is not a number of this run's "
                                  f"summary.json (numbers there: {known})")
            return float(value)
    except ConfigError as exc:  # one line naming the key and value, no traceback
        print(f"gps-train: config error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    return summary["final_cost"]


if __name__ == "__main__":
    main()
