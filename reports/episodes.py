"""Evaluation of trained policies on held-out starts: the success rate the MDGPS (and, next,
PPO) experiments report, and the learning curve recorded during training.

Held-out starts are drawn uniformly between ``low`` and ``high`` with their own seed, never
the training conditions. A start succeeds when the policy alone, through ``predict`` and the
env's own ``step``, ends within ``angle_tol`` (wrapped) and ``speed_tol`` of the goal.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.settings import Settings, check_float, check_int

__all__ = ["Episode", "Evaluation", "LearningCurve", "evaluate", "held_out_starts",
           "observations_give_states", "policy_rollouts", "run_episode", "write_curve",
           "write_rows"]


@dataclass(frozen=True)
class Evaluation(Settings):
    """Held-out evaluation settings (an experiment's ``evaluation`` node): ``starts`` states
    drawn uniformly in [``low``, ``high``] from ``seed``; success within ``angle_tol`` (rad,
    wrapped) and ``speed_tol`` (rad/s) of the goal at the end of the episode."""

    starts: Any = 20
    low: Any = (1.170796, 0.0)
    high: Any = (1.970796, 0.0)
    seed: Any = 20261215
    angle_tol: Any = 0.1
    speed_tol: Any = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        put(self, "starts", check_int("evaluation.starts", self.starts, 1))
        put(self, "seed", check_int("evaluation.seed", self.seed, 0))
        low, high = (tuple(check_float(f"evaluation.{name}[{i}]", v)
                           for i, v in enumerate(getattr(self, name)))
                     for name in ("low", "high"))
        if len(low) != len(high) or any(a > b for a, b in zip(low, high)):
            raise ValueError(f"evaluation.low must be <= evaluation.high elementwise, got "
                             f"{low!r} and {high!r}")
        put(self, "low", low)
        put(self, "high", high)
        for name in ("angle_tol", "speed_tol"):
            put(self, name, check_float(f"evaluation.{name}", getattr(self, name), low=0.0,
                                        low_open=True))


def held_out_starts(ev: Evaluation) -> np.ndarray:
    """(starts, n) states drawn uniformly in [low, high] from ``ev.seed``."""
    rng = np.random.default_rng(ev.seed)
    low, high = np.asarray(ev.low, dtype=float), np.asarray(ev.high, dtype=float)
    return low + (high - low) * rng.random((ev.starts, low.shape[0]))


@dataclass
class Episode:
    """One episode: simulator states x (T+1, n) (None for an env without ``get_state``),
    controls u (T, m) (the actions mapped by the env's ``action_to_control``), the return and
    the number of steps."""

    x: np.ndarray | None
    u: np.ndarray
    ret: float
    steps: int


def observations_give_states(sim, obs) -> bool:
    """Whether the env's observations are its states or map to them (``state_from_observation``
    accepting them)."""
    if getattr(sim, "observation_is_state", False):
        return True
    fn = getattr(sim, "state_from_observation", None)
    if not callable(fn):
        return False
    try:
        fn(np.asarray(obs, dtype=float)[None])
        return True
    except ValueError:
        return False


def run_episode(env, policy, *, seed: int | None = None, options: dict | None = None,
                max_steps: int | None = None) -> Episode:
    """The one closed-loop episode of a policy through ``policy.predict`` and the env's own
    ``step``, from ``env.reset(seed=seed, options=options)``, until the env ends it (or
    ``max_steps``). A state-feedback policy whose env's observations are not its states (e.g.
    SUPERball's default ``obs``) gets the state from the env through ``predict_state``, as the
    docs describe. An env that carries its planning simulator (``env.kind`` configs) is read
    through it: its state is the env's own physics."""
    from gpslab.simulator import carried_simulator

    sim = carried_simulator(env) or env.unwrapped
    has_state = callable(getattr(sim, "get_state", None))
    to_control = getattr(sim, "action_to_control", None)
    obs, _ = env.reset(seed=seed, options=options)
    by_state = (has_state and hasattr(policy, "predict_state")
                and not observations_give_states(sim, obs))
    xs = [sim.get_state()] if has_state else None
    us, ret, state, start = [], 0.0, None, np.ones((1,), dtype=bool)
    while True:
        if by_state:
            action, state = policy.predict_state(xs[-1], state=state, episode_start=start)
        else:
            action, state = policy.predict(obs, state=state, episode_start=start,
                                           deterministic=True)
        start = np.zeros((1,), dtype=bool)
        obs, r, terminated, truncated, _ = env.step(action)
        if has_state:
            xs.append(sim.get_state())
        a = np.asarray(action, dtype=float).reshape(-1)
        us.append(np.asarray(to_control(a), dtype=float) if callable(to_control) else a)
        ret += float(r)
        if terminated or truncated or (max_steps is not None and len(us) >= max_steps):
            return Episode(None if xs is None else np.array(xs), np.array(us), ret, len(us))


def policy_rollouts(env, model, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The policy alone from each start (:func:`run_episode` with ``options={"state": x0}``):
    states (N, T+1, n) and controls (N, T, m)."""
    eps = [run_episode(env, model, options={"state": np.asarray(x0, dtype=float)})
           for x0 in starts]
    return np.array([e.x for e in eps]), np.array([e.u for e in eps])


def evaluate(env, model, ev: Evaluation, starts: np.ndarray | None = None) -> dict[str, Any]:
    """Success rate, per-start final errors and mean cost of the policy on held-out starts."""
    sim = env.unwrapped
    starts = held_out_starts(ev) if starts is None else starts
    X, U = policy_rollouts(env, model, starts)
    goal = np.asarray(sim.goal, dtype=float)
    err = np.abs(sim.state_difference(X[:, -1], np.broadcast_to(goal, X[:, -1].shape)))
    ok = (err[:, 0] < ev.angle_tol) & (err[:, 1] < ev.speed_tol)
    cost = np.asarray(sim.cost.total(X, U), dtype=float)
    return {"success_rate": float(ok.mean()), "successes": int(ok.sum()), "starts": len(ok),
            "final_angle_error": err[:, 0].tolist(), "final_speed_error": err[:, 1].tolist(),
            "mean_cost": float(cost.mean()), "x": X, "u": U}


@dataclass
class LearningCurve:
    """A callable callback (SB3's ``f(locals, globals) -> bool``) that evaluates the model on
    the held-out starts after every iteration: ``rows`` of (iteration, transitions, success
    rate, mean held-out cost, mean training-sample cost, wall time).

    With ``best_path`` it also keeps the best network (as SB3's ``EvalCallback`` keeps its best
    model), chosen on the **training conditions only** (the network alone from each, scored
    like the held-out starts: success rate first, then lower cost), so the held-out figures of
    the kept network are not selected on: ``train_success`` / ``best_iteration`` in the log."""

    env: Any
    ev: Evaluation
    rows: list = field(default_factory=list)
    best_path: Any = None
    best_score: tuple = (-np.inf, -np.inf)
    best_iteration: int | None = None

    def __post_init__(self):
        self.starts = held_out_starts(self.ev)

    def __call__(self, locals_: dict, globals_: dict) -> bool:
        model = locals_["self"]
        entry = locals_["entry"]
        res = evaluate(self.env, model, self.ev, self.starts)
        entry["held_out_success"] = res["success_rate"]
        entry["held_out_cost"] = res["mean_cost"]
        if self.best_path is not None:
            if self.best_iteration is None:  # a resumed run: the best so far is in the log
                done = [e for e in model.history[:-1] if e.get("train_success") is not None]
                last = next((e.get("best_iteration") for e in reversed(done)), None)
                for e in done:
                    if e["iteration"] == last:
                        self.best_iteration = int(last)
                        self.best_score = (e["train_success"], -e["train_cost"])
            tr = evaluate(self.env, model, self.ev, np.asarray(model.x0s))
            entry.update(train_success=tr["success_rate"], train_cost=tr["mean_cost"])
            score = (tr["success_rate"], -tr["mean_cost"])
            if score > self.best_score:
                self.best_score, self.best_iteration = score, int(entry["iteration"])
                model.save(self.best_path)
            entry["best_iteration"] = self.best_iteration
        self.rows.append({"iteration": int(entry["iteration"]),
                          "transitions": int(model.num_timesteps),
                          "success_rate": res["success_rate"], "held_out_cost": res["mean_cost"],
                          "sample_cost": float(entry["cost_mean"]),
                          "wall_s": entry.get("wall_s")})
        return True


def write_rows(path: str | Path, rows: list[dict[str, Any]]) -> Path:
    """``rows`` as a CSV file (the union of their keys, in first-seen order), written
    atomically (a killed run leaves the earlier file); returns the path."""
    from gpslab.serialization import atomic_write

    path = Path(path)
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with atomic_write(path) as tmp, tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    return path


def write_curve(run_dir: Path, rows: list[dict[str, Any]], key: str, *, plots: bool,
                ylabel: str = "", label: str = "policy", title: str | None = None,
                reference: float | None = None, reference_label: str = "baseline",
                logx: bool = False) -> dict[str, Any]:
    """A run's learning curve: ``learning_curve.csv`` and, with ``plots``, ``learning_curve.png``
    (``rows[key]`` against transitions; on a log axis the untrained point at 0 is left out).
    Returns the summary fields: the CSV's path and, for held-out success, the transitions at
    which it first reached 90 %."""
    if not rows:
        return {}
    out: dict[str, Any] = {"learning_curve": str(write_rows(run_dir / "learning_curve.csv", rows))}
    if key == "success_rate":
        hit = [r["transitions"] for r in rows if r["success_rate"] >= 0.9]
        out["transitions_to_90pct"] = hit[0] if hit else None
    if plots:
        from gpslab.plots import quality_curve_plot

        shown = [r for r in rows if r[key] is not None and (r["transitions"] > 0 or not logx)]
        quality_curve_plot([r["transitions"] for r in shown], [r[key] for r in shown],
                           ylabel=ylabel, label=label, reference=reference,
                           reference_label=reference_label, logx=logx,
                           path=run_dir / "learning_curve.png", title=title)
    return out
