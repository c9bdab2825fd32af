"""The one sampler: batched closed-loop rollouts of (conditions x samples) under a controller or
any policy, with exploration noise and a seed.

Every rollout in gpslab goes through :func:`sample` (iLQR's line search and its initial
rollout, open-loop replays of plans, MDGPS's sampling, the CLI's closed-loop checks): one
batched ``step_state`` call per time step for all rows, or, when the simulator has a compiled
one-step transition (:class:`gpslab.simulator.NativeStep`) and the policy is linear, one
compiled call for the whole batch (:mod:`gpslab._rollout_kernels`), which gives the same
states to rounding. Transitions are counted by the simulator wrapper
(:class:`gpslab.simulator.CountedSimulator`), compiled ones reported to it.

Randomness: exploration noise is standard-normal ``eps`` drawn from
``numpy.random.default_rng(seed)`` in the order (condition, sample, time, control) and mapped
through each controller's Cholesky factor; the same seed gives the same samples on either path.
"""

from __future__ import annotations

import contextlib
import dataclasses
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gpslab import _fastpath
from gpslab.lq import LinearGaussianController

__all__ = ["DIVERGED", "NativeRollouts", "Samples", "SimulationError", "open_loop", "sample",
           "simulation_context", "usable_rows"]

#: a state coordinate beyond this magnitude (or not finite) means the integration has failed
#: (MuJoCo's ``mjMAXVAL``, its own limit on positions, velocities and accelerations): the row
#: is truncated there, on the batched and the compiled path alike
DIVERGED = 1e10


class SimulationError(RuntimeError):
    """The simulator raised inside :func:`sample`; ``time_step`` is the step it was asked for
    (-1: not one step, e.g. a batch of finite differences); the original exception is chained
    as ``__cause__``."""

    def __init__(self, message: str, time_step: int):
        super().__init__(message)
        self.time_step = int(time_step)


@contextlib.contextmanager
def simulation_context(context: str | Callable[[], str], *, wrap_any: bool = False):
    """Inside the block, a :class:`SimulationError` is re-raised with ``context`` (e.g. "iteration
    3, line search"; a callable is called only then) in front; with ``wrap_any``, any other
    exception too (a simulator called directly, as finite differences call it), as a
    SimulationError with ``time_step`` -1."""
    try:
        yield
    except SimulationError as exc:
        where = context() if callable(context) else context
        raise SimulationError(f"{where}: {exc}", exc.time_step) from exc
    except Exception as exc:
        if not wrap_any:
            raise
        where = context() if callable(context) else context
        raise SimulationError(f"{where}: the simulator raised ({type(exc).__name__}: {exc})",
                              -1) from exc

#: a policy callable: (x (R, n), t int) -> u (R, m), for the R rows at time step t
PolicyFn = Callable[[np.ndarray, int], np.ndarray]


@dataclasses.dataclass(eq=False)
class Samples:
    """Rollouts of C conditions x S samples over T steps.

    x (C, S, T+1, n), u (C, S, T, m) : states and the (clipped) controls applied; a row that
        diverged (a state not finite or beyond :data:`DIVERGED` in magnitude: a blown-up
        integration) is truncated there: NaN from that state on.
    cost (C, S) : total costs (inf where the rollout or its cost is not finite), or None.
    step_cost (C, S, T+1) : running costs l(x_t, u_t, t) and the terminal cost, or None.
    finite (C, S) : rows that did not diverge (the flag of a truncated row is False).
    eps (C, S, T, m) : the standard-normal noise used, or None (deterministic).
    transitions : int, simulator transitions this call evaluated.
    """

    x: np.ndarray
    u: np.ndarray
    cost: np.ndarray | None
    step_cost: np.ndarray | None
    finite: np.ndarray
    eps: np.ndarray | None
    transitions: int

    @property
    def shape(self) -> tuple[int, int, int]:
        """(C, S, T)."""
        return self.u.shape[:3]

    @property
    def diverged_at(self) -> np.ndarray:
        """(C, S) int: the time step t of each truncated row's first diverged state ``x_t``
        (1..T), -1 for rows that did not diverge."""
        ok = np.all(np.isfinite(self.x), axis=-1)  # (C, S, T+1); NaN from the divergence on
        return np.where(self.finite, -1, np.argmin(ok, axis=-1))


