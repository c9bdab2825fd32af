"""The ``evaluation`` report (thesis 4.4.1, figures 4.3 and 4.4): held-out success of the
policy alone, its rollouts from every training condition (phase plot), its controls for the
first and last condition, and the learning curve (success and cost against simulator
transitions, also as ``learning_curve.csv``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpslab.reports.base import Report
from gpslab.reports.curves import best_path, budget, by_env_steps, curve_rows, every_env_steps
from gpslab.reports.episodes import (
    Evaluation,
    LearningCurve,
    evaluate,
    held_out_starts,
    policy_rollouts,
    write_curve,
)

__all__ = ["HeldOut"]


def _held_out_fields(res: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    return {f"{prefix}held_out_success": res["success_rate"],
            f"{prefix}held_out_successes": res["successes"],
            f"{prefix}held_out_starts": res["starts"],
            f"{prefix}held_out_mean_cost": res["mean_cost"]}


def _row(e: dict[str, Any]) -> dict[str, Any]:
    """A curve row from an iteration's log entry."""
    return {"iteration": int(e["iteration"]), "transitions": int(e["num_timesteps"]),
            "success_rate": e["held_out_success"], "held_out_cost": e.get("held_out_cost"),
            "sample_cost": float(e["cost_mean"]), "wall_s": e.get("wall_s")}


class HeldOut(Report):
    """Held-out success (an experiment's ``evaluation`` node: :class:`Evaluation`)."""

    key = "evaluation"

    node_settings = Evaluation

    def callback(self):
        run, ev = self.run, self.ev
        if by_env_steps(run):
            env, starts = run.make_env(), held_out_starts(ev)

            def success(model) -> dict[str, Any]:
                r = evaluate(env, model, ev, starts)
                return {"success_rate": r["success_rate"], "held_out_cost": r["mean_cost"]}
            return every_env_steps(run, success)
        return LearningCurve(run.make_env(), ev, best_path=best_path(run))

    def evaluate(self) -> dict[str, Any]:
        import logging

        res = evaluate(self.run.env, self.run.algo, self.ev)
        logging.getLogger("gps-train").info("held-out success of the policy alone: %d of %d",
                                            res["successes"], res["starts"])
        return _held_out_fields(res)

    def after_training(self) -> dict[str, Any]:
        run, env, model = self.run, self.run.env, self.run.algo
        sim = env.unwrapped
        out = budget(run)
        starts = getattr(model, "x0s", None)
        if starts is None:  # the experiment's conditions
            from gpslab.algos.config import build_conditions

            starts = build_conditions(run.cfg, env)
        X, U = policy_rollouts(env, model, starts)  # the policy alone from each condition
        goal = np.asarray(getattr(sim, "goal", np.zeros(sim.state_dim)), dtype=float)
        err = np.abs(sim.state_difference(X[:, -1], np.broadcast_to(goal, X[:, -1].shape)))
        out["condition_final_angle_error"] = err[:, 0].tolist()
        curve = run.curves.get(self.key)
        ev = curve.ev if isinstance(curve, LearningCurve) else self.ev
        out.update(_held_out_fields(evaluate(env, model, ev)))
        best = getattr(curve, "best_path", None)
        if best is not None and best.is_file():  # chosen on the training conditions
            rb = evaluate(env, type(model).load(best, env=env), ev)
            out.update(best_held_out_success=rb["success_rate"],
                       best_held_out_mean_cost=rb["mean_cost"], best_policy_path=str(best),
                       best_iteration=curve.best_iteration)
        rows = curve_rows(run, self.key, "held_out_success", _row)
        out.update(write_curve(run.run_dir, rows, "success_rate", plots=False))
        if run.plots and sim.state_dim == 2:
            self._plots(X, U, goal, rows)
        return out

    def _plots(self, X, U, goal, rows) -> None:
        """Phase plot of the conditions, controls of the first and last, learning curve."""
        from gpslab.plots import control_plot, learning_curve_plot, phase_plot

        run, sim = self.run, self.run.env.unwrapped
        name = run.cfg.get("name")
        phase_plot(X[0], goal=goal, path=run.run_dir / "phase.png",
                   title=f"{name}: the policy alone, {len(X)} conditions", label="condition 0",
                   extra=[(x, f"condition {i}") for i, x in enumerate(X[1:], start=1)])
        for c in sorted({0, len(X) - 1}):
            control_plot(U[c], dt=sim.dt, limits=(sim.action_low, sim.action_high),
                         path=run.run_dir / f"controls_condition{c}.png",
                         title=f"{name}: policy controls, condition {c}")
        if rows:
            learning_curve_plot([r["transitions"] for r in rows],
                                [r["success_rate"] for r in rows],
                                [r["held_out_cost"] for r in rows],
                                path=run.run_dir / "learning_curve.png",
                                title=f"{name}: held-out success vs transitions")
