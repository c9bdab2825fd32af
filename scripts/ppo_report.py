"""PPO in ``gps-train``: the task's quality measured while PPO trains, and what a run writes.

The measure is the one the GPS experiments report, chosen by the experiment's node:

- ``evaluation`` (the pendulum swing-up): held-out success, the policy alone through
  ``predict`` from held-out starts (:func:`gpslab.scripts.evaluation.evaluate`);
- ``rolling`` (SUPERball): mean speed along the heading from every belt face for
  ``rolling.curve_seconds`` (:func:`gpslab.scripts.superball_report.belt_speeds`), and after
  training the full rolling evaluation;
- ``returns`` (an env gpslab did not write, e.g. Gymnasium's ``Pendulum-v1``): the mean
  episode return of ``returns.episodes`` episodes reset with seeds ``seed, seed + 1, ...``
  (:class:`ReturnEvaluation`; never the seeds training used).

:class:`PPOCurve` evaluates every ``algo.eval_freq`` env steps (and before the first and after
the last update) on a separate env, so these episodes are not training steps. :func:`ppo_report`
writes ``learning_curve.csv`` / ``.png`` and the final measure into ``summary.json``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.settings import Settings, check_int

__all__ = ["MetricCurve", "PPOCurve", "ReturnEvaluation", "curve_row", "evaluate_returns", "ppo_report",
           "task_metric"]


@dataclass(frozen=True)
class ReturnEvaluation(Settings):
    """An experiment's ``returns`` node: ``episodes`` closed-loop episodes of the policy alone,
    reset with seeds ``seed``, ``seed + 1``, ... (held out: the training envs get other seeds)."""

    episodes: Any = 20
    seed: Any = 20261215

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "episodes", check_int("returns.episodes", self.episodes, 1))
        object.__setattr__(self, "seed", check_int("returns.seed", self.seed, 0))


def evaluate_returns(env, model, ev: ReturnEvaluation) -> dict[str, Any]:
    """Mean, median, std and the list of episode returns of ``model`` (SB3 ``predict``)."""
    from gpslab.scripts.evaluation import run_episode

    rets = np.array([run_episode(env, model, seed=ev.seed + i).ret for i in range(ev.episodes)])
    return {"return_mean": float(rets.mean()), "return_median": float(np.median(rets)),
            "return_std": float(rets.std()), "returns": rets.tolist()}


def _predict_controls(model, sim) -> Callable[[np.ndarray, int], np.ndarray]:
    """A batched state-feedback function ``(x (B, n), t) -> controls (B, m)`` of a policy that
    acts on the env's observations (``sim.observation(x)``) through ``predict``."""
    def act(x: np.ndarray, t: int) -> np.ndarray:
        a, _ = model.predict(sim.observation(x), deterministic=True)
        return sim.action_to_control(np.asarray(a, dtype=float))
    return act


def task_metric(cfg, make_env) -> tuple[str, Callable[[Any], dict[str, Any]]] | None:
    """``(key, metric)``: ``metric(model)`` measures the policy as the experiment's node says
    (see the module docstring); ``key`` names the field that is the headline number."""
    from omegaconf import OmegaConf

    def node(name):
        raw = cfg.get(name)
        return None if raw is None else OmegaConf.to_container(raw, resolve=True)

    if node("rolling") is not None:
        from gpslab.scripts.superball_report import RollingEvaluation, belt_speeds

        ev = RollingEvaluation.from_dict(node("rolling"))
        env = make_env()
        if ev.curve_seconds <= 0:
            return None

        def rolling(model) -> dict[str, Any]:
            speed, flops = belt_speeds(env, _predict_controls(model, env.unwrapped),
                                       ev.curve_seconds)
            return {"eval_speed": float(speed.mean()), "eval_speed_min": float(speed.min()),
                    "eval_flops_min": int(min(flops))}
        return "eval_speed", rolling
    if node("evaluation") is not None:
        from gpslab.scripts.evaluation import Evaluation, evaluate, held_out_starts

        ev = Evaluation.from_dict(node("evaluation"))
        env, starts = make_env(), held_out_starts(ev)

        def success(model) -> dict[str, Any]:
            r = evaluate(env, model, ev, starts)
            return {"success_rate": r["success_rate"], "held_out_cost": r["mean_cost"]}
        return "success_rate", success
    if node("returns") is not None:
        ev = ReturnEvaluation.from_dict(node("returns"))
        env = make_env()

        def returns(model) -> dict[str, Any]:
            r = evaluate_returns(env, model, ev)
            return {"return_mean": r["return_mean"], "return_median": r["return_median"]}
        return "return_mean", returns
    return None


@dataclass
class MetricCurve:
    """MDGPS's per-iteration callback (SB3's callable form) of a :func:`task_metric`: adds the
    measure to the iteration's log entry (so a resumed run's curve is whole: the entries are
    in the checkpoint) and keeps ``rows``."""

    metric: Callable[[Any], dict[str, Any]]
    rows: list = dataclass_field(default_factory=list)

    def __call__(self, locals_: dict, globals_: dict) -> bool:
        model, entry = locals_["self"], locals_["entry"]
        entry.update(self.metric(model))
        self.rows.append(curve_row(entry))
        return True