def _stack(controllers: Sequence[LinearGaussianController]):
    c0 = controllers[0]
    if len(controllers) == 1:
        return c0.K[None], c0.k[None], c0.x_ref[None], c0.u_ref[None]
    shapes = {(c.horizon, c.action_dim, c.state_dim) for c in controllers}
    if len(shapes) != 1:
        raise ValueError(f"controllers must share (T, m, n), got {sorted(shapes)}")
    return (np.stack([c.K for c in controllers]), np.stack([c.k for c in controllers]),
            np.stack([c.x_ref for c in controllers]), np.stack([c.u_ref for c in controllers]))


def sample(sim: Any, policy: LinearGaussianController | Sequence[LinearGaussianController]
           | PolicyFn, x0: np.ndarray, *, n_samples: int = 1, horizon: int | None = None,
           alphas: np.ndarray | None = None, noise: bool | np.ndarray = False,
           seed: int | np.random.Generator | None = None, cost: bool = True,
           step_costs: bool = False, native: bool | NativeRollouts = True) -> Samples:
    """Roll out ``policy`` from the conditions ``x0`` through ``sim``, all rows batched.

    Parameters
    ----------
    sim : a simulator (:class:`gpslab.simulator.Simulator`), ideally counted
    policy : a :class:`gpslab.lq.LinearGaussianController` (all conditions), a sequence of C of
        them (one per condition), or a callable ``policy(x (R, n), t) -> u (R, m)`` on the
        R = C * S rows (e.g. a neural network; it adds its own noise).
    x0 : (n,) or (C, n) initial states, one per condition.
    n_samples : S, rollouts per condition.
    horizon : T; default the controllers' horizon (required for a callable policy).
    alphas : (A,), optional
        Line-search step sizes on the feed-forward term: with one controller and one x0, the
        A conditions are that controller with ``k`` scaled by each alpha.
    noise : bool or array (C, S, T, m)
        Exploration: standard-normal noise drawn from ``seed`` (True) or given, passed through
        each controller's ``chol``. False: the controllers' means.
    cost : compute total costs with ``sim.cost``; ``step_costs``: also per step.
    native : allow the compiled fast path (True), forbid it (False), or a
        :class:`NativeRollouts` the caller prepared once (a loop calling ``sample`` many times
        saves re-building it per call).

    Controls are clipped to ``sim.action_low/high`` before they are applied (as the env would),
    and ``u`` holds the clipped values. Returns :class:`Samples`.
    """
    # one controller's means, step sizes, one start, prepared rollouts: the checks are skipped
    if _fastpath.is_line_search(NativeRollouts, LinearGaussianController, native, policy, x0,
                                alphas, noise, n_samples, cost, step_costs):
        return native.line_search(policy, np.asarray(x0, dtype=float), alphas)
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    n = int(sim.state_dim)
    if x0.ndim != 2 or x0.shape[1] != n:
        raise ValueError(f"x0 must have shape (n,) or (C, n) with n = {n}, got {np.shape(x0)}")
    S = int(n_samples)
    if S < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples!r}")
    low = np.ascontiguousarray(sim.action_low, dtype=float).reshape(-1)
    high = np.ascontiguousarray(sim.action_high, dtype=float).reshape(-1)
    m = low.shape[0]
    linear = not callable(policy) or isinstance(policy, LinearGaussianController)
    if linear:
        ctrls = [policy] if isinstance(policy, LinearGaussianController) else list(policy)
        if not ctrls or not all(isinstance(c, LinearGaussianController) for c in ctrls):
            raise TypeError("policy must be a LinearGaussianController, a sequence of them, or "
                            "a callable (x, t) -> u")
        K, k, x_ref, u_ref = _stack(ctrls)
        T = ctrls[0].horizon
        if horizon is not None and int(horizon) != T:
            raise ValueError(f"horizon {horizon} differs from the controllers' {T}")
        if (ctrls[0].state_dim, ctrls[0].action_dim) != (n, m):
            raise ValueError(f"controllers act on (n, m) = ({ctrls[0].state_dim}, "
                             f"{ctrls[0].action_dim}), the simulator has ({n}, {m})")
        if alphas is not None:
            if len(ctrls) != 1:
                raise ValueError("alphas need a single controller")
            alpha_c = np.ascontiguousarray(alphas, dtype=float).reshape(-1)
            C, ci_c = alpha_c.shape[0], np.zeros(alpha_c.shape[0], dtype=np.int64)
        else:
            C = max(len(ctrls), x0.shape[0])
            if len(ctrls) not in (1, C):
                raise ValueError(f"{len(ctrls)} controllers for {x0.shape[0]} conditions")
            alpha_c = np.ones(C)
            ci_c = np.arange(C, dtype=np.int64) if len(ctrls) > 1 else np.zeros(C, np.int64)
    else:
        if horizon is None:
            raise ValueError("horizon must be given with a callable policy")
        T = int(horizon)
        C = x0.shape[0]
    if x0.shape[0] not in (1, C):
        raise ValueError(f"{x0.shape[0]} initial states for {C} conditions")
    if T < 1:
        raise ValueError(f"horizon must be >= 1, got {T}")
    R = C * S
    X0 = np.ascontiguousarray(np.repeat(np.broadcast_to(x0, (C, n)), S, axis=0))

    # exploration noise: standard normal, mapped through each row's controller's Cholesky
    eps = None
    if isinstance(noise, np.ndarray) or noise is not False:
        if isinstance(noise, np.ndarray):
            eps = np.asarray(noise, dtype=float)
            if eps.shape != (C, S, T, m):
                raise ValueError(f"noise must have shape (C, S, T, m) = {(C, S, T, m)}, got "
                                 f"{eps.shape}")
        elif noise is True:
            rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
            eps = rng.standard_normal((C, S, T, m))
        else:
            raise ValueError(f"noise must be a bool or an array, got {noise!r}")
    du = None
    if eps is not None and linear:
        chols = [c.chol for c in ctrls]
        if any(ch is not None for ch in chols):
            du = np.zeros((R, T, m))
            e = eps.reshape(R, T, m)
            rows_c = np.repeat(ci_c, S)
            for j, ch in enumerate(chols):
                if ch is not None:
                    sel = rows_c == j
                    du[sel] = np.einsum("tij,rtj->rti", ch, e[sel])

    rollouts = None  # the compiled path, when the simulator has one and the policy is linear
    if linear and isinstance(native, NativeRollouts):
        rollouts = native
    elif linear and native is True and callable(getattr(sim, "native_step", None)) \
            and sim.native_step() is not None:
        rollouts = NativeRollouts(sim)
    ci = np.repeat(ci_c, S) if linear else None
    alpha = np.repeat(alpha_c, S) if linear else None
    if rollouts is not None:
        noise_arr = du if du is not None else np.zeros((0, T, m))
        X, U, fin, J, transitions = rollouts.run(X0, ci, x_ref, u_ref, k, alpha, K, noise_arr,
                                                 cost=cost and not step_costs)
    else:
        lin = None
        if linear:  # each row's open-loop part: u_ref_t + alpha k_t (+ noise)
            u_off = u_ref[ci] + alpha[:, None, None] * k[ci]
            if du is not None:
                u_off += du
            lin = (K, x_ref, ci, u_off)
        X, U, fin = _rollout_numpy(sim, None if linear else policy, lin, X0, T, low, high)
        transitions = R * T
        J = None
    X = X.reshape(C, S, T + 1, n)
    U = U.reshape(C, S, T, m)
    fin = fin.reshape(C, S)
    step_cost = None
    if step_costs:
        step_cost = _step_costs(sim.cost, X, U)
        J = step_cost.sum(axis=-1)
    elif cost and J is None:
        with np.errstate(all="ignore"):
            J = np.asarray(sim.cost.total(X, U), dtype=float).reshape(C, S)
    if J is not None:
        J = np.asarray(J, dtype=float).reshape(C, S)
        J[~np.isfinite(J) | ~fin] = np.inf
    return Samples(X, U, J if cost or step_costs else None, step_cost, fin, eps, transitions)


