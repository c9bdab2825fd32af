"""``gps-train``: run one experiment (or a Hydra multirun sweep) and write its outputs.

Usage::

    gps-train                                   # experiment 2: final-cost swing-up, N = 137
    gps-train experiment=track_state            # any file of configs/experiment/
    gps-train experiment=track_state algo.horizon=300 env.kwargs.max_torque=8
    gps-train -m experiment=track_state_final algo.horizon=78,137,179   # parallel sweep
    gps-train --cfg job                         # print the composed config and exit
    gps-train experiment=mpc_track_state        # receding-horizon iLQR, evaluated (mode=eval)
    gps-train mode=eval eval.policy=outputs/.../policy.safetensors eval.episodes=10

Each run writes to its Hydra run folder (``outputs/<experiment>/<time>/``): the saved policy
(``policy.safetensors``, pickle-free), ``progress.csv`` and TensorBoard logs, ``summary.json``
(final cost, final state error, iterations, env steps, wall time), phase/control/cost plots
for pendulum tasks and, with ``output.video=true``, an mp4 of the closed-loop rollout.
A multirun also writes ``summary.csv`` (one row per job) in the sweep folder.

iLQR and MDGPS runs write ``checkpoint.safetensors`` after every iteration, PPO runs
``checkpoint.zip`` every ``algo.checkpoint_freq`` env steps (atomically: temp file, fsync,
rename); ``gps-train resume=<run dir>`` continues a killed run in its folder with its saved
configuration, from the last completed iteration (from the start when it was killed before
its first checkpoint).

The script is thin: compose config -> make env -> build initialisation -> construct the
algorithm -> ``learn`` -> save and plot. Every value is checked before any work starts.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from gpslab.scripts.build import (  # noqa: F401  (ALGORITHMS, SETTINGS, _resolve: the CLI's API)
    ALGORITHMS,
    PLANNER_KINDS,
    SETTINGS,
    ConfigError,
    _resolve,
    build_conditions,
    build_init,
    build_reset_options,
    build_settings,
    drop_foreign_keys,
    make_env,
)
from gpslab.serialization import write_text

log = logging.getLogger("gps-train")

#: the resolved configuration of a run, in its folder (``resume=`` reads it back)
RUN_CONFIG = "run_config.yaml"

#: the training checkpoint of a run of each resumable algorithm, in its folder
CHECKPOINTS = {"ilqr": "checkpoint.safetensors", "mdgps": "checkpoint.safetensors",
               "ppo": "checkpoint.zip"}

def task_metrics(env, x: np.ndarray, u: np.ndarray) -> dict[str, float]:
    """The env's own ``trajectory_metrics(x, u)`` (final state error, behaviour scores), if any."""
    fn = getattr(env.unwrapped, "trajectory_metrics", None)
    return dict(fn(np.asarray(x), np.asarray(u))) if fn is not None else {}


