"""What ``gps-train`` writes after an MDGPS run (thesis 4.4.1, figures 4.3 and 4.4): the
held-out success of the network alone, its rollouts from every training condition (phase
plot), its controls for the first and last condition, and the learning curve (success and
cost against simulator transitions, also as ``learning_curve.csv``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["mdgps_report"]


def mdgps_report(cfg, env, model, curve, run_dir: Path, plots: bool) -> dict[str, Any]:
    """Evaluate ``model`` and write the figures; return the summary fields."""
    from gpslab.scripts.evaluation import Evaluation, evaluate, policy_rollouts, write_curve

    out: dict[str, Any] = {"transitions": int(model.num_timesteps),
                           "sampled_transitions": int(model.num_timesteps
                                                      - getattr(model, "init_transitions", 0))}
    if cfg.get("returns") is not None:  # an env gpslab did not write (its own resets): returns
        from gpslab.scripts.ppo_report import ReturnEvaluation, curve_row, evaluate_returns

        ev = ReturnEvaluation.from_dict(dict(cfg.returns))
        out.update({f"held_out_{k}": v for k, v in evaluate_returns(env, model, ev).items()})
        rows = [curve_row(e) for e in model.history if e.get("return_mean") is not None]
        out.update(write_curve(run_dir, rows, "return_mean", plots=plots,
                               ylabel="mean episode return, held-out seeds", label="MDGPS network",
                               title=f"{cfg.get('name')}: return vs transitions"))
        return out
    sim = env.unwrapped
    X, U = policy_rollouts(env, model, model.x0s)  # the network alone from each condition
    goal = np.asarray(getattr(sim, "goal", np.zeros(sim.state_dim)), dtype=float)
    err = np.abs(sim.state_difference(X[:, -1], np.broadcast_to(goal, X[:, -1].shape)))
    out["condition_final_angle_error"] = err[:, 0].tolist()
    if cfg.get("evaluation") is not None:
        ev = curve.ev if curve is not None else Evaluation.from_dict(dict(cfg.evaluation))
        res = evaluate(env, model, ev)
        out.update(held_out_success=res["success_rate"], held_out_successes=res["successes"],
                   held_out_starts=res["starts"], held_out_mean_cost=res["mean_cost"])
        best = getattr(curve, "best_path", None)
        if best is not None and Path(best).is_file():  # chosen on the training conditions
            rb = evaluate(env, type(model).load(best, env=env), ev)
            out.update(best_held_out_success=rb["success_rate"],
                       best_held_out_mean_cost=rb["mean_cost"], best_policy_path=str(best),
                       best_iteration=curve.best_iteration)
    # from the log entries (a resumed run's are in its checkpoint), not the callback's memory
    rows = [{"iteration": int(e["iteration"]), "transitions": int(e["num_timesteps"]),
             "success_rate": e["held_out_success"], "held_out_cost": e.get("held_out_cost"),
             "sample_cost": float(e["cost_mean"]), "wall_s": e.get("wall_s")}
            for e in model.history if e.get("held_out_success") is not None]
    out.update(write_curve(run_dir, rows, "success_rate", plots=False))  # plotted with the cost
    if plots and sim.state_dim == 2:
        from gpslab.plots import control_plot, learning_curve_plot, phase_plot

        title = f"{cfg.get('name')}: the network alone, {len(X)} conditions"
        phase_plot(X[0], goal=goal, path=run_dir / "phase.png", title=title,
                   label="condition 0", extra=[(x, f"condition {i}") for i, x in
                                               enumerate(X[1:], start=1)])
        for c in sorted({0, len(X) - 1}):
            control_plot(U[c], dt=sim.dt, limits=(sim.action_low, sim.action_high),
                         path=run_dir / f"controls_condition{c}.png",
                         title=f"{cfg.get('name')}: network controls, condition {c}")
        if rows:
            learning_curve_plot([r["transitions"] for r in rows],
                                [r["success_rate"] for r in rows],
                                [r["held_out_cost"] for r in rows],
                                path=run_dir / "learning_curve.png",
                                title=f"{cfg.get('name')}: held-out success vs transitions")
    return out