def usable_rows(run: Samples, *, min_per_condition: int, context: str = "") -> np.ndarray:
    """(C, S) bool: the rows of ``run`` that did not diverge and have a finite cost.

    The others are named (condition, sample, time step of the divergence) in a
    ``RuntimeWarning``. Raises :class:`SimulationError` naming ``context`` (e.g. the
    iteration), the conditions with fewer than ``min_per_condition`` usable rows, and the time
    step where their first row diverged (-1: the states stayed bounded, the cost did not).
    """
    keep = run.finite.copy()
    if run.cost is not None:
        keep &= np.isfinite(run.cost)
    short = np.flatnonzero(keep.sum(axis=1) < min_per_condition)
    if short.size:
        at = run.diverged_at
        parts, first = [], -1
        for c in short:
            lost = np.flatnonzero(~keep[c])
            steps = at[c, lost][at[c, lost] >= 0]
            step = int(steps.min()) if steps.size else -1
            first = step if first < 0 else first
            parts.append(f"condition {int(c)}: samples {lost.tolist()} unusable, "
                         + (f"the first diverged at time step {step}" if step >= 0
                            else "their costs not finite"))
        raise SimulationError(f"{context}{': ' if context else ''}fewer than {min_per_condition} "
                              f"usable samples ({'; '.join(parts)})", first)
    if not keep.all():
        at = run.diverged_at
        lost = ", ".join(f"condition {c} sample {j} (time step {at[c, j]})"
                         for c, j in zip(*np.nonzero(~keep)))
        warnings.warn(f"{context}{': ' if context else ''}{int((~keep).sum())} sample(s) "
                      f"diverged and are left out of the fits: {lost}", RuntimeWarning,
                      stacklevel=3)
    return keep


