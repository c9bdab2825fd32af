"""What the measure reports share: the learning-curve callback of an algorithm (per
iteration, or every ``eval_freq`` env steps for one that counts env steps), the curve's rows
(from the algorithm's log entries where it keeps them, so that a resumed run's curve is whole),
the best policy's file, and the transition budget fields of ``summary.json``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["best_path", "budget", "curve_rows", "every_env_steps"]


def by_env_steps(run) -> bool:
    """Whether the algorithm's progress is counted in env steps (a policy-search baseline)
    rather than in iterations."""
    return getattr(run.algo, "progress_unit", "iterations") == "env_steps"


def best_path(run) -> Path:
    """Where the best policy of a run is kept: ``best_policy`` with the suffix of the
    algorithm's files (its checkpoint's, e.g. ``.zip`` for PPO)."""
    ckpt = getattr(run.algo, "checkpoint_file", None) or "checkpoint.safetensors"
    return run.run_dir / f"best_policy{Path(ckpt).suffix}"


def every_env_steps(run, metric: Callable[[Any], dict[str, Any]], *,
                    score: Callable[[dict[str, Any]], float] | None = None):
    """The env-step learning curve (:class:`gpslab.reports.returns.StepCurve`): ``metric``
    every ``algo.eval_freq`` env steps; with ``score``, the best policy is kept."""
    from gpslab.reports.returns import StepCurve

    best = {} if score is None else {"best_path": best_path(run), "score": score}
    return StepCurve(run.algo, metric, int(getattr(run.algo.settings, "eval_freq", 0)), **best)


def curve_rows(run, report_key: str, key: str,
               row: Callable[[dict[str, Any]], dict[str, Any]]) -> list[dict[str, Any]]:
    """The learning curve's rows: from the algorithm's log entries that carry ``key`` (they
    are in its checkpoint, so a resumed run's curve is whole), else the curve callback's."""
    history = [e for e in (getattr(run.algo, "history", None) or [])
               if isinstance(e, dict) and e.get(key) is not None]
    if history:
        return [row(e) for e in history]
    return list(getattr(run.curves.get(report_key), "rows", None) or [])


def budget(run) -> dict[str, Any]:
    """Transitions spent: all of them, those sampled (without the initialisation's), where the
    algorithm tells them apart the rollouts of the system (``rollout_transitions``, the
    initialisation's closed loops included) and the planners' simulator queries
    (``planning_transitions``), and the training wall time where the algorithm keeps it
    across resumes."""
    algo = run.algo
    n = int(algo.num_timesteps)
    sampled = getattr(algo, "sampled_transitions", None)  # MDGPS's, less a teacher's planning
    out: dict[str, Any] = {"transitions": n, "sampled_transitions": int(
        sampled if sampled is not None else n - int(getattr(algo, "init_transitions", 0)))}
    planning = getattr(algo, "planning_transitions", None)
    if planning is not None:
        out.update(rollout_transitions=n - int(planning), planning_transitions=int(planning))
    history = getattr(algo, "history", None) or []
    if getattr(algo, "wall_time_s", None) is not None:
        out["train_wall_s"] = round(float(algo.wall_time_s), 3)
    elif history and isinstance(history[-1], dict) and "wall_s" in history[-1]:
        out["train_wall_s"] = float(history[-1]["wall_s"])
    return out
