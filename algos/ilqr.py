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

One iteration (:meth:`ILQR.learn`):

1. derivatives along the nominal trajectory (x_bar, u_bar): dynamics Jacobians from the
   simulator by central finite differences in one batched call (thesis 3.1), or analytic ones
   when the env provides them (``derivatives=``); cost derivatives from the cost object;
   with ``second_order=True`` (DDP) also the dynamics Hessians;
2. backward pass (3.9-3.17, :func:`gpslab.algos.ilqr_core.backward_pass`, compiled): Q_uu
   regularised by eigen-decomposition with non-positive eigenvalues clamped and lambda added
   (3.3), control limits handled by a box-constrained QP on du (Tassa et al. 2014);
3. forward pass (3.18) for all line-search step sizes alpha at once (one batched
   ``step_state`` call per time step, or a compiled rollout when the simulator has a native
   step); the largest alpha whose actual improvement is at least ``armijo`` times the
   improvement the backward pass expects is accepted;
4. lambda schedule (3.4): divided by ``lambda_factor`` on success, multiplied on failure;
   stop at relative cost change < ``tol``, a small gradient, lambda > ``lambda_max``,
   ``max_iter`` or the ``total_timesteps`` budget.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from gpslab.algos import ilqr_core
from gpslab.algos.base import BaseAlgorithm
from gpslab.serialization import PolicyFileError
from gpslab.simulator import fd_hessians, fd_jacobians
from gpslab.trajectory import Trajectory
from gpslab.validation import as_array, check_horizon, check_positive

__all__ = ["ILQR", "ILQRDivergenceError", "compare_ddp"]

_INITS = ("zeros", "constant")
_DERIVATIVES = ("auto", "fd", "analytic")
_LIMIT_MODES = {"boxqp": ilqr_core.MODE_BOXQP, "clamp": ilqr_core.MODE_CLAMP}
_SCHEDULES = ("multiplicative", "quadratic")


class ILQRDivergenceError(RuntimeError):
    """The simulator or the cost produced non-finite values that iLQR could not get around."""


def _default_alphas() -> np.ndarray:
    return 0.5 ** np.arange(10)