class NativeRollouts:
    """A simulator's compiled rollout, prepared once for many :func:`sample` calls.

    Holds the simulator's :class:`gpslab.simulator.NativeStep`, its cost's compiled form
    (``native_cost()``, made from the cost's weights at construction; None when it has none)
    and the control limits. A loop that samples many times (iLQR's line search) passes it as
    ``sample(..., native=rollouts)`` and skips re-building them per call.
    """

    def __init__(self, sim: Any):
        ns = sim.native_step() if callable(getattr(sim, "native_step", None)) else None
        if ns is None:
            raise ValueError(f"{type(sim).__name__} has no native_step()")
        nc = getattr(sim.cost, "native_cost", None)
        self.sim = sim
        self.step = ns
        self.cost = nc() if callable(nc) else None
        self.low = np.ascontiguousarray(sim.action_low, dtype=float).reshape(-1)
        self.high = np.ascontiguousarray(sim.action_high, dtype=float).reshape(-1)
        self._has_diff = ns.difference is not None
        self._diff = ns.difference if self._has_diff else ns.step
        from gpslab import _rollout_kernels

        self._kernels = _rollout_kernels  # numba is imported only by simulators that compile
        rec = getattr(sim, "record", None)
        self._record = rec if callable(rec) else None

    def run(self, x0: np.ndarray, ci: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray,
            k: np.ndarray, alpha: np.ndarray, K: np.ndarray, noise: np.ndarray, *,
            cost: bool = True):
        """The compiled rollouts (arguments as :func:`gpslab._rollout_kernels.rollout_native`);
        returns X, U, finite, costs (None without ``cost``; inf where not finite) and the
        transitions evaluated, which are recorded with the simulator's counter."""
        rk = self._kernels
        ns, nc = self.step, self.cost
        args = (x0, ci, x_ref, u_ref, k, alpha, K, noise, self.low, self.high)
        J = None
        if cost and nc is not None:
            X, U, fin, J = rk.rollout_native_cost(ns.step, self._diff, self._has_diff,
                                                  ns.params, nc.running, nc.terminal,
                                                  nc.params, *args)
        else:
            X, U, fin = rk.rollout_native(ns.step, self._diff, self._has_diff, ns.params, *args)
            if cost:  # a cost without a compiled form
                with np.errstate(all="ignore"):
                    J = np.asarray(self.sim.cost.total(X, U), dtype=float)
                J[~np.isfinite(J) | ~fin] = np.inf
        transitions = ci.shape[0] * u_ref.shape[1] if fin.all() else rk.transitions_of(X, fin)
        if self._record is not None:
            self._record(transitions)
        return X, U, fin, J, transitions

    def line_search(self, ctrl: LinearGaussianController, x0: np.ndarray,
                    alphas: np.ndarray) -> Samples:
        """:func:`sample`'s compiled path for an iLQR line search (one controller, A step
        sizes, one start, no noise), without the general path's bookkeeping: on a small
        system that bookkeeping would cost a quarter of the rollouts (:mod:`gpslab._fastpath`)."""
        X, U, fin, J, transitions = self.run(*_fastpath.line_search_args(
            x0, ctrl.K, ctrl.k, ctrl.x_ref, ctrl.u_ref, alphas))
        return Samples(X[:, None], U[:, None], J[:, None], None, fin[:, None], None, transitions)