def closed_loop_rollout(env, policy, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``policy`` in ``env`` from its reset state (:func:`gpslab.scripts.evaluation.run_episode`):
    the simulator states, the controls and the return."""
    from gpslab.scripts.evaluation import run_episode

    ep = run_episode(env, policy, seed=seed)
    return ep.x, ep.u, ep.ret


def _energy_passive(env, x_final: np.ndarray, run_dir: Path, plots: bool,
                    max_seconds: float = 20.0) -> dict[str, Any]:
    """After the energy task (3.5.4): let the pendulum swing with zero torque for one period of
    the orbit it is on (capped at ``max_seconds``: near the goal energy the period grows without
    bound) and report its closest approach to upright."""
    sim = env.unwrapped
    energy = float(sim.physics.energy(np.asarray(x_final)[None])[0])
    period = sim.orbit_period(energy)
    steps = int(np.ceil(min(period, max_seconds) / sim.dt))
    from gpslab.sampling import open_loop

    xs = open_loop(sim, np.asarray(x_final, dtype=float), np.zeros((steps, sim.action_dim))).x[0, 0]
    d = np.abs(sim.state_difference(xs, np.broadcast_to(sim.goal, xs.shape)))
    i = int(np.argmin(d[:, 0]))
    res = {"orbit_period_s": period, "passive_steps": steps,
           "passive_min_angle_error": float(d[i, 0]), "passive_velocity_at_min": float(d[i, 1]),
           "passive_time_to_min_s": float(i * sim.dt),
           "reaches_upright_within_period": bool(d[i, 0] < 0.05)}
    if plots:
        from gpslab.plots import phase_plot

        phase_plot(xs, start=xs[0], goal=sim.goal, path=run_dir / "passive_phase.png",
                   extra=[(sim.goal_manifold(), "goal energy")],
                   title=f"passive swing for one period ({period:.2f} s)", label="passive (u = 0)")
    return res


ANALYSES = {"energy_passive": _energy_passive}


def _mdgps_curve(cfg: DictConfig, run_dir: Path):
    """The per-iteration evaluation callback of an MDGPS experiment: held-out success
    (``evaluation`` node, the pendulum) or rolling speed (``rolling`` node, SUPERball)."""
    try:
        if cfg.get("rolling") is not None:
            from gpslab.scripts.superball_report import RollingCurve, RollingEvaluation

            ev = RollingEvaluation.from_dict(OmegaConf.to_container(cfg.rolling, resolve=True))
            return RollingCurve(make_env(cfg), ev, best_path=run_dir / "best_policy.safetensors")
        if cfg.get("evaluation") is not None:
            from gpslab.scripts.evaluation import Evaluation, LearningCurve

            ev = Evaluation.from_dict(OmegaConf.to_container(cfg.evaluation, resolve=True))
            return LearningCurve(make_env(cfg), ev, best_path=run_dir / "best_policy.safetensors")
        if cfg.get("returns") is not None:  # an env gpslab did not write: episode returns
            from gpslab.scripts.ppo_report import MetricCurve, task_metric

            return MetricCurve(task_metric(cfg, lambda **kw: make_env(cfg, **kw))[1])
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None
    return None


def _ppo_curve(cfg: DictConfig, algo, run_dir: Path):
    """PPO's learning curve (:class:`gpslab.scripts.ppo_report.PPOCurve`) every
    ``algo.eval_freq`` env steps on the experiment's measure; None when it has none. On
    SUPERball the best policy so far is kept (``best_policy.zip``), as for MDGPS."""
    from gpslab.scripts.ppo_report import PPOCurve, task_metric

    try:
        found = task_metric(cfg, lambda **kw: make_env(cfg, **kw))
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None
    if found is None:
        return None
    key, metric = found
    best = {}
    if key == "eval_speed":  # the slowest belt face's speed, 0 if a face does not roll
        best = {"best_path": run_dir / "best_policy.zip",
                "score": lambda r: r["eval_speed_min"] if r["eval_flops_min"] > 0 else 0.0}
    return PPOCurve(algo, metric, int(algo.settings.eval_freq), **best)


def evaluate_episodes(cfg: DictConfig, env, algo, run_dir: Path) -> dict[str, Any]:
    """``mode=eval``: ``eval.episodes`` closed-loop episodes of ``algo`` (no training), reset
    with seeds ``seed, seed + 1, ...``; writes and returns ``summary.json`` (returns, their
    mean / median / std, the algorithm's own figures, e.g. MPC's ms per control step)."""
    episodes = cfg.get("eval", {}).get("episodes", 1)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"eval.episodes must be an integer >= 1, got {episodes!r}")
    t0 = time.perf_counter()
    returns = [closed_loop_rollout(env, algo, int(cfg.seed) + i)[2] for i in range(episodes)]
    r = np.asarray(returns)
    summary: dict[str, Any] = {"experiment": cfg.get("name"), "env_id": cfg.env.id,
                               "algo": cfg.algo.get("name"), "mode": "eval", "seed": int(cfg.seed),
                               "policy": cfg.get("eval", {}).get("policy")}
    summary.update(algo.summary())
    if cfg.get("rolling") is not None:  # SUPERball: the rolling evaluation of the policy alone
        from gpslab.scripts.superball_report import RollingEvaluation, rolling_evaluation, summarize

        rows = rolling_evaluation(lambda **kw: make_env(cfg, **kw), algo,
                                  RollingEvaluation.from_dict(
                                      OmegaConf.to_container(cfg.rolling, resolve=True)))
        summary.update(summarize(rows), rolling=rows)
        from gpslab.scripts.superball_report import markdown_table

        log.info("rolling evaluation, the policy alone:\n%s", markdown_table(rows))
    elif cfg.get("evaluation") is not None:  # held-out success, as after training
        from gpslab.scripts.evaluation import Evaluation, evaluate

        res = evaluate(env, algo, Evaluation.from_dict(
            OmegaConf.to_container(cfg.evaluation, resolve=True)))
        summary.update(held_out_success=res["success_rate"], held_out_successes=res["successes"],
                       held_out_starts=res["starts"], held_out_mean_cost=res["mean_cost"])
        log.info("held-out success of the policy alone: %d of %d", res["successes"],
                 res["starts"])
    elif cfg.get("returns") is not None:
        from gpslab.scripts.ppo_report import ReturnEvaluation, evaluate_returns

        res = evaluate_returns(env, algo, ReturnEvaluation.from_dict(
            OmegaConf.to_container(cfg.returns, resolve=True)))
        summary.update({f"held_out_{k}": v for k, v in res.items()})
    summary.update(episodes=episodes, returns=returns, return_mean=float(r.mean()),
                   return_median=float(np.median(r)), return_std=float(r.std()),
                   final_cost=float(-r.mean()), wall_time_s=round(time.perf_counter() - t0, 4))
    run_dir.mkdir(parents=True, exist_ok=True)
    write_text(run_dir / "summary.json", json.dumps(summary, indent=2))
    log.info("eval: return mean %.6g, median %.6g over %d episodes; outputs in %s",
             summary["return_mean"], summary["return_median"], episodes, run_dir)
    return summary


def run(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Run the experiment described by ``cfg``, writing outputs to ``run_dir``; return the summary.

    ``mode=eval`` evaluates instead of training: the policy file ``eval.policy`` (loaded with
    the configured env), or the configured algorithm as constructed (MPC plans online)."""
    run_dir = Path(run_dir)
    mode = cfg.get("mode", "train")
    if mode not in ("train", "eval"):
        raise ConfigError(f"mode must be 'train' or 'eval', got {mode!r}")
    algo_cfg = OmegaConf.to_container(cfg.algo, resolve=True)
    name = algo_cfg.pop("name", None)
    if name not in ALGORITHMS:
        raise ConfigError(f"algo.name must be one of {sorted(ALGORITHMS)}, got {name!r}")
    if cfg.get("analysis") is not None and cfg.analysis not in ANALYSES:
        raise ConfigError(f"analysis must be null or one of {sorted(ANALYSES)}, got {cfg.analysis!r}")
    for key in ("seed", "verbose"):
        if isinstance(cfg.get(key), bool) or not isinstance(cfg.get(key), int):
            raise ConfigError(f"{key} must be an integer, got {cfg.get(key)!r}")
    algo_cls = _resolve(ALGORITHMS[name])
    algo_cfg = drop_foreign_keys(name, algo_cfg)
    settings = build_settings(algo_cls, algo_cfg)  # checked before any env or planner work
    seed = int(cfg.seed)
    env = make_env(cfg)
    policy_path = cfg.get("eval", {}).get("policy") if mode == "eval" else None
    if policy_path is not None:
        try:
            algo = algo_cls.load(str(policy_path), env=env)
        except ValueError as exc:  # a missing, foreign or mismatched file
            raise ConfigError(f"eval.policy: {exc}") from None
        return evaluate_episodes(cfg, env, algo, run_dir)
    curve = None
    plan_file = run_dir / "plan.safetensors"  # a planner's plan, saved before training
    resume = cfg.get("resume")
    if resume is not None and name not in CHECKPOINTS:
        raise ConfigError(f"resume is supported for algo={', algo='.join(sorted(CHECKPOINTS))}, "
                          f"got algo.name={name!r}")
    if resume is not None and not (run_dir / CHECKPOINTS[name]).is_file():
        log.info("resume=%s: no %s there (the run was killed before its first one): starting it "
                 "from the beginning", run_dir, CHECKPOINTS[name])
        resume = None
    if name == "ppo":
        init_kwargs = {"reset_options": build_reset_options(cfg, env),
                       "checkpoint": run_dir / CHECKPOINTS[name]}
    elif name == "mdgps":
        init_kwargs = {"checkpoint": run_dir / CHECKPOINTS[name]}
        if resume is None:
            init_kwargs["conditions"] = build_conditions(cfg, env)
        curve = _mdgps_curve(cfg, run_dir)
    else:
        if resume is not None and cfg.init.get("kind") in PLANNER_KINDS:
            # the plan the run started from (deterministic, but it need not be made twice)
            init_kwargs, plan_horizon = _saved_plan(plan_file)
        else:
            init_kwargs, plan_horizon = build_init(cfg, env)
        if name == "ilqr":
            init_kwargs["checkpoint"] = run_dir / CHECKPOINTS[name]
        if "init_value" in init_kwargs:
            settings = build_settings(algo_cls, {**settings.to_dict(),
                                                 "init_value": init_kwargs.pop("init_value")})
        if plan_horizon is not None and plan_horizon != settings.horizon:
            # the planner chose N: the episode (and time-varying cost weights) follow it
            settings = settings.replace(horizon=plan_horizon)
            env = make_env(cfg, horizon=plan_horizon)
    run_dir.mkdir(parents=True, exist_ok=True)
    plan = init_kwargs.get("init")
    is_plan = hasattr(plan, "info") and hasattr(plan, "save")  # a planner's Trajectory
    if resume is not None:
        from gpslab.serialization import PolicyFileError

        try:
            algo = algo_cls.resume(run_dir / CHECKPOINTS[name], env=env,
                                   verbose=int(cfg.verbose), log_dir=str(run_dir))
        except (PolicyFileError, ValueError) as exc:
            raise ConfigError(f"resume={resume!s}: {exc}") from None
        log.info("resuming %s at %s", run_dir, _progress(name, algo))
    else:
        if cfg.get("resume") is None:  # a resumed run that starts again keeps its file
            write_text(run_dir / RUN_CONFIG, OmegaConf.to_yaml(cfg, resolve=True))
        if is_plan:  # before training: a resumed run starts from it again
            plan.save(plan_file)
        try:
            algo = algo_cls(env, settings=settings, seed=seed, verbose=int(cfg.verbose),
                            log_dir=str(run_dir), **init_kwargs)
        except ValueError as exc:  # a value only the env can judge (e.g. a condition's shape)
            raise ConfigError(str(exc)) from None
    if mode == "eval":
        return evaluate_episodes(cfg, env, algo, run_dir)
    if name == "ppo":
        curve = _ppo_curve(cfg, algo, run_dir)

    t0 = time.perf_counter()
    algo.learn(progress_bar=bool(cfg.progress_bar), callback=curve)
    wall = time.perf_counter() - t0

    summary: dict[str, Any] = {"experiment": cfg.get("name"), "env_id": cfg.env.id, "algo": name,
                               "seed": seed}
    summary.update(algo.summary())
    summary["wall_time_s"] = round(wall, 4)
    summary["threads"] = _resolve("gpslab.scripts.threads:threads_in_use")()  # torch/BLAS threads
    if name == "mdgps" and cfg.get("rolling") is not None:
        from gpslab.scripts.superball_report import superball_report

        summary.update(superball_report(cfg, lambda **kw: make_env(cfg, **kw), algo, curve,
                                        run_dir, bool(cfg.output.plots)))
    elif name == "ppo":
        from gpslab.scripts.ppo_report import ppo_report

        summary.update(ppo_report(cfg, lambda **kw: make_env(cfg, **kw), algo, curve, run_dir,
                                  bool(cfg.output.plots)))
    elif name == "mdgps":
        from gpslab.scripts.mdgps_report import mdgps_report

        summary.update(mdgps_report(cfg, env, algo, curve, run_dir, bool(cfg.output.plots)))
    data = algo.plot_data()
    if "x" in data:
        summary.update(task_metrics(env, data["x"], data["u"]))
    xs_cl, us_cl, ret = closed_loop_rollout(env, algo, seed)
    summary["closed_loop_cost"] = -ret
    summary.update({f"closed_loop_{k}": v for k, v in task_metrics(env, xs_cl, us_cl).items()})

    if is_plan:
        summary["plan_cost"] = float(env.unwrapped.cost.total(plan.x, plan.u))
        summary["planning_time_s"] = plan.info.get("planning_time_s")
        summary["plan_transitions"] = plan.info.get("transitions")
        summary["total_transitions"] = summary["env_steps"] + int(plan.info.get("transitions") or 0)
        summary["plan_path"] = str(plan_file)
    if cfg.output.save_policy:
        summary["policy_path"] = str(algo.save(run_dir / "policy.safetensors"))
    from gpslab.simulator import as_simulator

    sim = as_simulator(env)  # an env gpslab did not write: through its registered adapter
    if cfg.output.plots and sim.state_dim == 2 and "x" in data:
        from gpslab.plots import control_plot, cost_plot, phase_plot

        title = f"{cfg.get('name')}  N = {summary.get('horizon')}  J = {summary['final_cost']:.4g}"
        band = sim.behavior_region() if hasattr(sim, "behavior_region") else None
        extra = [(sim.goal_manifold(), "goal energy")] if hasattr(sim, "goal_manifold") else []
        phase_plot(data["x"], data.get("x_init"), goal=None if band else getattr(sim, "goal", None),
                   band=band, extra=extra, path=run_dir / "phase.png", title=title)
        control_plot(data["u"], data.get("u_init"), dt=sim.dt,
                     limits=(sim.action_low, sim.action_high), path=run_dir / "controls.png",
                     title=title)
        if data.get("costs"):
            cost_plot(data["costs"], path=run_dir / "cost.png", title=title)
    if cfg.get("analysis"):
        summary.update(ANALYSES[cfg.analysis](env, data["x"][-1], run_dir, bool(cfg.output.plots)))
    if cfg.output.video:
        from gpslab.envs.rendering import record_video

        venv = make_env(cfg, render_mode="rgb_array", horizon=int(summary.get("horizon")))
        summary["video_path"] = str(record_video(venv, algo, run_dir / "rollout.mp4", seed=seed,
                                                 steps=cfg.output.get("video_steps")))
    write_text(run_dir / "summary.json", json.dumps(summary, indent=2))
    log.info("final cost %.6g after %s iterations (%.2f s); outputs in %s",
             summary["final_cost"], summary.get("iterations"), wall, run_dir)
    return summary


def _saved_plan(path: Path) -> tuple[dict[str, Any], int]:
    """The ``init`` kwargs of a resumed planner-initialised run: the plan it saved before
    training (``plan.safetensors``), and its horizon."""
    from gpslab.serialization import PolicyFileError
    from gpslab.trajectory import Trajectory

    try:
        traj = Trajectory.load(path)
    except PolicyFileError as exc:
        raise ConfigError(f"resume: the run's plan does not load: {exc}") from None
    return {"init": traj}, traj.horizon


def _progress(name: str, algo) -> str:
    """How far a resumed run had come, for the log."""
    if name == "ppo":
        return f"{algo.num_timesteps} of {algo.settings.total_timesteps} env steps"
    if name == "mdgps":
        return f"iteration {algo.iteration_count} of {algo.settings.iterations}"
    return f"iteration {algo.n_iter} of at most {algo.settings.max_iter}"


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
    """Console entry point (``gps-train``); returns the final cost (for Hydra sweepers)."""
    from hydra.core.hydra_config import HydraConfig

    from gpslab.scripts.threads import apply_thread_limits

    try:
        run_dir = HydraConfig.get().runtime.output_dir
        if cfg.get("resume") is not None:  # the run's own config, its thread count among them
            cfg, run_dir = resume_config(cfg)
        apply_thread_limits(cfg, error=ConfigError)  # before any work: sweep jobs share the cores
        summary = run(cfg, run_dir)
    except ConfigError as exc:  # one line naming the key and value, no traceback
        print(f"gps-train: config error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    return summary["final_cost"]


if __name__ == "__main__":
    main()
