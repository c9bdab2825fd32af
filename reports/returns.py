"""The ``returns`` report (an env gpslab did not write, e.g. Gymnasium's ``Pendulum-v1``): the
mean episode return of ``returns.episodes`` episodes of the policy alone, reset with seeds
``seed, seed + 1, ...`` (:class:`ReturnEvaluation`; never the seeds training used), and its
learning curve.

Also the two learning-curve callbacks the measure reports build: :class:`MetricCurve` (after
every iteration, into the iteration's log entry) and :class:`StepCurve` (every ``eval_freq``
env steps of an algorithm that counts env steps, on a separate env, so these episodes are not
training steps).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.reports.base import Report
from gpslab.reports.curves import budget, by_env_steps, curve_rows, every_env_steps
from gpslab.reports.episodes import write_curve
from gpslab.settings import Settings, check_int

__all__ = ["MetricCurve", "ReturnEvaluation", "Returns", "StepCurve", "curve_row",
           "evaluate_returns"]

log = logging.getLogger("gps-train")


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
    from gpslab.reports.episodes import run_episode

    rets = []
    for i in range(ev.episodes):  # a planner's episodes take minutes: say how far it got
        rets.append(run_episode(env, model, seed=ev.seed + i).ret)
        log.info("returns: episode %d of %d (reset seed %d): %.1f", i + 1, ev.episodes,
                 ev.seed + i, rets[-1])
    rets = np.array(rets)
    return {"return_mean": float(rets.mean()), "return_median": float(np.median(rets)),
            "return_std": float(rets.std()), "returns": rets.tolist()}


@dataclass
class MetricCurve:
    """A per-iteration callback (SB3's callable form) of a ``metric(model) -> dict``: adds the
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


class StepCurve:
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
                # from the start of learn() (a warm start before SB3's loop included)
                self._t0 = getattr(ppo, "_learn_t0", None) or time.perf_counter()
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


class Returns(Report):
    """Episode returns (an experiment's ``returns`` node: :class:`ReturnEvaluation`)."""

    key = "returns"

    node_settings = ReturnEvaluation

    def callback(self):
        run, ev = self.run, self.ev
        env = run.make_env()

        def returns(model) -> dict[str, Any]:
            r = evaluate_returns(env, model, ev)
            return {"return_mean": r["return_mean"], "return_median": r["return_median"]}
        return every_env_steps(run, returns) if by_env_steps(run) else MetricCurve(returns)

    def evaluate(self) -> dict[str, Any]:
        return {f"held_out_{k}": v
                for k, v in evaluate_returns(self.run.env, self.run.algo, self.ev).items()}

    def after_training(self) -> dict[str, Any]:
        run = self.run
        out = budget(run)
        out.update(self.evaluate())
        rows = curve_rows(run, self.key, "return_mean", curve_row)
        out.update(write_curve(run.run_dir, rows, "return_mean", plots=run.plots,
                               ylabel="mean episode return, held-out seeds",
                               label=f"{type(run.algo).__name__} policy", logx=by_env_steps(run),
                               title=f"{run.cfg.get('name')}: return vs transitions"))
        return out