def _rollout_numpy(sim, fn, lin, X0, T, low, high):
    """Batched rollout: one ``step_state`` call of R rows per time step."""
    R, n = X0.shape
    m = low.shape[0]
    X = np.full((R, T + 1, n), np.nan)
    U = np.full((R, T, m), np.nan)
    X[:, 0] = X0
    bad = np.zeros(R, dtype=bool)
    xt = X0.copy()
    diff = getattr(sim, "state_difference", None)
    if lin is not None:
        K, x_ref, ci, u_off = lin
        feedback = bool(np.any(K))
    with np.errstate(all="ignore"):
        for t in range(T):  # sequential in t by nature; batched over rows
            if lin is not None:
                u = u_off[:, t]
                if feedback:
                    dx = diff(xt, x_ref[ci, t]) if diff is not None else xt - x_ref[ci, t]
                    u = u + np.einsum("rmn,rn->rm", K[ci, t], dx)
            else:
                u = np.asarray(fn(np.where(bad[:, None], X0, xt), t), dtype=float).reshape(R, m)
            u = np.clip(u, low, high)
            # rows that already diverged are fed a harmless point and stay NaN
            xin = np.where(bad[:, None], X0, xt)
            uin = np.where(bad[:, None], np.clip(0.0, low, high), u)
            try:
                xn = np.asarray(sim.step_state(xin, uin), dtype=float).reshape(R, n)
            except Exception as exc:  # name the time step; the cause stays chained
                raise SimulationError(f"the simulator raised at time step {t} of {T} "
                                      f"({type(exc).__name__}: {exc})", t) from exc
            bad |= ~np.all(np.abs(xn) <= DIVERGED, axis=1)  # not finite, or blown up
            xn[bad] = np.nan
            U[:, t] = np.where(bad[:, None], np.nan, u)
            X[:, t + 1] = xn
            xt = xn
    return X, U, ~bad


def _step_costs(cost, X, U) -> np.ndarray:
    """Running costs and terminal cost (C, S, T+1) of rollouts X (C, S, T+1, n), U (C, S, T, m)."""
    C, S, T, m = U.shape
    n = X.shape[-1]
    t = np.broadcast_to(np.arange(T), (C, S, T)).reshape(-1)
    with np.errstate(all="ignore"):
        run = np.asarray(cost.running(X[:, :, :T].reshape(-1, n), U.reshape(-1, m), t),
                         dtype=float).reshape(C, S, T)
        fin = np.asarray(cost.terminal(X[:, :, T].reshape(-1, n)), dtype=float).reshape(C, S, 1)
    return np.concatenate([run, fin], axis=-1)


