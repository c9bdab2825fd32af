"""The run around :class:`~gpslab.algos.ILQR`'s iterations (mixed into it; the algorithm itself,
``learn`` and ``_iterate``, is in :mod:`gpslab.algos.ilqr`): the start of a ``learn`` call (a
fresh loop state or a resumed one), each iteration's record in ``history``, the logger and the
callback, the checkpoint hook, the end of the call; and how ``gps-train`` builds and reports it:
the settings from the ``algo`` node, the initial controls from the ``init`` node (zeros, a
constant, or a kinodynamic planner's plan, thesis 3.5.3), the resumed model of ``resume=``, and
the figures of ``summary.json``.

A planner's plan fixes the horizon (``init.horizon: null`` lets the planner choose N): the
settings and the env follow it, and the plan is saved in the run folder before training
(``plan.safetensors``), so that a resumed run starts from the same plan without planning again
(:func:`gpslab.algos.config.trajectory_init`).
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from gpslab.algos.ilqr_checkpoint import INTERRUPTIONS, LoopState
from gpslab.trajectory import Trajectory
from gpslab.validation import check_horizon

__all__ = ["ILQRRun"]


class ILQRRun:
    """The run around :meth:`ILQR._iterate <gpslab.algos.ILQR>`: ``from_config``, the start
    and end of a ``learn`` call, each iteration's record (history, logger, callback) and
    checkpoint, ``progress`` and ``summary``."""

    #: the planner's plan the model started from (``info``: planning time, transitions, file)
    _plan: Trajectory | None = None

    @classmethod
    def from_config(cls, cfg: Any, env: Any, *, run_dir: str | os.PathLike | None = None):
        """The ILQR of a composed ``gps-train`` config on ``env``: ``cfg.algo`` as its
        settings, ``cfg.init`` as the initial controls (:func:`gpslab.algos.config.
        trajectory_init`: ``init.value`` becomes ``init_value``; a planner's plan sets the
        horizon, re-makes the env with it, ``model.env``, and is saved in ``run_dir``)."""
        from gpslab.algos.config import algo_settings, construct, trajectory_init

        init, settings, env = trajectory_init(cfg, env, algo_settings(cfg, cls), cls, run_dir)
        model = construct(cls, env, settings, cfg, run_dir, **init)
        model._plan = _plan_of(init)
        return model

    @classmethod
    def resume_from_config(cls, cfg: Any, env: Any, run_dir: str | os.PathLike):
        """``gps-train resume=<run_dir>``: the run's checkpoint on the env it trained on (a
        planner-initialised run's env re-made with the horizon of the plan saved in
        ``run_dir``, which the summary reports again)."""
        from gpslab.algos.config import algo_settings, trajectory_init

        init, _, env = trajectory_init(cfg, env, algo_settings(cfg, cls), cls, run_dir,
                                       saved_plan=True)
        model = super().resume_from_config(cfg, env, run_dir)
        model._plan = _plan_of(init)
        return model

    # -- a learn call around the iterations ----------------------------------------------------
    def _setup_learn(self, total_timesteps, callback, progress_bar, log_interval,
                     reset_num_timesteps, deadline) -> LoopState | None:
        """The loop state a ``learn`` starts from (a fresh one, or the one :meth:`resume`
        restored); None when that run had finished."""
        if self.sim is None:
            raise ValueError("this model has no environment; pass env= to load() to train it")
        s = self.settings
        if total_timesteps is not None:
            total_timesteps = check_horizon("total_timesteps", total_timesteps)
        log_interval = check_horizon("log_interval", log_interval)
        loop, self._resume_state = self._resume_state, None
        if loop is not None and loop.finished:
            return None
        if reset_num_timesteps and loop is None:  # the setup's rollout still counts
            self.num_timesteps = self._setup_timesteps
            self.history = []
            self.lam, self._dlam = s.lambda_init, 1.0
        # the compiled step and cost for the line search, made once from the current weights
        self._native = self._native_pair()
        callback = self._init_callback(callback, progress_bar, total=s.max_iter)
        callback.on_training_start(locals(), globals())
        if not self.history:  # iteration 0: the initial trajectory, for plots
            self.history.append(dict(
                iteration=0, cost=self.cost, alpha=float("nan"), grad_norm=float("nan"),
                expected_improvement=float("nan"), actual_improvement=float("nan"),
                ratio=float("nan"), accepted=True, n_clamped=0, **{"lambda": self.lam},
                time_s=0.0, num_timesteps=int(self.num_timesteps)))
        self._loop = loop = self._start_loop(loop, total_timesteps)
        loop.callback, loop.log_interval, loop.deadline = callback, log_interval, deadline
        return loop

    def _start_loop(self, loop: LoopState | None, total_timesteps: int | None) -> LoopState:
        """A fresh loop state, or the resumed one (with this call's budget when given), whose
        run may already be over: a run resumed after its budget stop or its last iteration."""
        if loop is None:
            loop = LoopState.start(self, total_timesteps)
        elif total_timesteps is not None:
            loop.total_timesteps = total_timesteps
        if loop.iteration and self._budget_spent(loop):
            loop.stop = "total_timesteps"
        elif loop.iteration >= self.settings.max_iter:
            loop.stop = "max_iter"
        self.converged, self.stop_reason = False, None
        loop.t_start = time.perf_counter() - loop.elapsed_s
        return loop

    def _record_iteration(self, loop: LoopState, entry: dict, t_iter: float) -> bool:
        """Record one iteration in ``history`` and the logger; run the callback. False: stop."""
        entry["lambda"] = entry.pop("lambda_")
        entry["time_s"] = time.perf_counter() - t_iter
        entry["num_timesteps"] = int(self.num_timesteps)
        self.history.append(entry)
        self.n_iter = iteration = loop.iteration
        if self._logging:
            lg = self.logger
            for key in ("cost", "lambda", "alpha", "grad_norm", "expected_improvement",
                        "actual_improvement", "ratio"):
                lg.record(f"train/{key}", float(entry.get(key, np.nan)))
            lg.record("train/accepted", int(entry.get("accepted", False)))
            lg.record("train/diverged_candidates", int(entry.get("diverged_candidates", 0)))
            lg.record("time/iterations", iteration)
            lg.record("time/iteration_ms", 1e3 * entry["time_s"])
            lg.record("time/total_timesteps", int(self.num_timesteps))
            if iteration % loop.log_interval == 0:
                lg.dump(step=self.num_timesteps)
                self._log_rows += 1
        loop.callback.update_locals({"iteration": iteration, "entry": entry})
        return bool(loop.callback.on_step())

    def _budget_spent(self, loop: LoopState) -> bool:
        """The transitions simulated reached the ``learn`` call's budget."""
        return loop.total_timesteps is not None and self.num_timesteps >= loop.total_timesteps

    def _checkpoint_iteration(self, loop: LoopState) -> None:
        """The checkpoint hook: after an iteration that leaves the run resumable, its loop
        state to ``self.checkpoint`` (the finished run's is written by :meth:`_finish_learn`)."""
        if self.checkpoint is not None and (loop.stop is None or loop.stop in INTERRUPTIONS):
            loop.elapsed_s = time.perf_counter() - loop.t_start
            self.save_checkpoint()

    def _finish_learn(self, loop: LoopState) -> None:
        """After the last iteration and the final gains: the policy, the logger's last row,
        the finished checkpoint (unless the run was only interrupted)."""
        self.n_iter, self.stop_reason = loop.iteration, loop.stop
        self._make_policy()
        self.train_time_s = time.perf_counter() - loop.t_start
        if self._logging:
            self.logger.record("train/converged", int(self.converged))
            self.logger.dump(step=self.num_timesteps)
            self._log_rows += 1
        if self.checkpoint is not None and loop.stop not in INTERRUPTIONS:
            loop.finished, loop.elapsed_s = True, self.train_time_s
            self.save_checkpoint()
        self._loop = None
        loop.callback.on_training_end()

    # -- what gps-train reports ------------------------------------------------------------------
    def progress(self) -> dict[str, Any]:
        """Iterations done of at most ``max_iter``, and the transitions simulated."""
        return {"done": int(self.n_iter), "total": int(self.settings.max_iter),
                "unit": self.progress_unit, "env_steps": int(self.num_timesteps)}

    def summary(self) -> dict[str, Any]:
        """The run's figures (horizon, costs, iterations, stop reason, env steps); from a
        planner's plan also its cost on this env, its planning time (s) and transitions, the
        total with iLQR's, and the plan file."""
        out = super().summary()
        plan = self._plan
        if plan is not None:
            transitions = plan.info.get("transitions")
            out.update(plan_cost=float(self.env.unwrapped.cost.total(plan.x, plan.u)),
                       planning_time_s=plan.info.get("planning_time_s"),
                       plan_transitions=transitions,
                       total_transitions=out["env_steps"] + int(transitions or 0),
                       plan_path=plan.info.get("plan_path"))
        return out


def _plan_of(init: dict[str, Any]) -> Trajectory | None:
    """The planner's plan among the ``init`` kwargs (None for a control sequence)."""
    plan = init.get("init")
    return plan if isinstance(plan, Trajectory) else None