class ILQR(BaseAlgorithm):
    """Iterative LQR / DDP trajectory optimiser with a time-varying feedback policy.

    Parameters
    ----------
    env : gymnasium.Env | str | Simulator
        Environment whose ``unwrapped`` implements :class:`gpslab.simulator.Simulator`, its
        id, or a simulator (e.g. :class:`gpslab.algos.adapters.SimulatorAdapter` for an env
        gpslab did not define). Its ``cost`` is the objective.
    horizon : int, optional
        Number of control steps T; defaults to the env's ``horizon`` attribute (or its spec's
        ``max_episode_steps``).
    init : "zeros" | "constant" | array (T, m) | Trajectory | policy
        Initial controls: zeros; ``init_value`` at every step; explicit controls; a
        :class:`gpslab.trajectory.Trajectory` (its ``u`` are the initial controls and its
        ``x`` the linearisation trajectory of the *first* backward pass, so the first forward
        pass tracks ``x`` with the first pass's gains; afterwards everything runs along the
        rolled-out trajectory); or any object with ``predict(obs, ...)`` (SB3 models, an ILQR),
        rolled out through the simulator from ``x0`` (observations from the simulator's
        ``observation(x)`` when it has one, else the state). Controls are clipped to the limits.
    init_value : float or (m,)
        Torque of ``init="constant"`` (default 2.0, thesis 3.5.2).
    x0 : (n,), optional
        Start state; default: ``env.reset(seed=seed)`` then ``get_state()``.
    max_iter : int
        Maximum iterations (one backward + one batched forward pass each, accepted or not).
    tol : float
        Stop when an accepted step lowers the cost by less than ``tol * |J|``, or when the
        backward pass expects less than that (at an unregularised lambda).
    tol_grad : float
        Stop when ``max_t,i |k_t,i| / (|u_t,i| + 1) < tol_grad`` (Tassa's gradient norm) at an
        unregularised lambda.
    lambda_init, lambda_min, lambda_max : float
        Regulariser added to the eigenvalues of Q_uu (thesis 3.3): start, floor, and the
        ceiling above which the optimiser stops (thesis 3.4: no step helps any more).
    lambda_factor : float > 1
        lambda is multiplied by it after a rejected iteration and divided by it after an
        accepted full-ish step (see ``step_thresholds``) with
        ``lambda_schedule="multiplicative"`` (thesis 3.4); with ``"quadratic"`` it is the base
        of Tassa's schedule (the factor itself grows on repeated failures).
    alphas : sequence of float in (0, 1], optional
        Line-search step sizes, all evaluated in one batch; default ``0.5 ** arange(10)``.
    armijo : float in (0, 1)
        Minimum ratio of actual to expected improvement for a step to be accepted; the
        largest acceptable alpha is taken.
    step_thresholds : (lo, hi)
        After an accepted step with ``alpha >= hi`` lambda falls; with ``alpha <= lo`` it
        rises (the quadratic model over-reached, damping gives better directions than a
        shortened Newton step); in between it stays (as crocoddyl's th_stepinc/th_stepdec).
    derivatives : "auto" | "fd" | "analytic"
        Dynamics derivatives: central finite differences from ``step_state``, the env's
        ``dynamics_jacobians``/``dynamics_hessians``, or analytic when available (auto).
    fd_eps : float
        Perturbation of the finite differences (state and control units).
    second_order : bool
        DDP: keep the second-order dynamics terms V_x' f_xx, f_uu, f_ux of 3.11-3.13.
    control_limits : "boxqp" | "clamp"
        Limits inside the backward pass as a box-constrained QP (clamped controls get zero
        feedback rows), or an unconstrained backward pass whose controls are clipped in the
        forward pass. Either way no control outside the limits is ever applied or returned.
    native : "auto" | bool
        Use the simulator's compiled one-step transition (``native_step()``, see
        :class:`gpslab.simulator.NativeStep`) for the forward passes when it has one; it gives
        the same states as ``step_state`` without Python overhead per time step.
    seed : int, optional
        Seeds the env reset that gives ``x0`` (start noise) and ``self.rng``. The optimiser
        itself is deterministic: the same seed, env and arguments give the same trajectory,
        gains and history (up to the timings).
    verbose, tensorboard_log, log_dir, env_kwargs : see :class:`gpslab.algos.base.BaseAlgorithm`.

    Attributes (after :meth:`learn`)
    --------------------------------
    x_bar (T+1, n), u_bar (T, m) : the optimised trajectory (the last accepted forward pass).
    K (T, m, n) : feedback gains of a backward pass along (x_bar, u_bar).
    k (T, m) : that pass's feed-forward step (not applied by :meth:`predict`; ~0 at
        convergence, the accepted steps are already folded into ``u_bar``).
    x_init (T+1, n), u_init (T, m) : initial controls and their open-loop rollout from x0.
    x0 (n,), cost : float (J of x_bar, u_bar), cost_init : float, history : list of dict
    (entry 0 the initial trajectory, then one per iteration: cost after it, lambda used,
    alpha, grad_norm, expected/actual improvement, ratio, accepted, n_clamped, time_s and its
    parts time_derivatives_s / time_backward_s / time_line_search_s, num_timesteps),
    converged : bool, stop_reason : str,
    n_iter : int, num_timesteps : int (every simulator transition: rollouts, line search
    candidates and finite-difference perturbations).
    """

    #: alphas in the first line-search batch with a native step (see :meth:`_line_search`)
    _native_first_batch = 3

    _hyperparameters = (
        "horizon", "init_value", "max_iter", "tol", "tol_grad", "lambda_init", "lambda_min",
        "lambda_max", "lambda_factor", "lambda_schedule", "alphas", "armijo", "step_thresholds",
        "derivatives", "fd_eps", "second_order", "control_limits", "native",
    )

    def __init__(self, env: Any, horizon: int | None = None, init: Any = "zeros", *,
                 init_value: float | np.ndarray = 2.0, x0: np.ndarray | None = None,
                 max_iter: int = 100, tol: float = 1e-6, tol_grad: float = 1e-5,
                 lambda_init: float = 1e-4, lambda_min: float = 1e-9, lambda_max: float = 1e10,
                 lambda_factor: float = 10.0, lambda_schedule: str = "multiplicative",
                 alphas: np.ndarray | None = None, armijo: float = 1e-2,
                 step_thresholds: tuple[float, float] = (0.1, 0.9),
                 derivatives: str = "auto", fd_eps: float = 1e-5, second_order: bool = False,
                 control_limits: str = "boxqp", native: str | bool = "auto",
                 env_kwargs: dict | None = None, seed: int | None = None, verbose: int = 0,
                 tensorboard_log: str | os.PathLike | None = None,
                 log_dir: str | os.PathLike | None = None, _init_setup_model: bool = True):
        # -- hyperparameter checks first: a wrong value fails before any env is made --
        self.max_iter = check_horizon("max_iter", max_iter)
        self.tol = check_positive("tol", tol, allow_zero=True)
        self.tol_grad = check_positive("tol_grad", tol_grad, allow_zero=True)
        self.lambda_init = check_positive("lambda_init", lambda_init)
        self.lambda_min = check_positive("lambda_min", lambda_min)
        self.lambda_max = check_positive("lambda_max", lambda_max)
        if self.lambda_min > self.lambda_max:
            raise ValueError(f"lambda_min ({lambda_min!r}) must not exceed lambda_max "
                             f"({lambda_max!r})")
        if not self.lambda_min <= self.lambda_init <= self.lambda_max:
            raise ValueError(f"lambda_init must lie in [lambda_min, lambda_max] = "
                             f"[{lambda_min!r}, {lambda_max!r}], got {lambda_init!r}")
        self.lambda_factor = check_positive("lambda_factor", lambda_factor)
        if self.lambda_factor <= 1.0:
            raise ValueError(f"lambda_factor must be > 1, got {lambda_factor!r}")
        if lambda_schedule not in _SCHEDULES:
            raise ValueError(f"lambda_schedule must be one of {_SCHEDULES}, "
                             f"got {lambda_schedule!r}")
        self.lambda_schedule = lambda_schedule
        a = _default_alphas() if alphas is None else as_array("alphas", alphas, ndim=1)
        if a.size == 0 or np.any(a <= 0) or np.any(a > 1):
            raise ValueError(f"alphas must be a non-empty sequence of step sizes in (0, 1], "
                             f"got {alphas!r}")
        self.alphas = np.ascontiguousarray(np.sort(a)[::-1])
        st = as_array("step_thresholds", step_thresholds, shape=(2,))
        if not 0.0 <= st[0] <= st[1] <= 1.0:
            raise ValueError(f"step_thresholds must be (lo, hi) with 0 <= lo <= hi <= 1, got "
                             f"{step_thresholds!r}")
        self.step_thresholds = (float(st[0]), float(st[1]))
        self.armijo = check_positive("armijo", armijo)
        if self.armijo >= 1:
            raise ValueError(f"armijo must lie in (0, 1), got {armijo!r}")
        if derivatives not in _DERIVATIVES:
            raise ValueError(f"derivatives must be one of {_DERIVATIVES}, got {derivatives!r}")
        self.derivatives = derivatives
        self.fd_eps = check_positive("fd_eps", fd_eps)
        if not isinstance(second_order, (bool, np.bool_)):
            raise ValueError(f"second_order must be a bool, got {second_order!r}")
        self.second_order = bool(second_order)
        if control_limits not in _LIMIT_MODES:
            raise ValueError(f"control_limits must be one of {tuple(_LIMIT_MODES)}, "
                             f"got {control_limits!r}")
        self.control_limits = control_limits
        if native not in ("auto", True, False):
            raise ValueError(f"native must be 'auto', True or False, got {native!r}")
        self.native = native
        if isinstance(init, str) and init not in _INITS:
            raise ValueError(f"init must be one of {_INITS}, an array (T, m), a Trajectory or a "
                             f"policy with predict(), got {init!r}")
        self.init_value = init_value
        if horizon is not None:
            horizon = check_horizon("horizon", horizon)

        super().__init__(env, env_kwargs=env_kwargs, seed=seed, verbose=verbose,
                         tensorboard_log=tensorboard_log, log_dir=log_dir)
        sim = self.sim
        if horizon is None and sim is not None:
            horizon = getattr(sim, "horizon", None)
            if horizon is None and self.env is not None and self.env.spec is not None:
                horizon = self.env.spec.max_episode_steps
            if horizon is None:
                raise ValueError("horizon must be given: the env has no 'horizon' attribute")
            horizon = check_horizon("horizon", horizon)
        self.horizon = horizon
        self.history: list[dict[str, Any]] = []
        self.converged = False
        self.stop_reason: str | None = None
        self.n_iter = 0
        self.cost = float("nan")
        self.cost_init = float("nan")
        self.lam = self.lambda_init
        self._dlam = 1.0
        self._lin_x: np.ndarray | None = None
        self._native_step = None
        self._native_cost = None
        self._deriv_mode: str | None = None
        self._setup_timesteps = 0
        self.init_kind = init if isinstance(init, str) else type(init).__name__
        if sim is not None:
            self.state_dim = int(sim.state_dim)
            self.action_dim = int(sim.action_dim)
            self.action_low = np.asarray(sim.action_low, dtype=float).reshape(self.action_dim)
            self.action_high = np.asarray(sim.action_high, dtype=float).reshape(self.action_dim)
            self._resolve_options()
        if _init_setup_model:
            if sim is None:
                raise ValueError("env must be given (a Gymnasium env, an env id or a Simulator)")
            self._setup_model(init, x0)

    # -- setup ------------------------------------------------------------------------------------
    def _resolve_options(self) -> None:
        sim = self.sim
        if self.derivatives == "analytic":
            if not hasattr(sim, "dynamics_jacobians"):
                raise ValueError("derivatives='analytic' but the simulator has no "
                                 "dynamics_jacobians; use 'fd' or 'auto'")
            if self.second_order and not hasattr(sim, "dynamics_hessians"):
                raise ValueError("derivatives='analytic' with second_order=True needs the "
                                 "simulator's dynamics_hessians; use 'fd' or 'auto'")
        native = None
        if self.native is not False and hasattr(sim, "native_step"):
            native = sim.native_step()
        if self.native is True and native is None:
            raise ValueError("native=True but the simulator has no native_step()")
        self._native_step = native

    def _setup_model(self, init: Any, x0: Any) -> None:
        sim, T, n, m = self.sim, self.horizon, self.state_dim, self.action_dim
        if x0 is None:
            if self.env is not None:
                self.env.reset(seed=self.seed)
            elif hasattr(sim, "reset"):
                sim.reset(seed=self.seed)
            x0 = sim.get_state()
        self.x0 = np.ascontiguousarray(as_array("x0", x0, shape=(n,)))
        self._lin_x = None
        if isinstance(init, str):
            if init == "zeros":
                u = np.zeros((T, m))
            else:
                v = as_array("init_value", self.init_value)
                if v.size not in (1, m):
                    raise ValueError(f"init_value must be a scalar or have shape ({m},), got "
                                     f"shape {v.shape}")
                u = np.broadcast_to(v.reshape(-1), (T, m)).copy()
        elif isinstance(init, Trajectory):
            u = self._check_init_array(init.u, "init (Trajectory.u)")
            xs = as_array("init (Trajectory.x)", init.x, shape=(T + 1, n))
            gap = np.abs(np.asarray(self.sim.state_difference(xs[0], self.x0), dtype=float))
            if np.max(gap) > 1e-6:
                raise ValueError(f"init (Trajectory) starts at {xs[0].tolist()} but x0 is "
                                 f"{self.x0.tolist()}; pass x0=init.x[0] (or init=init.u to "
                                 "reuse only its controls)")
            self._lin_x = np.ascontiguousarray(xs)
        elif hasattr(init, "predict") and callable(init.predict):
            u = self._policy_controls(init)
        else:
            u = self._check_init_array(init, "init")
        u = np.ascontiguousarray(np.clip(u, self.action_low, self.action_high))
        X, _, finite = self._rollout(np.zeros((T, m, n)), np.zeros((T, m)), np.zeros(1), u,
                                     x_ref=np.zeros((T + 1, n)))
        J = float(self._total_cost(X, u[None])[0]) if finite[0] else float("nan")
        if not (finite[0] and np.isfinite(J)):
            bad = np.flatnonzero(~np.all(np.isfinite(X[0]), axis=1))
            where = f"state non-finite from step {bad[0]}" if bad.size else f"cost {J}"
            raise ILQRDivergenceError(
                f"the initial rollout (init={self.init_kind!r}) from x0={self.x0.tolist()} is "
                f"not finite ({where}); choose another init or x0")
        self.u_init, self.x_init = u.copy(), X[0].copy()
        self.u_bar, self.x_bar = u.copy(), X[0].copy()
        self.cost = self.cost_init = J
        self._setup_timesteps = int(self.num_timesteps)
        self.K = np.zeros((T, m, n))
        self.k = np.zeros((T, m))

    def _check_init_array(self, value: Any, name: str) -> np.ndarray:
        T, m = self.horizon, self.action_dim
        u = as_array(name, value)
        if u.ndim == 1 and m == 1 and u.shape[0] == T:
            u = u[:, None]
        if u.shape != (T, m):
            raise ValueError(f"{name} must have shape (T, m) = ({T}, {m}), got {u.shape}")
        return u

    def _policy_controls(self, policy: Any) -> np.ndarray:
        """Controls (T, m) of ``policy`` rolled out through the simulator from x0."""
        sim, T, m = self.sim, self.horizon, self.action_dim
        observe = getattr(sim, "observation", None)
        x = self.x0.copy()
        u = np.empty((T, m))
        state, start = None, np.array([True])
        for t in range(T):  # sequential: the policy sees each new observation
            obs = observe(x) if callable(observe) else x
            try:
                out = policy.predict(obs, state=state, episode_start=start, deterministic=True)
            except TypeError:  # a predict(obs) without SB3's keyword arguments
                out = policy.predict(obs)
            action, state = out if isinstance(out, tuple) else (out, None)
            start = np.array([False])
            u[t] = np.clip(as_array(f"init policy action at t={t}", action).reshape(m),
                           self.action_low, self.action_high)
            x = np.asarray(sim.step_state(x[None], u[t][None]), dtype=float)[0]
            self.num_timesteps += 1
            if not np.all(np.isfinite(x)):
                raise ILQRDivergenceError(f"the initial policy rollout is not finite from step "
                                          f"{t + 1}; choose another init or x0")
        return u

    # -- pieces of an iteration -------------------------------------------------------------------
    def _total_cost(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            J = np.asarray(self.sim.cost.total(X, U), dtype=float).reshape(X.shape[0])
        J[~np.isfinite(J)] = np.inf
        return J

    def _rollout(self, K, k, alphas, u_bar, x0=None, x_ref=None):
        """Forward pass (3.18) for every alpha from ``x0`` (default self.x0) about ``x_ref``.

        Returns X (A, T+1, n), U (A, T, m), finite (A,). Counts A * T transitions.
        """
        x0 = self.x0 if x0 is None else x0
        x_ref = self.x_bar if x_ref is None else x_ref
        T = u_bar.shape[0]
        A = alphas.shape[0]
        self.num_timesteps += A * T
        ns = self._native_step
        if ns is not None:
            has_diff = ns.difference is not None
            return ilqr_core.forward_pass_native(
                ns.step, ns.difference if has_diff else ns.step, has_diff, ns.params,
                np.ascontiguousarray(x0, dtype=float), np.ascontiguousarray(x_ref),
                np.ascontiguousarray(u_bar), np.ascontiguousarray(K), np.ascontiguousarray(k),
                np.ascontiguousarray(alphas, dtype=float), self.action_low, self.action_high)
        return self._rollout_numpy(K, k, alphas, u_bar, x0, x_ref)

    def _rollout_costs(self, K, k, alphas, u_bar, x_ref):
        """:meth:`_rollout` about ``x_ref`` from x0 plus the candidates' costs (A,) (inf where
        the rollout or its cost is not finite).

        With a native step and a cost that has a compiled form (``native_cost()``, see
        :class:`gpslab.costs.NativeCost`) the costs are summed inside the compiled rollout;
        otherwise by one batched :meth:`gpslab.costs.Cost.total` call.
        """
        ns, nc = self._native_step, self._native_cost
        if ns is None or nc is None:
            X, U, finite = self._rollout(K, k, alphas, u_bar, x_ref=x_ref)
            costs = self._total_cost(X, U)
            costs[~finite] = np.inf
            return X, U, finite, costs
        self.num_timesteps += alphas.shape[0] * u_bar.shape[0]
        has_diff = ns.difference is not None
        return ilqr_core.forward_pass_native_cost(
            ns.step, ns.difference if has_diff else ns.step, has_diff, ns.params, nc.running,
            nc.terminal, nc.params, self.x0, np.ascontiguousarray(x_ref),
            np.ascontiguousarray(u_bar), np.ascontiguousarray(K), np.ascontiguousarray(k),
            np.ascontiguousarray(alphas, dtype=float), self.action_low, self.action_high)

    def _rollout_numpy(self, K, k, alphas, u_bar, x0, x_ref):
        """Forward pass batched over alphas: one ``step_state`` call of A rows per time step."""
        sim = self.sim
        A, (T, m), n = alphas.shape[0], u_bar.shape, self.state_dim
        X = np.full((A, T + 1, n), np.nan)
        U = np.full((A, T, m), np.nan)
        X[:, 0] = x0
        bad = np.zeros(A, dtype=bool)
        xt = np.broadcast_to(x0, (A, n)).copy()
        feedback = bool(np.any(K))
        with np.errstate(all="ignore"):
            for t in range(T):  # sequential in t by nature; batched over alphas
                u = u_bar[t] + alphas[:, None] * k[t]
                if feedback:
                    dx = sim.state_difference(xt, np.broadcast_to(x_ref[t], (A, n)))
                    u = u + dx @ K[t].T
                u = np.clip(u, self.action_low, self.action_high)
                # rows that already diverged are fed a harmless point and stay NaN
                xin = np.where(bad[:, None], x_ref[t], xt)
                uin = np.where(bad[:, None], u_bar[t], u)
                xn = np.asarray(sim.step_state(xin, uin), dtype=float).reshape(A, n)
                bad |= ~np.all(np.isfinite(xn), axis=1)
                xn[bad] = np.nan
                U[:, t] = np.where(bad[:, None], np.nan, u)
                X[:, t + 1] = xn
                xt = xn
        return X, U, ~bad

    def _dynamics_mode(self) -> str:
        """'analytic' or 'fd' ('auto': analytic while the env has derivatives that work)."""
        if self._deriv_mode is None:
            mode = self.derivatives
            if mode == "auto":
                mode = "analytic" if hasattr(self.sim, "dynamics_jacobians") else "fd"
            self._deriv_mode = mode
        return self._deriv_mode

    def dynamics_jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A (T, n, n), B (T, n, m) at x (T, n), u (T, m) by the ``derivatives`` option.

        Finite differences: one batched ``fd_jacobians`` call (T * 2 (n + m) transitions,
        counted in ``num_timesteps``), controls on a limit differenced just inside it
        (see :meth:`_inside`).
        """
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        A = None
        if self._dynamics_mode() == "analytic":
            try:
                A, B = self.sim.dynamics_jacobians(x, u)
            except NotImplementedError:  # e.g. an integrator without analytic derivatives
                if self.derivatives == "analytic":
                    raise
                self._deriv_mode = "fd"
        if A is None:
            self.num_timesteps += x.shape[0] * 2 * (self.state_dim + self.action_dim)
            with np.errstate(all="ignore"):
                A, B = fd_jacobians(self.sim.step_state, x, self._inside(u, self.fd_eps),
                                    eps=self.fd_eps, diff=self.sim.state_difference)
        return np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(B, dtype=float)

    def _inside(self, u: np.ndarray, margin: float) -> np.ndarray:
        """Controls moved ``margin`` inside the limits for finite differences.

        The simulator clips controls, so a central difference across a limit sees half the
        control effect (``f(u_max + eps) = f(u_max)``). Limit-hugging controls (the box QP puts
        them exactly on the limit) are therefore differenced just inside it: the one-sided
        derivative the box QP needs (the clip beyond it is the QP's constraint), within
        O(margin) of the true one for smooth dynamics.
        """
        lo, hi = self.action_low + margin, self.action_high - margin
        ok = hi > lo  # limits narrower than the margin: leave as is
        if not np.any(ok & (np.isfinite(lo) | np.isfinite(hi))):
            return u
        return np.where(ok, np.clip(u, np.where(ok, lo, -np.inf), np.where(ok, hi, np.inf)), u)

    def dynamics_hessians(self, x: np.ndarray, u: np.ndarray):
        """f_xx (T, n, n, n), f_uu (T, n, m, m), f_ux (T, n, m, n) (analytic or FD as above)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        out = None
        if self._dynamics_mode() == "analytic" and hasattr(self.sim, "dynamics_hessians"):
            try:
                out = self.sim.dynamics_hessians(x, u)
            except NotImplementedError:
                out = None
        if out is None:
            d = self.state_dim + self.action_dim
            self.num_timesteps += x.shape[0] * 4 * d * d
            eps = max(self.fd_eps, 1e-4)
            with np.errstate(all="ignore"):
                out = fd_hessians(self.sim.step_state, x, self._inside(u, 1.1 * eps), eps=eps,
                                  diff=self.sim.state_difference)
        return tuple(np.ascontiguousarray(a, dtype=float) for a in out)

    def _derivatives(self, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        T, n, m = u.shape[0], self.state_dim, self.action_dim
        fx, fu = self.dynamics_jacobians(x[:-1], u)
        cost = self.sim.cost
        rd = cost.running_derivatives(x[:-1], u, np.arange(T))
        td = cost.terminal_derivatives(x[-1:])
        c = np.ascontiguousarray
        d = dict(fx=fx, fu=fu, lx=c(rd.l_x, dtype=float), lu=c(rd.l_u, dtype=float),
                 lxx=c(rd.l_xx, dtype=float), luu=c(rd.l_uu, dtype=float),
                 lux=c(rd.l_ux, dtype=float), vx=c(td.l_x[0], dtype=float),
                 vxx=c(td.l_xx[0], dtype=float))
        if self.second_order:
            d["fxx"], d["fuu"], d["fux"] = self.dynamics_hessians(x[:-1], u)
        else:
            d["fxx"], d["fuu"], d["fux"] = (np.zeros((0, n, n, n)), np.zeros((0, n, m, m)),
                                            np.zeros((0, n, m, n)))
        return d

    def _backward(self, d: dict[str, np.ndarray], lam: float, u_bar: np.ndarray,
                  k_warm: np.ndarray):
        return ilqr_core.backward_pass(
            d["fx"], d["fu"], d["lx"], d["lu"], d["lxx"], d["luu"], d["lux"], d["vx"], d["vxx"],
            float(lam), u_bar, self.action_low, self.action_high,
            _LIMIT_MODES[self.control_limits], np.ascontiguousarray(k_warm), d["fxx"], d["fuu"],
            d["fux"], self.second_order)

    def _lambda_up(self) -> None:
        if self.lambda_schedule == "quadratic":  # Tassa's schedule
            self._dlam = max(self._dlam * self.lambda_factor, self.lambda_factor)
            self.lam = max(self.lam * self._dlam, self.lambda_min)
        else:
            self.lam = max(self.lam * self.lambda_factor, self.lambda_min)

    def _lambda_down(self) -> None:
        if self.lambda_schedule == "quadratic":
            self._dlam = min(self._dlam / self.lambda_factor, 1.0 / self.lambda_factor)
            self.lam = max(self.lam * self._dlam, self.lambda_min)
        else:
            self.lam = max(self.lam / self.lambda_factor, self.lambda_min)

    # -- training ---------------------------------------------------------------------------------
    def learn(self, total_timesteps: int | None = None, callback: Any = None,
              progress_bar: bool = False, log_interval: int = 1,
              reset_num_timesteps: bool = True) -> ILQR:
        """Iterate until convergence, ``max_iter``, or ``total_timesteps`` transitions.

        Parameters
        ----------
        total_timesteps : int, optional
            Budget of simulator transitions (``num_timesteps`` counts every ``step_state``
            row: rollouts, line-search candidates, finite-difference perturbations); the run
            stops after the iteration that reaches it. None: no budget.
        callback : SB3 callback, list of them, callable ``f(locals, globals) -> bool`` or None
            ``on_step()`` is called once per iteration; returning False stops.
        progress_bar : bool
            Show a (tqdm/rich) progress bar over iterations.
        log_interval : int
            Dump the logger every that many iterations.
        reset_num_timesteps : bool
            Reset ``num_timesteps`` and ``history`` (else continue counting). A second
            ``learn`` always continues from the current trajectory.

        Returns self. Raises :class:`ILQRDivergenceError` when non-finite values leave no way on.
        """
        if self.sim is None:
            raise ValueError("this model has no environment; pass env= to load() to train it")
        if total_timesteps is not None:
            total_timesteps = check_horizon("total_timesteps", total_timesteps)
        log_interval = check_horizon("log_interval", log_interval)
        if reset_num_timesteps:  # the setup's rollout of the initial controls still counts
            self.num_timesteps = self._setup_timesteps
            self.history = []
            self.lam, self._dlam = self.lambda_init, 1.0
        # the cost's compiled form for the line search, made from its current weights
        native_cost = getattr(self.sim.cost, "native_cost", None)
        self._native_cost = (native_cost() if self._native_step is not None
                             and callable(native_cost) else None)
        callback = self._init_callback(callback, progress_bar, total=self.max_iter)
        callback.on_training_start(locals(), globals())
        if not self.history:  # iteration 0: the initial trajectory, for plots
            self.history.append(dict(
                iteration=0, cost=self.cost, alpha=float("nan"), grad_norm=float("nan"),
                expected_improvement=float("nan"), actual_improvement=float("nan"),
                ratio=float("nan"), accepted=True, n_clamped=0, **{"lambda": self.lam},
                time_s=0.0, num_timesteps=int(self.num_timesteps)))

        x_lin = self._lin_x if self._lin_x is not None else self.x_bar
        first_tracking = self._lin_x is not None  # a Trajectory init's first iteration
        derivs = None  # derivatives along x_lin (None: to be computed)
        fresh = None  # (K, k) of a backward pass along the current (x_bar, u_bar)
        k_warm = np.zeros((self.horizon, self.action_dim))
        self.converged, self.stop_reason = False, "max_iter"
        n_accepted, all_nonfinite = 0, False
        prev = None  # (x_bar, u_bar, cost, derivs, fresh, k_warm) before the last accepted step
        start = time.perf_counter()
        iteration = 0
        for iteration in range(1, self.max_iter + 1):
            t_iter = time.perf_counter()
            J = self.cost
            if derivs is None:
                derivs = self._derivatives(x_lin, self.u_bar)
            t_back = time.perf_counter()
            K, k, dV, fail_t, n_clamped = self._backward(derivs, self.lam, self.u_bar, k_warm)
            t_fwd = time.perf_counter()
            entry: dict[str, Any] = dict(iteration=iteration, cost=J, lambda_=self.lam,
                                         alpha=0.0, grad_norm=float("nan"),
                                         expected_improvement=0.0, actual_improvement=0.0,
                                         ratio=float("nan"), accepted=False,
                                         n_clamped=int(n_clamped),
                                         time_derivatives_s=t_back - t_iter,
                                         time_backward_s=t_fwd - t_back)
            if fail_t >= 0:
                bad = [name for name, a in derivs.items() if not np.all(np.isfinite(a))]
                if bad and prev is None:
                    raise ILQRDivergenceError(
                        f"iteration {iteration}: non-finite derivatives ({', '.join(bad)}) "
                        "along the initial trajectory; the simulator or cost returned NaN/inf "
                        "near it")
                if bad:
                    # the last accepted step reached states where the simulator's derivatives
                    # are not finite: undo it and damp more (nothing accepted so far is lost)
                    self.x_bar, self.u_bar, self.cost, derivs, fresh, k_warm = prev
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
                expected = -(self.alphas * dV[0] + self.alphas**2 * dV[1])
                entry.update(grad_norm=grad_norm, expected_improvement=float(expected[0]))
                # converged: (almost) no gradient, or the model itself expects no progress,
                # at an undamped lambda (a large lambda also makes k and dV small)
                if (self.lam <= self.lambda_init and not first_tracking
                        and (grad_norm < self.tol_grad
                             or expected[0] < self.tol * max(abs(J), 1e-300))):
                    self.converged = True
                    self.stop_reason = "tol_grad" if grad_norm < self.tol_grad else "tol"
                    self._finish_entry(entry, t_iter, callback, log_interval, iteration)
                    break
                X, U, a, costs, new_cost = self._line_search(K, k, expected, J, x_lin,
                                                             first_tracking, entry)
                entry["time_line_search_s"] = time.perf_counter() - t_fwd
                all_nonfinite = not np.any(np.isfinite(costs))
            accepted = entry["accepted"]
            if accepted:
                n_accepted += 1
                prev = (self.x_bar, self.u_bar, self.cost, derivs, fresh, k_warm)
                self.x_bar, self.u_bar = np.ascontiguousarray(X[a]), np.ascontiguousarray(U[a])
                self.cost = entry["cost"] = new_cost
                x_lin, derivs, fresh, k_warm = self.x_bar, None, None, k
                # a full step says the model is good (less damping), a short one that it
                # over-reaches (more damping), as crocoddyl's th_stepdec / th_stepinc
                if entry["alpha"] >= self.step_thresholds[1]:
                    self._lambda_down()
                elif entry["alpha"] <= self.step_thresholds[0]:
                    self._lambda_up()
            else:
                if first_tracking:  # fall back to linearising along the rolled-out trajectory
                    x_lin, derivs = self.x_bar, None
                self._lambda_up()
            first_tracking = False
            self._lin_x = None
            keep_going = self._finish_entry(entry, t_iter, callback, log_interval, iteration)
            if accepted and entry["actual_improvement"] < self.tol * max(abs(J), 1e-300):
                self.converged, self.stop_reason = True, "tol"
                break
            if not accepted and self.lam > self.lambda_max:
                if n_accepted == 0 and all_nonfinite:
                    raise ILQRDivergenceError(
                        f"iteration {iteration}: no finite candidate at any step size up to "
                        f"lambda={self.lam:.3g} ({entry.get('cause')}); the simulator "
                        "diverges near the initial trajectory")
                self.converged, self.stop_reason = True, "lambda_max"
                break
            if not keep_going:
                self.stop_reason = "callback"
                break
            if total_timesteps is not None and self.num_timesteps >= total_timesteps:
                self.stop_reason = "total_timesteps"
                break
        self.n_iter = iteration
        self._final_gains(derivs if fresh is not None else None, fresh, k_warm)
        self.train_time_s = time.perf_counter() - start
        if self._logging:
            self.logger.record("train/converged", int(self.converged))
            self.logger.dump(step=self.num_timesteps)
        callback.on_training_end()
        return self

    def _line_search(self, K, k, expected, J, x_lin, first_tracking, entry):
        """Batched forward passes over the alphas; fills ``entry``.

        Returns the candidates' X, U, the accepted one's index among them, the costs of all
        alphas (inf where not evaluated or not finite) and the accepted cost.

        Accepts the largest alpha whose actual improvement is positive and at least
        ``armijo`` times the expected one (any improvement in a Trajectory init's first
        iteration, whose model is about the given, possibly infeasible, trajectory).

        Through ``step_state`` every alpha is one batch (one call of A rows per time step).
        With a native step, where a rollout costs microseconds, the first
        ``_native_first_batch`` alphas are one batch and the rest a second one, evaluated only
        when none of the first is accepted; the accepted alpha is the same either way.
        """
        A = self.alphas.shape[0]
        c = min(self._native_first_batch, A) if self._native_step is not None else A
        chunks = [slice(0, c)] + ([slice(c, A)] if c < A else [])
        all_costs = np.full(A, np.inf)
        first = None
        for sl in chunks:
            X, U, finite, costs = self._rollout_costs(K, k, self.alphas[sl], self.u_bar, x_lin)
            all_costs[sl] = costs
            exp = expected[sl]
            actual = J - costs
            with np.errstate(all="ignore"):
                ratios = actual / np.where(exp > 0, exp, np.nan)
            ok = np.isfinite(costs) & (actual > 0)
            if not first_tracking:
                ok &= (ratios > self.armijo) | ~(exp > 0)
            if first is None:
                first = (float(exp[0]), float(actual[0]), float(ratios[0]))
            if ok.any():
                a = int(np.flatnonzero(ok)[0])
                entry.update(alpha=float(self.alphas[sl][a]), accepted=True,
                             expected_improvement=float(exp[a]),
                             actual_improvement=float(actual[a]), ratio=float(ratios[a]))
                return X, U, a, all_costs, float(costs[a])
        entry.update(alpha=0.0, accepted=False, expected_improvement=first[0],
                     actual_improvement=first[1], ratio=first[2])
        entry["cause"] = ("every candidate non-finite (NaN/inf states or cost)"
                          if not np.any(np.isfinite(all_costs)) else "insufficient decrease")
        return None, None, 0, all_costs, J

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
            lg.record("time/iterations", iteration)
            lg.record("time/iteration_ms", 1e3 * entry["time_s"])
            lg.record("time/total_timesteps", int(self.num_timesteps))
            if iteration % log_interval == 0:
                lg.dump(step=self.num_timesteps)
        callback.update_locals({"iteration": iteration, "entry": entry})
        return bool(callback.on_step())

    def _final_gains(self, derivs, fresh, k_warm) -> None:
        """Feedback gains along the final (x_bar, u_bar) for :meth:`predict`.

        From a backward pass along the final trajectory at ``min(lambda, lambda_init)`` (a
        lambda inflated by the last rejected steps would damp the feedback): reused from the
        last iteration when it had one, computed otherwise. If that pass is not finite the
        previous finite gains are kept.
        """
        lam = min(self.lam, self.lambda_init)
        if fresh is not None and self.lam <= self.lambda_init:
            self.K, self.k = fresh
            return
        d = derivs if derivs is not None else self._derivatives(self.x_bar, self.u_bar)
        K, k, _, fail_t, _ = self._backward(d, lam, self.u_bar, k_warm)
        # the backward pass stops at non-finite Q; finite Q can still give inf gains
        if fail_t < 0 and np.isfinite(K.sum() + k.sum()):
            self.K, self.k = K, k
            return
        if fresh is not None:
            self.K, self.k = fresh

    # -- policy -----------------------------------------------------------------------------------
    def predict(self, observation: np.ndarray, state: np.ndarray | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
        """Time-varying feedback policy ``u_t = clip(u_bar_t + K_t (x - x_bar_t))``.

        Parameters
        ----------
        observation : (obs_dim,) or (B, obs_dim)
            Converted to states by the env's ``state_from_observation`` when it has one (else
            taken as the state, shape (n,) or (B, n)).
        state : (B,) int array, optional
            Time index of each env (None: 0). Returned incremented by one.
        episode_start : (B,) bool, optional
            Resets the time index of the marked envs to 0 (SB3's convention).
        deterministic : bool
            Ignored (the policy is deterministic); kept for SB3 compatibility.

        Returns ``(action, state)``: action (m,) or (B, m), inside the control limits (in the
        action space's dtype when the env has a Box action space), and the next time indices.
        Past the horizon (t >= T) the last control and gain are held, regulating about the
        final state: ``u = clip(u_bar_{T-1} + K_{T-1} (x - x_bar_T))``.
        """
        if getattr(self, "u_bar", None) is None:
            raise ValueError("the model has no trajectory yet")
        obs = np.asarray(observation, dtype=float)
        single = obs.ndim == 1
        obs2 = np.atleast_2d(obs)
        if obs2.ndim != 2:
            raise ValueError(f"observation must have shape (obs_dim,) or (B, obs_dim), "
                             f"got {obs.shape}")
        if not np.all(np.isfinite(obs2)):
            raise ValueError("observation contains non-finite entries (NaN or inf)")
        B = obs2.shape[0]
        sim = self.sim
        sfo = getattr(sim, "state_from_observation", None) if sim is not None else None
        x = np.asarray(sfo(obs2), dtype=float) if callable(sfo) else obs2
        if x.shape != (B, self.state_dim):
            raise ValueError(f"observation gives states of shape {x.shape}, expected "
                             f"({B}, {self.state_dim})")
        if state is None:
            t = np.zeros(B, dtype=np.int64)
        else:
            raw = np.asarray(state).reshape(-1)
            if raw.dtype.kind not in "iu" and not (raw.dtype.kind == "f"
                                                   and np.all(np.mod(raw, 1) == 0)):
                raise ValueError(f"state must hold integer time indices, got {state!r}")
            t = raw.astype(np.int64)
            if t.shape[0] != B:
                raise ValueError(f"state must hold one time index per observation ({B}), got "
                                 f"shape {np.shape(state)}")
            if np.any(t < 0):
                raise ValueError("state (time indices) must be >= 0")
        if episode_start is not None:
            es = np.asarray(episode_start, dtype=bool).reshape(-1)
            if es.shape[0] == 1 and B > 1:
                es = np.repeat(es, B)
            if es.shape[0] != B:
                raise ValueError(f"episode_start must hold one flag per observation ({B}), got "
                                 f"shape {np.shape(episode_start)}")
            t[es] = 0
        T = self.horizon
        tc = np.minimum(t, T - 1)
        ref = self.x_bar[tc].copy()
        past = t >= T
        ref[past] = self.x_bar[T]
        dx = sim.state_difference(x, ref) if sim is not None else x - ref
        u = self.u_bar[tc] + np.einsum("bmn,bn->bm", self.K[tc], dx)
        u = np.clip(u, self.action_low, self.action_high)
        u = self._to_action_dtype(u)
        return (u[0] if single else u), t + 1

    def _to_action_dtype(self, u: np.ndarray) -> np.ndarray:
        space = getattr(self.env, "action_space", None) if self.env is not None else None
        dtype = getattr(space, "dtype", None)
        if dtype is None or dtype == u.dtype or not np.issubdtype(dtype, np.floating):
            return u
        out = u.astype(dtype)
        # rounding to a coarser float must not step over a limit
        hi = out > self.action_high
        lo = out < self.action_low
        if hi.any():
            out[hi] = np.nextafter(out[hi], dtype.type(-np.inf))
        if lo.any():
            out[lo] = np.nextafter(out[lo], dtype.type(np.inf))
        return out

    def rollout(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Closed-loop rollout of :meth:`predict`'s policy (on states) from ``x0`` (default x0).

        Returns x (T+1, n), u (T, m). Does not count towards ``num_timesteps``.
        """
        x0 = self.x0 if x0 is None else as_array("x0", x0, shape=(self.state_dim,))
        n_before = self.num_timesteps
        X, U, _ = self._rollout(self.K, np.zeros_like(self.k), np.zeros(1), self.u_bar, x0=x0)
        self.num_timesteps = n_before
        return X[0], U[0]

    # -- persistence ------------------------------------------------------------------------------
    def _hyperparameter_values(self) -> dict[str, Any]:
        out = super()._hyperparameter_values()
        out["alphas"] = self.alphas.tolist()
        out["init_value"] = np.asarray(self.init_value, dtype=float).tolist()
        return out

    def _get_arrays(self) -> dict[str, np.ndarray]:
        return {"x_bar": self.x_bar, "u_bar": self.u_bar, "K": self.K, "k": self.k,
                "x_init": self.x_init, "u_init": self.u_init, "x0": self.x0,
                "action_low": self.action_low, "action_high": self.action_high}

    def _extra_metadata(self) -> dict[str, Any]:
        return {"cost": self.cost, "cost_init": self.cost_init, "converged": self.converged,
                "stop_reason": self.stop_reason, "n_iter": self.n_iter, "init": self.init_kind,
                "state_dim": self.state_dim, "action_dim": self.action_dim,
                "history": self.history}

    def _set_arrays(self, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        res = metadata.get("results") or {}
        need = ("x_bar", "u_bar", "K", "k", "x_init", "u_init", "x0", "action_low", "action_high")
        missing = [k for k in need if k not in arrays]
        if missing:
            raise PolicyFileError(f"ILQR file lacks arrays {missing}")
        a = {k: np.ascontiguousarray(arrays[k], dtype=float) for k in need}
        T, m = a["u_bar"].shape if a["u_bar"].ndim == 2 else (-1, -1)
        n = a["x_bar"].shape[1] if a["x_bar"].ndim == 2 else -1
        ok = (T > 0 and a["x_bar"].shape == (T + 1, n) and a["K"].shape == (T, m, n)
              and a["k"].shape == (T, m) and a["x0"].shape == (n,)
              and a["action_low"].shape == (m,) and a["action_high"].shape == (m,)
              and all(np.all(np.isfinite(v)) for v in a.values()))
        if not ok:
            raise PolicyFileError("ILQR file holds arrays of inconsistent shapes or non-finite "
                              "values")
        if self.sim is not None and (self.state_dim, self.action_dim) != (n, m):
            raise ValueError(f"env has state/action dims ({self.state_dim}, {self.action_dim}) "
                             f"but the saved model has ({n}, {m})")
        for k, v in a.items():
            setattr(self, k, v)
        self.state_dim, self.action_dim, self.horizon = n, m, T
        if self.sim is None:
            self.action_low, self.action_high = a["action_low"], a["action_high"]
        self.cost = float(res.get("cost") if res.get("cost") is not None else np.nan)
        self.cost_init = float(res.get("cost_init") if res.get("cost_init") is not None else np.nan)
        self.converged = bool(res.get("converged", False))
        self.stop_reason = res.get("stop_reason")
        self.n_iter = int(res.get("n_iter", 0))
        self.init_kind = res.get("init", "zeros")
        self.history = list(res.get("history") or [])


# ------------------------------------------------------------------------------ iLQR vs DDP ----
def compare_ddp(env_id: str = "gpslab/Pendulum-track-state-v0", env_kwargs: dict | None = None,
                init: Any = "zeros", repeats: int = 3, **ilqr_kwargs) -> dict[str, dict]:
    """Run iLQR and DDP (``second_order=True``) on the same problem; return their figures.

    Default problem: experiment 2 (``cost="final_only"``, N = 137, |u| <= 5, zero init).
    For each method: final cost, iterations, best-of-``repeats`` wall time (s, after a warm-up
    run that compiles the kernels), ms per iteration and its mean parts (derivatives, backward
    pass, line search), env transitions, and the iterations and time it took to get within
    1e-6 (relative) of the better of the two final costs.
    """
    import gymnasium

    import gpslab  # noqa: F401

    env_kwargs = dict(cost="final_only", horizon=137, max_torque=5.0) if env_kwargs is None \
        else dict(env_kwargs)
    out: dict[str, dict] = {}
    runs = {}
    for name, second in (("ilqr", False), ("ddp", True)):
        env = gymnasium.make(env_id, **env_kwargs)
        ILQR(env, init=init, second_order=second, seed=0, **ilqr_kwargs).learn()  # warm-up
        best = None
        for _ in range(max(1, repeats)):
            model = ILQR(env, init=init, second_order=second, seed=0, **ilqr_kwargs)
            t0 = time.perf_counter()
            model.learn()
            wall = time.perf_counter() - t0
            if best is None or wall < best[0]:
                best = (wall, model)
        runs[name] = best
    target = min(m.cost for _, m in runs.values())
    for name, (wall, model) in runs.items():
        costs = np.array([h["cost"] for h in model.history])
        times = np.cumsum([h["time_s"] for h in model.history])
        hit = np.flatnonzero(costs <= target * (1 + 1e-6) + 1e-12)
        its = model.history[1:]
        parts = {f"ms_{p}": 1e3 * float(np.mean([h.get(f"time_{p}_s", 0.0) for h in its]))
                 for p in ("derivatives", "backward", "line_search")}
        out[name] = dict(cost=model.cost, iterations=model.n_iter, wall_s=wall,
                         ms_per_iteration=1e3 * wall / max(model.n_iter, 1), **parts,
                         num_timesteps=model.num_timesteps, stop_reason=model.stop_reason,
                         iterations_to_target=int(hit[0]) + 1 if hit.size else None,
                         time_to_target_s=float(times[hit[0]]) if hit.size else None,
                         final_state=model.x_bar[-1].tolist())
    return out


def _main(argv=None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m gpslab.algos.ilqr",
                                description="iLQR / DDP on the gpslab pendulum")
    p.add_argument("--compare-ddp", action="store_true",
                   help="compare iLQR and DDP on experiment 2 (final_only, N=137, |u|<=5)")
    p.add_argument("--experiment", type=int, choices=(1, 2), default=2,
                   help="1: cost=intermediate, N=240, |u|<=10, init constant 2; "
                        "2: cost=final_only, N=137, |u|<=5, zero init (default)")
    p.add_argument("--repeats", type=int, default=3, help="timed runs per method (best kept)")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be >= 1")
    if args.compare_ddp:
        if args.experiment == 1:
            res = compare_ddp(env_kwargs=dict(cost="intermediate", horizon=240, max_torque=10.0),
                              init="constant", init_value=2.0, repeats=args.repeats)
        else:
            res = compare_ddp(repeats=args.repeats)
        print(json.dumps(res, indent=2))
        return 0
    p.print_help()
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
