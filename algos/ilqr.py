"""Iterative LQR and DDP (thesis chapter 3 and 2.3) with a stable-baselines3-like interface.

Example::

    import gymnasium, gpslab
    from gpslab.algos import ILQR

    env = gymnasium.make("gpslab/Pendulum-track-state-v0", cost="final_only",
                         horizon=137, max_torque=5.0)
    model = ILQR(env, init="zeros", seed=0).learn()
    print(model.cost, model.converged, len(model.history))
    obs, _ = env.reset(seed=0)
    state = None
    for _ in range(137):
        action, state = model.predict(obs, state=state)
        obs, reward, terminated, truncated, info = env.step(action)

:meth:`ILQR.learn` is a loop over :meth:`ILQR._iterate` on one loop state
(:class:`gpslab.algos.ilqr_checkpoint.LoopState`); an iteration is made of the shared LQ pieces:

1. :func:`gpslab.lq.quadratize`: the LQ approximation along the nominal trajectory (dynamics
   from the env or by batched finite differences, thesis 3.1; DDP terms with
   ``second_order=True``);
2. :func:`gpslab.backward.backward_pass` (3.9-3.17, compiled; Q_uu regularised, 3.3; box-QP
   limits, Tassa et al. 2014);
3. :func:`gpslab.sampling.sample` with the line-search step sizes (3.18): every alpha in one
   batched rollout; the largest alpha whose actual improvement is at least ``armijo`` times
   the expected one is accepted;
4. lambda schedule (3.4) and the stopping tests: relative cost change < ``tol``, a small
   gradient, lambda > ``lambda_max``, ``max_iter`` or the ``total_timesteps`` budget.

Every transition is counted by the algorithm's counted simulator (``num_timesteps``).
``ILQR(..., checkpoint=path)`` writes the loop state after every iteration (one hook,
:meth:`ILQR._checkpoint_iteration`) and ``ILQR.resume(path, env).learn()`` continues a killed run
exactly (:mod:`gpslab.algos.ilqr_checkpoint`). ``gps-train algo=ilqr`` builds it with
``ILQR.from_config`` (:mod:`gpslab.algos.ilqr_run`: a planner's plan as the initialisation).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.algos.base import BaseAlgorithm
from gpslab.algos.ilqr_checkpoint import AcceptedStep, ILQRPersistence, LoopState
from gpslab.algos.ilqr_policy import ILQRDivergenceError, TimeVaryingPolicyMixin
from gpslab.algos.ilqr_run import ILQRRun
from gpslab.algos.ilqr_settings import ILQRSettings
from gpslab.backward import backward_pass
from gpslab.lq import LinearGaussianController, quadratize
from gpslab.sampling import NativeRollouts, open_loop, sample, simulation_context
from gpslab.validation import as_array, resolve_horizon

__all__ = ["ILQR", "ILQRDivergenceError", "ILQRSettings"]

_INITS = ("zeros", "constant")


class ILQR(ILQRRun, ILQRPersistence, TimeVaryingPolicyMixin, BaseAlgorithm, name="ilqr"):
    """Iterative LQR / DDP trajectory optimiser with a time-varying feedback policy.

    Parameters
    ----------
    env : gymnasium.Env | str | Simulator
        Environment whose ``unwrapped`` implements :class:`gpslab.simulator.Simulator`, its
        id, or a simulator (e.g. :class:`gpslab.adapters.SimulatorAdapter`). Its
        ``cost`` is the objective.
    horizon : int, optional
        Control steps T; defaults to the env's ``horizon`` (or its spec's ``max_episode_steps``).
    init : "zeros" | "constant" | array (T, m) | Trajectory | policy
        Initial controls: zeros; ``init_value`` at every step; explicit controls; a
        :class:`gpslab.trajectory.Trajectory` (its ``u`` are the initial controls and its ``x``
        the linearisation trajectory of the *first* backward pass, so the first forward pass
        tracks ``x``); or any object with ``predict(obs, ...)`` (SB3 models, an ILQR) rolled out
        through the simulator from ``x0`` (observations from the simulator's ``observation(x)``
        when it has one, else the state; its actions mapped to controls by the env's
        ``action_to_control``). Controls are clipped to the limits.
    x0 : (n,), optional
        Start state; default ``env.reset(seed=seed)`` then ``get_state()``.
    settings : ILQRSettings, optional
        All options at once; keyword ``options`` override its fields.
    **options
        Any field of :class:`gpslab.algos.ilqr_settings.ILQRSettings` (max_iter, tol, lambda
        schedule, alphas, armijo, derivatives, second_order, control_limits, native, ...): the
        defaults and their meaning are documented there, once.
    seed : int, optional
        Seeds the env reset that gives ``x0`` and ``self.rng``. The optimiser itself is
        deterministic: the same seed, env and settings give the same trajectory, gains and
        history (up to the timings).
    checkpoint : path, optional
        Write a training checkpoint there after every completed iteration of :meth:`learn`
        (atomically; :mod:`gpslab.algos.ilqr_checkpoint`); :meth:`resume` continues from it.
    verbose, tensorboard_log, log_dir, env_kwargs : see :class:`gpslab.algos.base.BaseAlgorithm`.

    Attributes (after :meth:`learn`)
    --------------------------------
    policy : LinearGaussianController (zero covariance) ``u = u_bar_t + K_t (x - x_bar_t)``.
    x_bar (T+1, n), u_bar (T, m) : the optimised trajectory; K (T, m, n) its gains; k (T, m)
    the last pass's feed-forward step (~0 at convergence). x_init, u_init : the initial
    trajectory. x0, cost, cost_init, converged, stop_reason, n_iter, history (entry 0 the
    initial trajectory, then one per iteration: cost, lambda, alpha, grad_norm,
    expected/actual improvement, ratio, accepted, n_clamped, timings, num_timesteps).
    """

    settings_class = ILQRSettings
    checkpoint_file = "checkpoint.safetensors"
    progress_unit = "iterations"
    #: alphas in the first line-search batch with a native step (see :meth:`_line_search`)
    _native_first_batch = 3

    def __init__(self, env: Any, horizon: int | None = None, init: Any = "zeros", *,
                 x0: np.ndarray | None = None, settings: ILQRSettings | None = None,
                 env_kwargs: dict | None = None, seed: int | None = None, verbose: int = 0,
                 tensorboard_log: str | os.PathLike | None = None,
                 log_dir: str | os.PathLike | None = None,
                 checkpoint: str | os.PathLike | None = None, _init_setup_model: bool = True,
                 **options: Any):
        if horizon is not None:
            options["horizon"] = horizon
        base = settings.to_dict() if settings is not None else {}
        self.settings = s = ILQRSettings.from_dict(base, **options)  # checked before any env
        if isinstance(init, str) and init not in _INITS:
            raise ValueError(f"init must be one of {_INITS}, an array (T, m), a Trajectory or a "
                             f"policy with predict(), got {init!r}")
        super().__init__(env, env_kwargs=env_kwargs, seed=seed, verbose=verbose,
                         tensorboard_log=tensorboard_log, log_dir=log_dir)
        sim = self.sim
        # without an env (load) the saved arrays give the horizon
        self.horizon = resolve_horizon(s.horizon, sim, self.env) if sim is not None else s.horizon
        self.alphas = np.array(s.alphas if s.alphas is not None else 0.5 ** np.arange(10))
        self._alpha_list = self.alphas.tolist()
        self.history: list[dict[str, Any]] = []
        self.converged, self.stop_reason, self.n_iter = False, None, 0
        self.cost = self.cost_init = float("nan")
        self.lam, self._dlam = s.lambda_init, 1.0
        self._lin_x: np.ndarray | None = None
        self._setup_timesteps = 0
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self._resume_state: LoopState | None = None  # set by resume(): where learn continues
        self._log_rows = 0  # logger rows written (a resumed progress.csv keeps them)
        self.policy: LinearGaussianController | None = None
        self.init_kind = init if isinstance(init, str) else type(init).__name__
        if sim is not None:
            self.state_dim, self.action_dim = int(sim.state_dim), int(sim.action_dim)
            self.action_low = np.asarray(sim.action_low, dtype=float).reshape(self.action_dim)
            self.action_high = np.asarray(sim.action_high, dtype=float).reshape(self.action_dim)
            self._check_options()
        if _init_setup_model:
            if sim is None:
                raise ValueError("env must be given (a Gymnasium env, an env id or a Simulator)")
            self._setup_model(init, x0)

    # -- setup ------------------------------------------------------------------------------------
    def _check_options(self) -> None:
        s, sim = self.settings, self.sim
        if s.derivatives == "env":
            if not hasattr(sim, "dynamics_jacobians"):
                raise ValueError("derivatives='env' but the simulator has no dynamics_jacobians; "
                                 "use 'fd' or 'auto'")
            if s.second_order and not hasattr(sim, "dynamics_hessians"):
                raise ValueError("derivatives='env' with second_order=True needs the "
                                 "simulator's dynamics_hessians; use 'fd' or 'auto'")
        ns = sim.native_step() if (s.native is not False and hasattr(sim, "native_step")) else None
        if s.native is True and ns is None:
            raise ValueError("native=True but the simulator has no native_step()")
        self.uses_native = ns is not None

    def _setup_model(self, init: Any, x0: Any) -> None:
        sim, T, n, m = self.sim, self.horizon, self.state_dim, self.action_dim
        if x0 is None:
            if self.env is not None:
                self.env.reset(seed=self.seed)
            elif hasattr(sim, "reset"):
                sim.reset(seed=self.seed)
            x0 = sim.get_state()
        self.x0 = np.ascontiguousarray(as_array("x0", x0, shape=(n,)))
        u, self._lin_x = self._initial_controls(init)
        u = np.ascontiguousarray(np.clip(u, self.action_low, self.action_high))
        run = open_loop(sim, self.x0, u, cost=True, native=self._native_pair())
        J = float(run.cost[0, 0])
        if not np.isfinite(J):
            bad = np.flatnonzero(~np.all(np.isfinite(run.x[0, 0]), axis=1))
            where = f"state non-finite from step {bad[0]}" if bad.size else "cost not finite"
            raise ILQRDivergenceError(
                f"the initial rollout (init={self.init_kind!r}) from x0={self.x0.tolist()} is "
                f"not finite ({where}); choose another init or x0")
        self.u_init, self.x_init = u.copy(), run.x[0, 0].copy()
        self.u_bar, self.x_bar = u.copy(), run.x[0, 0].copy()
        self.cost = self.cost_init = J
        self._setup_timesteps = int(self.num_timesteps)
        self.K, self.k = np.zeros((T, m, n)), np.zeros((T, m))
        self._make_policy()

    def restart(self, x0: np.ndarray, u: np.ndarray) -> ILQR:
        """Make the rollout of controls ``u`` (T, m) from state ``x0`` (n,) the nominal
        trajectory (a receding-horizon planner's shifted plan, :class:`gpslab.algos.MPC`);
        :meth:`learn` then iterates from it. The rollout is counted."""
        self._setup_model(u, x0)
        return self

    def _native_pair(self):
        """The sampler's compiled rollouts (:class:`gpslab.sampling.NativeRollouts`), the
        cost's compiled form made from its current weights; False without a native step."""
        return NativeRollouts(self.sim) if self.uses_native else False

    # -- pieces of an iteration -------------------------------------------------------------------
    def _approximate(self, x: np.ndarray, u: np.ndarray):
        s = self.settings
        return quadratize(self.sim, x, u, derivatives=s.derivatives, fd_eps=s.fd_eps,
                          second_order=s.second_order)

    def _where(self) -> str:
        """The start (ILQR's one condition), for error messages."""
        return "x0=" + np.array2string(self.x0, precision=4, threshold=8, separator=", ")

    def _backward(self, lq, lam: float, k_warm: np.ndarray):
        return backward_pass(lq, lam, self.action_low, self.action_high,
                             mode=self.settings.control_limits, k_warm=k_warm)

    def _lambda_up(self) -> None:
        s = self.settings
        if s.lambda_schedule == "quadratic":  # Tassa's schedule
            self._dlam = max(self._dlam * s.lambda_factor, s.lambda_factor)
            self.lam = max(self.lam * self._dlam, s.lambda_min)
        else:
            self.lam = max(self.lam * s.lambda_factor, s.lambda_min)

    def _lambda_down(self) -> None:
        s = self.settings
        if s.lambda_schedule == "quadratic":
            self._dlam = min(self._dlam / s.lambda_factor, 1.0 / s.lambda_factor)
            self.lam = max(self.lam * self._dlam, s.lambda_min)
        else:
            self.lam = max(self.lam / s.lambda_factor, s.lambda_min)

    # -- training ---------------------------------------------------------------------------------
    def learn(self, total_timesteps: int | None = None, callback: Any = None,
              progress_bar: bool = False, log_interval: int = 1,
              reset_num_timesteps: bool = True, deadline: float | None = None) -> ILQR:
        """Iterate until convergence, ``max_iter``, or ``total_timesteps`` transitions.

        ``total_timesteps``: budget of simulator transitions (``num_timesteps``); the run stops
        after the iteration that reaches it (None: no budget). ``callback``: an SB3 callback,
        a list of them, a callable ``f(locals, globals) -> bool`` or None; ``on_step()`` runs
        once per iteration and False stops. ``progress_bar``: a bar over iterations.
        ``log_interval``: dump the logger every that many iterations. ``reset_num_timesteps``:
        reset the count and ``history`` (a second ``learn`` always continues from the current
        trajectory). ``deadline``: a ``time.perf_counter()`` value after which no further
        iteration starts (``stop_reason="deadline"``; a planner's time budget). A model from
        :meth:`resume` continues its run (``total_timesteps`` None: the interrupted call's).
        With ``checkpoint`` set, the loop state is written there after every iteration.
        Returns self; raises :class:`ILQRDivergenceError` when non-finite values leave no way on.
        """
        loop = self._setup_learn(total_timesteps, callback, progress_bar, log_interval,
                                 reset_num_timesteps, deadline)
        if loop is None:  # a finished run's checkpoint: nothing left to do
            return self
        while loop.stop is None:
            self._iterate(loop)
            self._checkpoint_iteration(loop)
        self._final_gains(loop)
        self._finish_learn(loop)
        return self

    def _iterate(self, loop: LoopState) -> None:
        """One iteration: approximate -> backward pass -> (converged?) -> line search ->
        accept the step or raise lambda; recorded in ``history``, ``loop.stop`` set by the
        stopping tests."""
        t_iter, J = time.perf_counter(), self.cost
        loop.iteration += 1
        lq = self._approximation(loop)
        t_back = time.perf_counter()
        K, k, dV, fail_t, n_clamped, _ = self._backward(lq, self.lam, loop.k_warm)
        t_fwd = time.perf_counter()
        entry = self._entry(loop, J, n_clamped, t_back - t_iter, t_fwd - t_back)
        candidate = None
        if fail_t >= 0:
            self._nonfinite_pass(loop, fail_t, entry)
        else:
            expected = self._expected_improvements(loop, K, k, dV, entry)
            if self._converged(loop, J, expected[0], entry):
                self._record_iteration(loop, entry, t_iter)
                return
            candidate = self._line_search(loop, K, k, expected, J, entry)
            entry["time_line_search_s"] = time.perf_counter() - t_fwd
        if candidate is not None:
            self._accept(loop, candidate, k, entry)
        else:
            self._reject(loop)
        loop.first_tracking = False
        self._lin_x = None
        keep_going = self._record_iteration(loop, entry, t_iter)
        loop.stop = self._stop_test(loop, J, entry, keep_going)

    def _entry(self, loop: LoopState, J: float, n_clamped: int, time_derivatives_s: float,
               time_backward_s: float) -> dict[str, Any]:
        """The ``history`` entry of this iteration, before its line search (no step yet)."""
        return dict(iteration=loop.iteration, cost=J, lambda_=self.lam, alpha=0.0,
                    grad_norm=float("nan"), expected_improvement=0.0, actual_improvement=0.0,
                    ratio=float("nan"), accepted=False, n_clamped=int(n_clamped),
                    time_derivatives_s=time_derivatives_s, time_backward_s=time_backward_s)

    def _approximation(self, loop: LoopState):
        """The LQ approximation along ``loop.x_lin`` (kept after a rejected step)."""
        if loop.lq is None:
            with simulation_context(lambda i=loop.iteration: f"iteration {i}, derivatives along "
                                    f"the trajectory from {self._where()}", wrap_any=True):
                loop.lq = self._approximate(loop.x_lin, self.u_bar)
        return loop.lq

    def _nonfinite_pass(self, loop: LoopState, fail_t: int, entry: dict) -> None:
        """The backward pass met a non-finite Q at ``fail_t``. Non-finite derivatives after a
        step undo that step (nothing accepted before it is lost); along the initial trajectory
        they end the run. Otherwise only lambda was too small: the caller raises it."""
        lq = loop.lq
        bad = [f.name for f in dataclasses.fields(lq)
               if isinstance(getattr(lq, f.name), np.ndarray)
               and not np.all(np.isfinite(getattr(lq, f.name)))]
        if not bad:
            entry["cause"] = f"non-finite Q at t={fail_t}"
            return
        if loop.prev is None:
            raise ILQRDivergenceError(
                f"iteration {loop.iteration}: non-finite derivatives ({', '.join(bad)}) along "
                "the initial trajectory; the simulator or cost returned NaN/inf near it")
        p, loop.prev = loop.prev, None
        self.x_bar, self.u_bar, self.cost = p.x_bar, p.u_bar, p.cost
        loop.x_lin, loop.lq, loop.fresh, loop.k_warm = p.x_bar, p.lq, p.fresh, p.k_warm
        entry["cost"] = self.cost
        entry["cause"] = (f"non-finite derivatives ({', '.join(bad)}) after the last step; "
                          "step undone")

    def _expected_improvements(self, loop: LoopState, K, k, dV, entry: dict) -> list[float]:
        """The model's expected improvement at every alpha (3.18) and the gradient norm, from
        a finite backward pass; its gains are the fresh ones along the current trajectory."""
        if not loop.first_tracking:
            loop.fresh = (K, k)
        grad_norm = float(np.max(np.abs(k) / (np.abs(self.u_bar) + 1.0)))
        d1, d2 = float(dV[0]), float(dV[1])
        expected = [-(a * d1 + a * a * d2) for a in self._alpha_list]
        entry.update(grad_norm=grad_norm, expected_improvement=expected[0])
        return expected

    def _converged(self, loop: LoopState, J: float, expected: float, entry: dict) -> bool:
        """Converged before any line search: (almost) no gradient, or the model itself expects
        no progress, at an undamped lambda (a large lambda also makes k and dV small)."""
        s, grad_norm = self.settings, entry["grad_norm"]
        if (self.lam <= s.lambda_init and not loop.first_tracking
                and (grad_norm < s.tol_grad or expected < s.tol * max(abs(J), 1e-300))):
            self.converged = True
            loop.stop = "tol_grad" if grad_norm < s.tol_grad else "tol"
            return True
        return False

    def _accept(self, loop: LoopState, candidate, k: np.ndarray, entry: dict) -> None:
        """The candidate becomes the nominal trajectory (the old one kept in ``loop.prev``);
        a full step lowers lambda, a short one raises it (crocoddyl's th_stepdec /
        th_stepinc: the model is good, or over-reaches)."""
        s = self.settings
        loop.n_accepted += 1
        loop.prev = AcceptedStep(self.x_bar, self.u_bar, self.cost, loop.lq, loop.fresh,
                                 loop.k_warm)
        x, u, cost = candidate
        self.x_bar, self.u_bar = np.ascontiguousarray(x), np.ascontiguousarray(u)
        self.cost = entry["cost"] = cost
        loop.x_lin, loop.lq, loop.fresh, loop.k_warm = self.x_bar, None, None, k
        if entry["alpha"] >= s.step_thresholds[1]:
            self._lambda_down()
        elif entry["alpha"] <= s.step_thresholds[0]:
            self._lambda_up()

    def _reject(self, loop: LoopState) -> None:
        """No step: more damping (and a Trajectory init linearises along its rollout now)."""
        if loop.first_tracking:
            loop.x_lin, loop.lq = self.x_bar, None
        self._lambda_up()

    def _stop_test(self, loop: LoopState, J: float, entry: dict, keep_going: bool) -> str | None:
        """Why the run ends after this iteration (``stop_reason``), None: it goes on. Raises
        :class:`ILQRDivergenceError` when lambda ran out and no candidate was ever finite."""
        s = self.settings
        if entry["accepted"] and entry["actual_improvement"] < s.tol * max(abs(J), 1e-300):
            self.converged = True
            return "tol"
        if not entry["accepted"] and self.lam > s.lambda_max:
            if loop.n_accepted == 0 and loop.all_nonfinite:
                raise ILQRDivergenceError(
                    f"iteration {loop.iteration}: no finite candidate at any step size up to "
                    f"lambda={self.lam:.3g} ({entry.get('cause')}); the simulator diverges "
                    "near the initial trajectory")
            self.converged = True
            return "lambda_max"
        if not keep_going:
            return "callback"
        if self._budget_spent(loop):
            return "total_timesteps"
        if loop.deadline is not None and time.perf_counter() >= loop.deadline:
            return "deadline"
        return "max_iter" if loop.iteration >= s.max_iter else None

    def _line_search(self, loop: LoopState, K, k, expected, J: float, entry: dict):
        """Batched forward passes over the alphas (3.18) from x0; fills ``entry`` and
        ``loop.all_nonfinite``.

        Returns the accepted candidate ``(x (T+1, n), u (T, m), cost)`` or None; the candidates
        evaluated whose rollout diverged are counted in ``entry["diverged_candidates"]``.
        Accepts the largest alpha whose actual improvement is positive and more than ``armijo``
        times the expected one (any improvement in a Trajectory init's first iteration, whose
        model is about the given, possibly infeasible, trajectory). Through ``step_state`` every
        alpha is one batch; with a native step, where a rollout costs microseconds, the first
        ``_native_first_batch`` alphas are one batch and the rest a second one, evaluated
        only when none of the first is accepted (the accepted alpha is the same either way).
        """
        A = self.alphas.shape[0]
        c = min(self._native_first_batch, A) if self.uses_native else A
        chunks = [(0, c)] + ([(c, A)] if c < A else [])
        ctrl = LinearGaussianController._trusted(K, k, loop.x_lin, self.u_bar)
        armijo = 0.0 if loop.first_tracking else self.settings.armijo  # 0: any improvement
        costs: list[float] = []
        with simulation_context(lambda i=loop.iteration: f"iteration {i}, line search from "
                                f"{self._where()}"):
            for lo, hi in chunks:
                alphas = self.alphas[lo:hi]
                run = (self._native.line_search(ctrl, self.x0, alphas) if self._native
                       else sample(self.sim, ctrl, self.x0, alphas=alphas, native=False))
                costs += run.cost[:, 0].tolist()
                j = self._acceptable(costs, lo, expected, J, armijo, entry)
                if j is not None:
                    loop.all_nonfinite = False
                    return run.x[j - lo, 0], run.u[j - lo, 0], costs[j]
        loop.all_nonfinite = not any(math.isfinite(v) for v in costs)
        actual = J - costs[0]
        entry.update(alpha=0.0, accepted=False, expected_improvement=expected[0],
                     actual_improvement=actual,
                     ratio=actual / expected[0] if expected[0] > 0 else math.nan)
        entry["cause"] = ("every candidate non-finite (NaN/inf states or cost)"
                          if loop.all_nonfinite else "insufficient decrease")
        return None

    def _acceptable(self, costs: list[float], lo: int, expected: list[float], J: float,
                    armijo: float, entry: dict) -> int | None:
        """The first alpha from index ``lo`` on whose cost lowers J by more than ``armijo``
        times the expected improvement (recorded in ``entry``), or None. A test on a few
        Python floats: cheaper than numpy temporaries here."""
        for j in range(lo, len(costs)):
            cost_j = costs[j]
            if not math.isfinite(cost_j):  # a rollout that diverged (counted in the log)
                entry["diverged_candidates"] = entry.get("diverged_candidates", 0) + 1
            exp, actual = expected[j], J - cost_j
            ratio = actual / exp if exp > 0 else math.nan
            if math.isfinite(cost_j) and actual > 0 and (armijo == 0 or not exp > 0
                                                         or ratio > armijo):
                entry.update(alpha=self._alpha_list[j], accepted=True, expected_improvement=exp,
                             actual_improvement=actual, ratio=ratio)
                return j
        return None

    def _final_gains(self, loop: LoopState) -> None:
        """Feedback gains along the final (x_bar, u_bar) for :meth:`predict`.

        From a backward pass along the final trajectory at ``min(lambda, lambda_init)`` (a
        lambda inflated by the last rejected steps would damp the feedback): reused from the
        last iteration when it had one, computed otherwise. If that pass is not finite the
        previous finite gains are kept.
        """
        fresh = loop.fresh
        if fresh is not None and self.lam <= self.settings.lambda_init:
            self.K, self.k = fresh
            return
        lam = min(self.lam, self.settings.lambda_init)
        lq = loop.lq if fresh is not None and loop.lq is not None else \
            self._approximate(self.x_bar, self.u_bar)
        K, k, _, fail_t, _, _ = self._backward(lq, lam, loop.k_warm)
        # the backward pass stops at non-finite Q; finite Q can still give inf gains
        if fail_t < 0 and np.isfinite(K.sum() + k.sum()):
            self.K, self.k = K, k
        elif fresh is not None:
            self.K, self.k = fresh
