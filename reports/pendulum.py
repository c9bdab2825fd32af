"""Pendulum analyses named by an experiment's ``analysis`` key."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpslab.reports.base import Report

__all__ = ["EnergyPassive", "energy_passive"]


def energy_passive(env, x_final: np.ndarray, run_dir, plots: bool,
                   max_seconds: float = 20.0) -> dict[str, Any]:
    """After the energy task (3.5.4): let the pendulum swing with zero torque for one period of
    the orbit it is on (capped at ``max_seconds``: near the goal energy the period grows without
    bound) and report its closest approach to upright."""
    from gpslab.sampling import open_loop

    sim = env.unwrapped
    energy = float(sim.physics.energy(np.asarray(x_final)[None])[0])
    period = sim.orbit_period(energy)
    steps = int(np.ceil(min(period, max_seconds) / sim.dt))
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


class EnergyPassive(Report):
    """``analysis: energy_passive``: the passive swing from the optimised final state."""

    key = "energy_passive"
    order = 20

    def after_training(self) -> dict[str, Any]:
        x = self.run.algo.plot_data()["x"]
        return energy_passive(self.run.env, x[-1], self.run.run_dir, self.run.plots)