def open_loop(sim: Any, x0: np.ndarray, u: np.ndarray, *, cost: bool = False,
              native: bool | NativeRollouts = True) -> Samples:
    """Open-loop replay of controls from ``x0``.

    One sequence: ``u`` (T, m) from ``x0`` (n,), a zero-gain controller through
    :func:`sample` (``native`` as there); Samples of shape (1, 1, T).

    A batch: ``u`` (R, T, m) from ``x0`` (n,) or (R, n) (a sampling planner's candidates),
    Samples of shape (R, 1, T): R conditions of one sample each. Controls are clipped to the
    limits. The whole batch goes through the simulator's compiled rollout where it has a
    ``native_step`` (:class:`NativeRollouts`), else its optional one-call
    ``rollout(x0 (R, n), u (R, T, m))`` (MuJoCo adapters: one ``mujoco.rollout`` call), else
    one batched ``step_state`` per time step; a counted simulator counts R * T transitions
    either way. Rows that diverge are truncated as in
    :func:`sample`.
    """
    u = np.asarray(u, dtype=float)
    if u.ndim == 3:
        return _open_loop_batch(sim, x0, u, cost)
    u = np.atleast_2d(u)
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    T, m = u.shape
    n = x0.shape[0]
    if T == 0:  # nothing to apply (e.g. a plan that starts in the goal)
        J = np.asarray(sim.cost.terminal(x0[None]), dtype=float).reshape(1, 1) if cost else None
        return Samples(x0.reshape(1, 1, 1, n).copy(), np.zeros((1, 1, 0, m)), J, None,
                       np.ones((1, 1), dtype=bool), None, 0)
    ctrl = LinearGaussianController._trusted(np.zeros((T, m, n)), np.zeros((T, m)),
                                             np.zeros((T + 1, n)), np.ascontiguousarray(u))
    if native is True and cost and callable(getattr(sim, "native_step", None)) \
            and sim.native_step() is not None:
        native = NativeRollouts(sim)
    return sample(sim, ctrl, x0, alphas=np.ones(1), native=native, cost=cost)


def _open_loop_batch(sim: Any, x0, u: np.ndarray, cost: bool) -> Samples:
    """:func:`open_loop` of R control sequences (R, T, m)."""
    R, T, m = u.shape
    n = int(sim.state_dim)
    low = np.ascontiguousarray(sim.action_low, dtype=float).reshape(-1)
    high = np.ascontiguousarray(sim.action_high, dtype=float).reshape(-1)
    if m != low.shape[0] or T < 1 or R < 1:
        raise ValueError(f"u must have shape (R, T, m) with R, T >= 1 and m = {low.shape[0]}, "
                         f"got {u.shape}")
    X0 = np.asarray(x0, dtype=float)
    if X0.shape not in ((n,), (R, n)):
        raise ValueError(f"x0 must have shape ({n},) or ({R}, {n}), got {X0.shape}")
    X0 = np.ascontiguousarray(np.broadcast_to(X0, (R, n)))
    Uc = np.clip(u, low, high)
    if callable(getattr(sim, "native_step", None)) and sim.native_step() is not None:
        # the compiled rollout: R zero-gain controllers, one per row
        X, U, fin, J, transitions = NativeRollouts(sim).run(
            X0, np.arange(R, dtype=np.int64), np.zeros((R, T + 1, n)), np.ascontiguousarray(Uc),
            np.zeros((R, T, m)), np.ones(R), np.zeros((R, T, m, n)), np.zeros((0, T, m)),
            cost=cost)
        return Samples(X[:, None], U[:, None], None if J is None else J.reshape(R, 1), None,
                       fin[:, None], None, transitions)
    if callable(getattr(sim, "rollout", None)):
        with np.errstate(all="ignore"):
            try:
                X = np.array(sim.rollout(X0, Uc), dtype=float).reshape(R, T + 1, n)
            except Exception as exc:  # name what failed; the cause stays chained
                raise SimulationError(f"the simulator's rollout raised ({type(exc).__name__}: "
                                      f"{exc})", -1) from exc
            ok = np.all(np.abs(X) <= DIVERGED, axis=-1)  # (R, T+1); NaN compares False
        fin = ok.all(axis=1)
        if not fin.all():  # truncate each bad row at its first diverged state
            first = np.argmin(ok, axis=1)
            for r in np.flatnonzero(~fin):
                X[r, first[r]:] = np.nan
                Uc[r, max(first[r] - 1, 0):] = np.nan
        U = Uc
    else:
        lin = (np.zeros((1, T, m, n)), np.zeros((1, T + 1, n)), np.zeros(R, dtype=np.int64), Uc)
        X, U, fin = _rollout_numpy(sim, None, lin, X0, T, low, high)
    J = None
    if cost:
        with np.errstate(all="ignore"):
            J = np.asarray(sim.cost.total(X, U), dtype=float).reshape(R, 1)
        J[~np.isfinite(J) | ~fin[:, None]] = np.inf
    return Samples(X[:, None], U[:, None], J, None, fin[:, None], None, R * T)
