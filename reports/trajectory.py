"""The report every run gets: the closed-loop rollout of the trained policy from the env's
reset state, the env's task metrics of the optimised and of the closed-loop trajectory, the
phase / control / cost plots of a two-state task (the pendulum), an mp4 with
``output.video=true``; in ``mode=eval``, the returns of ``eval.episodes`` episodes."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from gpslab.reports.base import Report

__all__ = ["TrajectoryReport", "closed_loop_rollout", "task_metrics"]

log = logging.getLogger("gps-train")


def task_metrics(env, x: np.ndarray, u: np.ndarray) -> dict[str, float]:
    """The env's own ``trajectory_metrics(x, u)`` (final state error, behaviour scores), if any."""
    fn = getattr(env.unwrapped, "trajectory_metrics", None)
    return dict(fn(np.asarray(x), np.asarray(u))) if fn is not None else {}


def closed_loop_rollout(env, policy, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``policy`` in ``env`` from its reset state (:func:`gpslab.reports.episodes.run_episode`):
    the simulator states, the controls and the return."""
    from gpslab.reports.episodes import run_episode

    ep = run_episode(env, policy, seed=seed)
    return ep.x, ep.u, ep.ret


class TrajectoryReport(Report):
    """Closed-loop rollout, task metrics, plots and video (see the module docstring)."""

    key = "trajectory"
    always = True
    order = 10

    def check(self) -> None:
        episodes = self.run.cfg.get("eval", {}).get("episodes", 1)
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ValueError(f"eval.episodes must be an integer >= 1, got {episodes!r}")

    def after_training(self) -> dict[str, Any]:
        run, env, algo = self.run, self.run.env, self.run.algo
        out: dict[str, Any] = {}
        data = algo.plot_data()
        if "x" in data:
            out.update(task_metrics(env, data["x"], data["u"]))
        xs, us, ret = closed_loop_rollout(env, algo, run.seed)
        out["closed_loop_cost"] = -ret
        out.update({f"closed_loop_{k}": v for k, v in task_metrics(env, xs, us).items()})
        if run.plots and "x" in data:
            self._plots(data, algo.summary())
        if run.cfg.output.video:
            from gpslab.envs.rendering import record_video

            venv = run.make_env(render_mode="rgb_array")
            out["video_path"] = str(record_video(venv, algo, run.run_dir / "rollout.mp4",
                                                 seed=run.seed,
                                                 steps=run.cfg.output.get("video_steps")))
        return out

    def _plots(self, data: dict[str, Any], summary: dict[str, Any]) -> None:
        """Phase, control and cost plots of a two-state task's optimised trajectory."""
        from gpslab.simulator import as_simulator

        sim = as_simulator(self.run.env)
        if sim.state_dim != 2:
            return
        from gpslab.plots import control_plot, cost_plot, phase_plot

        run_dir = self.run.run_dir
        title = (f"{self.run.cfg.get('name')}  N = {summary.get('horizon')}  "
                 f"J = {summary['final_cost']:.4g}")
        band = sim.behavior_region() if hasattr(sim, "behavior_region") else None
        extra = [(sim.goal_manifold(), "goal energy")] if hasattr(sim, "goal_manifold") else []
        phase_plot(data["x"], data.get("x_init"), goal=None if band else getattr(sim, "goal", None),
                   band=band, extra=extra, path=run_dir / "phase.png", title=title)
        control_plot(data["u"], data.get("u_init"), dt=sim.dt,
                     limits=(sim.action_low, sim.action_high), path=run_dir / "controls.png",
                     title=title)
        if data.get("costs"):
            cost_plot(data["costs"], path=run_dir / "cost.png", title=title)

    def evaluate(self) -> dict[str, Any]:
        """``eval.episodes`` closed-loop episodes, reset with seeds ``seed, seed + 1, ...``:
        their returns, mean / median / std."""
        run = self.run
        episodes = run.cfg.get("eval", {}).get("episodes", 1)
        t0 = time.perf_counter()
        returns = [closed_loop_rollout(run.env, run.algo, run.seed + i)[2]
                   for i in range(episodes)]
        r = np.asarray(returns)
        log.info("eval: return mean %.6g, median %.6g over %d episodes", r.mean(),
                 np.median(r), episodes)
        return {"episodes": episodes, "returns": returns, "return_mean": float(r.mean()),
                "return_median": float(np.median(r)), "return_std": float(r.std()),
                "final_cost": float(-r.mean()), "wall_time_s": round(time.perf_counter() - t0, 4)}
