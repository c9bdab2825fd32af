"""What one MDGPS iteration records: the record its steps hand each other
(:class:`IterationData`), the log entry made from it (``MDGPS.history``) and that entry's rows in
the SB3 logger (progress.csv)."""

from __future__ import annotations

import contextlib
import dataclasses
import time
from typing import Any

import numpy as np

from gpslab.algos.mdgps.traj_opt import TrajInfo
from gpslab.lq import LinearGaussianController

__all__ = ["TIME_SPLIT", "IterationData", "record"]

#: the parts of an iteration's wall time (seconds), as logged; ``iteration_s`` is their sum
TIME_SPLIT = ("sampling_s", "dynamics_s", "policy_linearization_s", "c_step_s", "s_step_s",
              "teacher_s")


@dataclasses.dataclass(eq=False)
class IterationData:
    """What the steps of one iteration hand each other (C conditions, S samples, T steps).

    ``number`` the iteration (0-based), ``rng`` its random stream; filled by the steps in turn:
    ``X`` (C, S, T+1, n) the sampled states in the continuous chart (NaN where a sample
    diverged), ``x_raw`` as the simulator reported them, ``U`` (C, S, T, m) the controls,
    ``keep`` (C, S) the usable samples, ``cost`` (C, S) their costs; ``infos`` the C-step's
    :class:`TrajInfo` of each condition, ``refs`` its references (the network's
    linearisations, or the previous controllers); ``kl``, ``eta`` (C,) and ``kept`` (the
    conditions whose C-step kept its reference) of the C-step; ``policy_loss`` of the S-step;
    ``seconds`` the wall time of each part (:data:`TIME_SPLIT`).
    """

    number: int
    rng: np.random.Generator
    X: np.ndarray | None = None
    U: np.ndarray | None = None
    keep: np.ndarray | None = None
    cost: np.ndarray | None = None
    x_raw: np.ndarray | None = None
    infos: list[TrajInfo] = dataclasses.field(default_factory=list)
    refs: list[LinearGaussianController] = dataclasses.field(default_factory=list)
    kl: list[float] = dataclasses.field(default_factory=list)
    eta: list[float] = dataclasses.field(default_factory=list)
    kept: list[int] = dataclasses.field(default_factory=list)
    policy_loss: float | None = None
    seconds: dict[str, float] = dataclasses.field(default_factory=dict)

    def samples(self, c: int) -> tuple[np.ndarray, np.ndarray]:
        """Condition c's usable samples: states (S_c, T+1, n) and controls (S_c, T, m)."""
        return self.X[c, self.keep[c]], self.U[c, self.keep[c]]

    @contextlib.contextmanager
    def timed(self, part: str):
        """Add the wall time of the block to ``seconds[part]``."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[part] = self.seconds.get(part, 0.0) + time.perf_counter() - t0

    def entry(self, step_mult: np.ndarray, num_timesteps: int,
              planning_transitions: int) -> dict[str, Any]:
        """The log entry: sampled costs (per condition, the mean over its usable samples, and
        over all), dropped samples, the C-step's KL, duals and kept references, the S-step's
        loss, the step multipliers ``step_mult`` (C,), the transitions so far (all, the
        rollouts', and the planners' ``planning_transitions``) and the time split."""
        keep, cost = self.keep, self.cost
        out: dict[str, Any] = {
            "iteration": self.number,
            "cost": (np.where(keep, cost, 0.0).sum(axis=1) / keep.sum(axis=1)).tolist(),
            "cost_mean": float(cost[keep].mean()), "dropped_samples": int((~keep).sum()),
            "c_step_kept_reference": self.kept}
        if self.policy_loss is not None:
            out["policy_loss"] = self.policy_loss
        out.update(kl=self.kl, eta=self.eta, step_mult=step_mult.tolist(),
                   num_timesteps=int(num_timesteps),
                   rollout_transitions=int(num_timesteps - planning_transitions),
                   planning_transitions=int(planning_transitions),
                   **{k: self.seconds.get(k, 0.0) for k in TIME_SPLIT})
        return out


def record(logger, entry: dict[str, Any], num_timesteps: int) -> None:
    """Record a log entry's figures in the SB3 ``logger`` (the caller dumps the row): costs
    and KL per condition and on average, duals, step multipliers, dropped samples, the policy
    loss, what evaluation callbacks added to the entry (``held_out_*``, ``eval_*``,
    ``train_*``, ``best_*``), the time split and ``num_timesteps``."""
    logger.record("train/cost", entry["cost_mean"])
    for c, cost in enumerate(entry["cost"]):
        logger.record(f"condition/cost_{c}", float(cost))
    for c, kl in enumerate(entry["kl"]):  # none with teacher="mpc" (no C-step)
        logger.record(f"condition/kl_{c}", float(kl))
    if entry["kl"]:
        logger.record("train/kl", float(np.mean(entry["kl"])))
        logger.record("train/eta", float(np.mean(entry["eta"])))
    logger.record("train/step_mult", float(np.mean(entry["step_mult"])))
    logger.record("train/dropped_samples", entry.get("dropped_samples", 0))
    if "policy_loss" in entry:
        logger.record("train/policy_loss", entry["policy_loss"])
    for key, value in entry.items():
        if key.startswith(("held_out_", "eval_", "train_", "best_")) and value is not None:
            logger.record(f"eval/{key.removeprefix('eval_')}", value)
    logger.record("time/iteration_s", entry.get("iteration_s", 0.0))
    for key in TIME_SPLIT:
        logger.record(f"time/{key}", entry[key])
    logger.record("time/total_timesteps", int(num_timesteps))
    for key in ("rollout_transitions", "planning_transitions"):
        if key in entry:
            logger.record(f"time/{key}", int(entry[key]))
