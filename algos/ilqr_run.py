"""The run around :class:`~gpslab.algos.ILQR`'s iterations (mixed into it; the algorithm itself,
``learn`` and ``_iterate``, is in :mod:`gpslab.algos.ilqr`): the start of a ``learn`` call (a
fresh loop state or a resumed one), each iteration's record in ``history``, the logger and the
callback, the checkpoint hook, the end of the call; and how ``gps-train`` builds and reports it:
the settings from the ``algo`` node, the initial controls from the ``init`` node (zeros, a
constant, or a kinodynamic planner's plan, thesis 3.5.3), the resumed model of ``resume=``, and
the figures of ``summary.json``.

A planner's plan fixes the horizon (``init.horizon: null`` lets the planner choose N): the
settings and the env follow it, and the plan is saved in the run folder before training
(``plan.safetensors``), so that a resumed run starts from the same plan without planning again.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.algos.ilqr_checkpoint import INTERRUPTIONS, LoopState
from gpslab.trajectory import Trajectory
from gpslab.validation import check_horizon

__all__ = ["ILQRRun", "PLAN_FILE"]

#: the planner's plan in a gps-train run folder, saved before training
PLAN_FILE = "plan.safetensors"


class ILQRRun:
    """The run around :meth:`ILQR._iterate <gpslab.algos.ILQR>`: ``from_config``, the start
    and end of a ``learn`` call, each iteration's record (history, logger, callback) and
    checkpoint, ``progress`` and ``summary``."""

    #: (a planner's plan, its file in the run folder) when the model started from one
    _plan: tuple[Trajectory, Path] | None = None

    @classmethod
    def from_config(cls, cfg: Any, env: Any, *, run_dir: str | os.PathLike | None = None):
        """The ILQR of a composed ``gps-train`` config on ``env``: ``cfg.algo`` as its
        settings, ``cfg.init`` as the initial controls (``init.value`` becomes ``init_value``).
        A planner's plan (``init=rrt|sst``) also sets the horizon, and the env is re-made with
        it (``model.env``; time-varying cost weights follow the episode); it is saved to
        ``run_dir/plan.safetensors`` before training. With ``cfg.resume`` set and a checkpoint
        in ``run_dir``, the model is the resumed one (``resume``), on the saved plan's env.
        :class:`gpslab.algos.config.ConfigError` names a wrong key or value."""
        from gpslab.algos.config import ConfigError, algo_settings, construct

        settings = algo_settings(cfg, cls)  # checked before any env or planner work
        run_dir = None if run_dir is None else Path(run_dir)
        checkpoint = None if run_dir is None else run_dir / cls.checkpoint_file
        resuming = (cfg.get("resume") is not None and checkpoint is not None
                    and checkpoint.is_file())
        init, settings, env = cls._initialisation(cfg, env, settings, run_dir, resuming)
        plan = init.get("init")
        plan = (plan, run_dir / PLAN_FILE) if isinstance(plan, Trajectory) and run_dir else None
        if resuming:
            from gpslab.serialization import PolicyFileError

            try:
                model = cls.resume(checkpoint, env=env, verbose=int(cfg.verbose),
                                   log_dir=str(run_dir))
            except (PolicyFileError, ValueError) as exc:
                raise ConfigError(f"resume={cfg.resume!s}: {exc}") from None
        else:
            if plan is not None:  # before training: a resumed run starts from it again
                run_dir.mkdir(parents=True, exist_ok=True)
                plan[0].save(plan[1])
            model = construct(cls, env, settings, cfg, run_dir, **init)
        model._plan = plan
        return model

    @classmethod
    def _initialisation(cls, cfg, env, settings, run_dir: Path | None, resuming: bool):
        """``(init kwargs, settings, env)`` of ``cfg.init``: a control sequence, a planner's
        new plan, or on a resumed run the plan saved in ``run_dir``; a plan's horizon replaces
        ``settings.horizon`` and re-makes the env."""
        from gpslab.algos.config import PLANNER_KINDS, algo_settings, build_init, make_env

        if resuming and cfg.init.get("kind") in PLANNER_KINDS:
            # the plan the run started from (deterministic, but it need not be made twice)
            init, horizon = _saved_plan(run_dir / PLAN_FILE)
        else:
            init, horizon = build_init(cfg, env)
        if "init_value" in init:
            settings = algo_settings(cfg, cls, init_value=init.pop("init_value"))
        if horizon is not None and horizon != settings.horizon:
            # the planner chose N: the episode (and time-varying cost weights) follow it
            settings = settings.replace(horizon=horizon)
            env = make_env(cfg, horizon=horizon)
        return init, settings, env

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
        if loop is None:
            loop = LoopState.start(self, total_timesteps)
        elif total_timesteps is not None:
            loop.total_timesteps = total_timesteps
        loop.callback, loop.log_interval, loop.deadline = callback, log_interval, deadline
        # a run resumed after its budget stop has nothing left (an uninterrupted one stopped)
        if loop.iteration and self._budget_spent(loop):
            loop.stop = "total_timesteps"
        elif loop.iteration >= s.max_iter:
            loop.stop = "max_iter"
        self.converged, self.stop_reason = False, None
        loop.t_start = time.perf_counter() - loop.elapsed_s
        self._loop = loop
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
        if self._plan is not None:
            plan, path = self._plan
            transitions = plan.info.get("transitions")
            out.update(plan_cost=float(self.env.unwrapped.cost.total(plan.x, plan.u)),
                       planning_time_s=plan.info.get("planning_time_s"),
                       plan_transitions=transitions,
                       total_transitions=out["env_steps"] + int(transitions or 0),
                       plan_path=str(path))
        return out


def _saved_plan(path: Path) -> tuple[dict[str, Any], int]:
    """The ``init`` kwargs of a resumed planner-initialised run: the plan it saved before
    training, and its horizon."""
    from gpslab.algos.config import ConfigError
    from gpslab.serialization import PolicyFileError

    try:
        traj = Trajectory.load(path)
    except PolicyFileError as exc:
        raise ConfigError(f"resume: the run's plan does not load: {exc}") from None
    return {"init": traj}, traj.horizon
