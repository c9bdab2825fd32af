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

One iteration (:meth:`ILQR.learn`) is made of the shared LQ pieces:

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
``ILQR(..., checkpoint=path)`` writes the loop state after every iteration and
``ILQR.resume(path, env).learn()`` continues a killed run exactly
(:mod:`gpslab.algos.ilqr_checkpoint`).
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
from gpslab.algos.ilqr_checkpoint import INTERRUPTIONS, ILQRPersistence, LoopState
from gpslab.algos.ilqr_policy import ILQRDivergenceError, TimeVaryingPolicyMixin
from gpslab.algos.ilqr_settings import ILQRSettings
from gpslab.backward import backward_pass
from gpslab.lq import LinearGaussianController, quadratize
from gpslab.sampling import NativeRollouts, open_loop, sample, simulation_context
from gpslab.validation import as_array, check_horizon

__all__ = ["ILQR", "ILQRDivergenceError", "ILQRSettings"]

_INITS = ("zeros", "constant")


class ILQR(ILQRPersistence, TimeVaryingPolicyMixin, BaseAlgorithm):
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
        self.horizon = s.horizon
        if self.horizon is None and sim is not None:
            h = getattr(sim, "horizon", None)
            if h is None and self.env is not None and self.env.spec is not None:
                h = self.env.spec.max_episode_steps
            if h is None:
                raise ValueError("horizon must be given: the env has no 'horizon' attribute")
            self.horizon = check_horizon("horizon", h)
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
        if self.sim is None:
            raise ValueError("this model has no environment; pass env= to load() to train it")
        s = self.settings
        if total_timesteps is not None:
            total_timesteps = check_horizon("total_timesteps", total_timesteps)
        log_interval = check_horizon("log_interval", log_interval)
        st, self._resume_state = self._resume_state, None
        if st is not None and st.finished:  # a finished run's checkpoint: nothing left to do
            return self
        if reset_num_timesteps and st is None:  # the setup's rollout still counts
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
        if st is None:
            st = LoopState.start(self, total_timesteps)
        elif total_timesteps is None:
            total_timesteps = st.total_timesteps
        # the loop state as locals (LoopState documents each): a checkpoint writes them
        x_lin, first_tracking, lq, fresh = st.x_lin, st.first_tracking, st.lq, st.fresh
        k_warm, n_accepted, all_nonfinite, prev = st.k_warm, st.n_accepted, st.all_nonfinite, st.prev
        # a run resumed after its budget stop has nothing left (an uninterrupted one stopped)
        spent = bool(st.iteration) and total_timesteps is not None \
            and self.num_timesteps >= total_timesteps
        self.converged, self.stop_reason = False, "total_timesteps" if spent else "max_iter"
        start = time.perf_counter() - st.elapsed_s
        iteration = st.iteration
        for iteration in range(st.iteration + 1, (st.iteration if spent else s.max_iter) + 1):
            t_iter = time.perf_counter()
            J = self.cost
            if lq is None:
                with simulation_context(lambda i=iteration: f"iteration {i}, derivatives along the "
                                        f"trajectory from {self._where()}", wrap_any=True):
                    lq = self._approximate(x_lin, self.u_bar)
            t_back = time.perf_counter()
            K, k, dV, fail_t, n_clamped, _ = self._backward(lq, self.lam, k_warm)
            t_fwd = time.perf_counter()
            entry: dict[str, Any] = dict(iteration=iteration, cost=J, lambda_=self.lam,
                                         alpha=0.0, grad_norm=float("nan"),
                                         expected_improvement=0.0, actual_improvement=0.0,
                                         ratio=float("nan"), accepted=False,
                                         n_clamped=int(n_clamped),
                                         time_derivatives_s=t_back - t_iter,
                                         time_backward_s=t_fwd - t_back)
            if fail_t >= 0:
                bad = [f.name for f in dataclasses.fields(lq)
                       if isinstance(getattr(lq, f.name), np.ndarray)
                       and not np.all(np.isfinite(getattr(lq, f.name)))]
                if bad and prev is None:
                    raise ILQRDivergenceError(
                        f"iteration {iteration}: non-finite derivatives ({', '.join(bad)}) "
                        "along the initial trajectory; the simulator or cost returned NaN/inf "
                        "near it")
                if bad:
                    # the last accepted step reached states where the simulator's derivatives
                    # are not finite: undo it and damp more (nothing accepted so far is lost)
                    self.x_bar, self.u_bar, self.cost, lq, fresh, k_warm = prev
                    x_lin, prev = self.x_bar, None
                    entry["cost"] = self.cost
                    entry["cause"] = (f"non-finite derivatives ({', '.join(bad)}) after the "
                                      "last step; step undone")
                else:
                    entry["cause"] = f"non-finite Q at t={fail_t}"
            else:
                if not first_tracking:
                    fresh = (K, k)
                grad_norm = float(np.max(np.abs(k) / (np.abs(self.u_bar) + 1.0)))
                d1, d2 = float(dV[0]), float(dV[1])
                expected = [-(a * d1 + a * a * d2) for a in self._alpha_list]
                entry.update(grad_norm=grad_norm, expected_improvement=expected[0])
                # converged: (almost) no gradient, or the model itself expects no progress,
                # at an undamped lambda (a large lambda also makes k and dV small)
                if (self.lam <= s.lambda_init and not first_tracking
                        and (grad_norm < s.tol_grad
                             or expected[0] < s.tol * max(abs(J), 1e-300))):
                    self.converged = True
                    self.stop_reason = "tol_grad" if grad_norm < s.tol_grad else "tol"
                    self._finish_entry(entry, t_iter, callback, log_interval, iteration)
                    break
                with simulation_context(lambda i=iteration: f"iteration {i}, line search from "
                                        f"{self._where()}"):
                    X, U, a, costs, new_cost = self._line_search(
                        K, k, expected, J, x_lin, first_tracking, entry)
                entry["time_line_search_s"] = time.perf_counter() - t_fwd
                all_nonfinite = not np.any(np.isfinite(costs))
            accepted = entry["accepted"]
            if accepted:
                n_accepted += 1
                prev = (self.x_bar, self.u_bar, self.cost, lq, fresh, k_warm)
                self.x_bar, self.u_bar = np.ascontiguousarray(X[a]), np.ascontiguousarray(U[a])
                self.cost = entry["cost"] = new_cost
                x_lin, lq, fresh, k_warm = self.x_bar, None, None, k
                # a full step says the model is good (less damping), a short one that it
                # over-reaches (more damping), as crocoddyl's th_stepdec / th_stepinc
                if entry["alpha"] >= s.step_thresholds[1]:
                    self._lambda_down()
                elif entry["alpha"] <= s.step_thresholds[0]:
                    self._lambda_up()
            else:
                if first_tracking:  # fall back to linearising along the rolled-out trajectory
                    x_lin, lq = self.x_bar, None
                self._lambda_up()
            first_tracking = False
            self._lin_x = None
            keep_going = self._finish_entry(entry, t_iter, callback, log_interval, iteration)
            if accepted and entry["actual_improvement"] < s.tol * max(abs(J), 1e-300):
                self.converged, self.stop_reason = True, "tol"
                break
            if not accepted and self.lam > s.lambda_max:
                if n_accepted == 0 and all_nonfinite:
                    raise ILQRDivergenceError(
                        f"iteration {iteration}: no finite candidate at any step size up to "
                        f"lambda={self.lam:.3g} ({entry.get('cause')}); the simulator "
                        "diverges near the initial trajectory")
                self.converged, self.stop_reason = True, "lambda_max"
                break
            if self.checkpoint is not None:
                self.save_checkpoint(self.checkpoint, LoopState(
                    iteration, x_lin, k_warm, lq, fresh, prev, first_tracking, n_accepted,
                    all_nonfinite, total_timesteps, time.perf_counter() - start))
            if not keep_going:
                self.stop_reason = "callback"
                break
            if total_timesteps is not None and self.num_timesteps >= total_timesteps:
                self.stop_reason = "total_timesteps"
                break
            if deadline is not None and time.perf_counter() >= deadline:
                self.stop_reason = "deadline"
                break
        self.n_iter = iteration
        self._final_gains(lq if fresh is not None else None, fresh, k_warm)
        self._make_policy()
        self.train_time_s = time.perf_counter() - start
        if self._logging:
            self.logger.record("train/converged", int(self.converged))
            self.logger.dump(step=self.num_timesteps)
            self._log_rows += 1
        if self.checkpoint is not None and self.stop_reason not in INTERRUPTIONS:
            self.save_checkpoint(self.checkpoint, LoopState(
                iteration, x_lin, k_warm, lq, fresh, prev, first_tracking, n_accepted,
                all_nonfinite, total_timesteps, self.train_time_s, finished=True))
        callback.on_training_end()
        return self

    def _line_search(self, K, k, expected, J, x_lin, first_tracking, entry):
        """Batched forward passes over the alphas; fills ``entry``.

        Returns the candidates' X, U, the accepted one's index among them, the costs of all
        alphas (inf where not evaluated or not finite) and the accepted cost; the candidates
        evaluated whose rollout diverged are counted in ``entry["diverged_candidates"]``. Accepts the
        largest alpha whose actual improvement is positive and more than ``armijo`` times the
        expected one (any improvement in a Trajectory init's first iteration, whose model is
        about the given, possibly infeasible, trajectory). Through ``step_state`` every alpha
        is one batch; with a native step, where a rollout costs microseconds, the first
        ``_native_first_batch`` alphas are one batch and the rest a second one, evaluated
        only when none of the first is accepted (the accepted alpha is the same either way).
        """
        A = self.alphas.shape[0]
        c = min(self._native_first_batch, A) if self.uses_native else A
        chunks = [(0, c)] + ([(c, A)] if c < A else [])
        ctrl = LinearGaussianController._trusted(K, k, x_lin, self.u_bar)
        all_costs = [math.inf] * A
        first = None
        armijo = 0.0 if first_tracking else self.settings.armijo  # 0: any improvement
        alpha_list = self._alpha_list
        for lo, hi in chunks:
            alphas = self.alphas[lo:hi]
            run = (self._native.line_search(ctrl, self.x0, alphas) if self._native  # fast path
                   else sample(self.sim, ctrl, self.x0, alphas=alphas, native=False))
            costs = run.cost[:, 0].tolist()
            # the acceptance test on a few Python floats: cheaper than numpy temporaries here
            for i, cost_i in enumerate(costs):
                j = lo + i
                all_costs[j] = cost_i
                if not math.isfinite(cost_i):  # a rollout that diverged (counted in the log)
                    entry["diverged_candidates"] = entry.get("diverged_candidates", 0) + 1
                exp, actual = expected[j], J - cost_i
                ratio = actual / exp if exp > 0 else math.nan
                if first is None:
                    first = (exp, actual, ratio)
                ok = math.isfinite(cost_i) and actual > 0 and (armijo == 0 or not exp > 0
                                                               or ratio > armijo)
                if ok:
                    entry.update(alpha=alpha_list[j], accepted=True, expected_improvement=exp,
                                 actual_improvement=actual, ratio=ratio)
                    return run.x[:, 0], run.u[:, 0], i, np.array(all_costs), cost_i
        entry.update(alpha=0.0, accepted=False, expected_improvement=first[0],
                     actual_improvement=first[1], ratio=first[2])
        entry["cause"] = ("every candidate non-finite (NaN/inf states or cost)"
                          if not any(math.isfinite(v) for v in all_costs)
                          else "insufficient decrease")
        return None, None, 0, np.array(all_costs), J

    def _finish_entry(self, entry, t_iter, callback, log_interval, iteration) -> bool:
        """Record one iteration in history and the logger; run the callback. False: stop."""
        entry["lambda"] = entry.pop("lambda_")
        entry["time_s"] = time.perf_counter() - t_iter
        entry["num_timesteps"] = int(self.num_timesteps)
        self.history.append(entry)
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
            if iteration % log_interval == 0:
                lg.dump(step=self.num_timesteps)
                self._log_rows += 1
        callback.update_locals({"iteration": iteration, "entry": entry})
        return bool(callback.on_step())

    def _final_gains(self, lq, fresh, k_warm) -> None:
        """Feedback gains along the final (x_bar, u_bar) for :meth:`predict`.

        From a backward pass along the final trajectory at ``min(lambda, lambda_init)`` (a
        lambda inflated by the last rejected steps would damp the feedback): reused from the
        last iteration when it had one, computed otherwise. If that pass is not finite the
        previous finite gains are kept.
        """
        lam = min(self.lam, self.settings.lambda_init)
        if fresh is not None and self.lam <= self.settings.lambda_init:
            self.K, self.k = fresh
            return
        lq = lq if lq is not None else self._approximate(self.x_bar, self.u_bar)
        K, k, _, fail_t, _, _ = self._backward(lq, lam, k_warm)
        # the backward pass stops at non-finite Q; finite Q can still give inf gains
        if fail_t < 0 and np.isfinite(K.sum() + k.sum()):
            self.K, self.k = K, k
            return
        if fresh is not None:
            self.K, self.k = fresh