def curve_row(entry: dict[str, Any]) -> dict[str, Any]:
    """A return learning-curve row from an MDGPS iteration's log entry."""
    return {"iteration": int(entry["iteration"]), "transitions": int(entry["num_timesteps"]),
            "wall_s": entry.get("wall_s"), "return_mean": entry.get("return_mean"),
            "return_median": entry.get("return_median"), "sample_cost": entry.get("cost_mean")}


class PPOCurve:
    """SB3 callback (factory): ``metric(ppo)`` after the first update that completes ``every``
    more env steps, before the first update and after the last; ``rows`` of (transitions,
    wall_s, the metric's fields). With ``best_path`` and a ``score`` function it saves the
    policy whenever the score improves (as SB3's ``EvalCallback`` keeps its best model; it sees
    only what the metric measures)."""

    def __new__(cls, ppo, metric: Callable[[Any], dict[str, Any]], every: int, *,
                best_path: str | Path | None = None,
                score: Callable[[dict[str, Any]], float] | None = None):
        from stable_baselines3.common.callbacks import BaseCallback

        class _Curve(BaseCallback):
            def __init__(self):
                super().__init__()
                # a resumed run continues the curve and the best score its checkpoint holds
                self.rows: list[dict[str, Any]] = list(ppo.results.get("learning_curve", []))
                self.best_score = float(ppo.results.get("best_score", -np.inf))
                self.best_transitions = ppo.results.get("best_transitions")
                self.best_path = None if best_path is None else Path(best_path)
                self._t0 = self._next = None

            def _measure(self) -> None:
                n = int(ppo.num_timesteps)
                if self.rows and self.rows[-1]["transitions"] == n:
                    return
                res = metric(ppo)
                row = {"transitions": n,
                       "wall_s": round(ppo.wall_time_s + time.perf_counter() - self._t0, 3),
                       **res}
                self.rows.append(row)
                ppo.results["learning_curve"] = self.rows  # saved with every checkpoint
                for k, v in res.items():
                    self.logger.record(f"eval/{k}", v)
                if self.best_path is not None and score is not None:
                    s = float(score(res))
                    if s > self.best_score:
                        self.best_score, self.best_transitions = s, n
                        ppo.results.update(best_score=s, best_transitions=n)
                        ppo.save(self.best_path)

            def _on_training_start(self) -> None:
                self._t0 = time.perf_counter()
                self._next = int(ppo.num_timesteps) + every if every else None
                self._measure()

            def _on_rollout_start(self) -> None:  # after an update: the policy as trained so far
                if self._next is not None and self.num_timesteps >= self._next:
                    while self._next <= self.num_timesteps:
                        self._next += every
                    self._measure()

            def _on_step(self) -> bool:
                return True

            def _on_training_end(self) -> None:
                self._measure()

        return _Curve()


def ppo_report(cfg, make_env, model, curve, run_dir: Path, plots: bool) -> dict[str, Any]:
    """After a PPO run: the final measure of the policy (held-out success, the rolling
    evaluation, or returns), ``learning_curve.csv``/``.png``; returns the summary fields."""
    from omegaconf import OmegaConf

    from gpslab.scripts.evaluation import write_curve, write_rows

    out: dict[str, Any] = {"transitions": int(model.num_timesteps),
                           "sampled_transitions": int(model.num_timesteps),
                           "train_wall_s": round(model.wall_time_s, 3)}
    env = make_env()
    if cfg.get("rolling") is not None:
        from gpslab.scripts.superball_report import RollingEvaluation, rolling_evaluation, summarize

        ev = RollingEvaluation.from_dict(OmegaConf.to_container(cfg.rolling, resolve=True))
        rows = rolling_evaluation(make_env, model, ev)
        out.update(summarize(rows))
        out["rolling_csv"] = str(write_rows(run_dir / "rolling.csv",
                                             [{"policy": "network", **r} for r in rows]))
        best = getattr(curve, "best_path", None)
        if best is not None and Path(best).is_file():
            from gpslab.algos.ppo import PPO

            rb = rolling_evaluation(make_env, PPO.load(best, env=env), ev)
            out.update(summarize(rb, prefix="best_"))
            out.update(best_policy_path=str(best), best_transitions=curve.best_transitions)
    elif cfg.get("evaluation") is not None:
        from gpslab.scripts.evaluation import Evaluation, evaluate

        ev = Evaluation.from_dict(OmegaConf.to_container(cfg.evaluation, resolve=True))
        res = evaluate(env, model, ev)
        out.update(held_out_success=res["success_rate"], held_out_successes=res["successes"],
                   held_out_starts=res["starts"], held_out_mean_cost=res["mean_cost"])
    elif cfg.get("returns") is not None:
        ev = ReturnEvaluation.from_dict(OmegaConf.to_container(cfg.returns, resolve=True))
        out.update({f"held_out_{k}": v for k, v in evaluate_returns(env, model, ev).items()})
    rows = list(getattr(curve, "rows", []) or [])
    if rows:
        key = next(k for k in ("success_rate", "eval_speed", "return_mean") if k in rows[0])
        label = {"success_rate": "held-out success rate",
                 "eval_speed": "speed along heading, policy alone (m/s)",
                 "return_mean": "mean episode return, held-out seeds"}[key]
        out.update(write_curve(run_dir, rows, key, plots=plots, ylabel=label, label="PPO",
                               logx=True, title=f"{cfg.get('name')} (PPO): {label} vs env steps"))
    return out
