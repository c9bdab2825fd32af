"""The simulator protocol that environments implement and optimisers consume.

An environment that iLQR, DDP, the planners or MDGPS can drive exposes its simulator through
the attributes and methods of :class:`Simulator` (on ``env.unwrapped``). Derivatives of the
dynamics then come from the simulator itself, by central finite differences batched over all
time steps and perturbations at once (thesis 3.1), unless the environment also provides
analytic ones (``dynamics_jacobians`` / ``dynamics_hessians``).

Shapes follow the project convention: states ``x`` (B, n), controls ``u`` (B, m), batches lead.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from gpslab.costs import Cost

__all__ = [
    "CountedSimulator",
    "NativeStep",
    "Simulator",
    "as_simulator",
    "carried_simulator",
    "counted",
    "DERIVATIVE_MODES",
    "fd_jacobians",
    "fd_hessians",
    "inside_limits",
    "linearize",
    "second_derivatives",
]


@runtime_checkable
class Simulator(Protocol):
    """Model-free access to an environment's simulator.

    Attributes
    ----------
    state_dim, action_dim : int
        n and m, the sizes of the full simulator state and of the control.
    dt : float
        Seconds of simulated time per :meth:`step_state` call (the control period).
    action_low, action_high : ndarray (m,)
        Control limits in the units ``step_state`` takes (not normalised).
    cost : gpslab.costs.Cost
        The task's cost; the env's reward is ``-cost`` (one definition for both).

    Optional, used when present:

    - ``dynamics_jacobians(x, u) -> (A (B,n,n), B (B,n,m))`` and ``dynamics_hessians(x, u) ->
      (f_xx (B,n,n,n), f_uu (B,n,m,m), f_ux (B,n,m,n))``: derivatives the env provides;
      ``jacobian_transitions`` / ``hessian_transitions`` (int, default 0): how many transitions'
      worth of simulation one point of them costs (0 for closed-form derivatives; SUPERball's
      Jacobians run MuJoCo's finite differences), so that they are counted honestly;
    - ``rollout(x0 (B, n), u (B, T, m)) -> (B, T+1, n)``: a batched open-loop rollout;
    - ``native_step() -> NativeStep | None``: a compiled one-step transition (see
      :class:`NativeStep`) that lets optimisers compile whole rollouts;
    - the maps between the env's observations/actions and the simulator's states/controls:
      ``state_from_observation(obs (..., obs_dim)) -> x (..., n)`` (may raise ``ValueError``
      where an observation does not determine the state), ``observation_is_state`` (bool),
      ``action_to_control(a (..., m)) -> u`` and ``control_to_action(u (..., m)) -> a`` (absent:
      the env's actions are the controls). A state-feedback policy never takes an observation
      as a state unless one of these says it is;
    - for learning a policy on observations (MDGPS): ``observation(x (B, n)) -> (B, obs_dim)``,
      the observation ``step`` returns in state x (batched); ``canonical_state(x)``: x moved by
      a symmetry of the physics and the cost (SUPERball: horizontal translation), used where a
      condition continues from where an earlier sample ended; ``baseline_policy() -> f(x (B, n),
      t) -> u (B, m)``: the env's own controller (SUPERball: the scripted gait) for
      ``init="baseline"``.
    """

    state_dim: int
    action_dim: int
    dt: float
    action_low: np.ndarray
    action_high: np.ndarray
    cost: Cost

    def get_state(self) -> np.ndarray:
        """Return a copy of the full simulator state, shape (n,)."""

    def set_state(self, state: np.ndarray) -> None:
        """Set the full simulator state from shape (n,)."""

    def step_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Batched one-step transition x' = f(x, u): (B, n), (B, m) -> (B, n).

        Must not change the env's own state. Controls outside the limits are clipped as the
        env would clip them.
        """

    def state_difference(self, x1: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """``x1 - x0`` in the state's tangent space (angles wrapped to [-pi, pi)), shape (..., n)."""


class NativeStep(NamedTuple):
    """A simulator's one-step transition as C function pointers, for compiled rollouts.

    ``step`` and ``difference`` are ctypes function pointers (e.g. ``numba.cfunc(...).ctypes``)
    with the C signature ``void f(const double *a, const double *b, const double *params,
    double *out)``: ``step`` writes ``out = f(x=a, u=b)`` (n,) exactly as ``step_state`` does
    for one row (limits clipped, angles wrapped), ``difference`` writes ``out = a - b`` in the
    tangent space as ``state_difference`` (None: plain subtraction). ``params`` is a
    contiguous float64 array passed through unchanged (physical constants).
    """

    step: Any
    difference: Any
    params: np.ndarray


def as_simulator(env: Any) -> Simulator:
    """Return the object implementing :class:`Simulator` behind ``env``.

    Accepts a simulator, a Gymnasium env (wrappers are looked through via ``unwrapped``) or an
    env id string (made with ``gymnasium.make``). An env that carries its simulator (made by
    :func:`gpslab.adapters.configured.make_planning_env`, e.g. ``gps-train env=gymnasium``)
    gives that one. An env that lacks the interface but has a
    registered adapter (its ``spec.id``, or the id given, in
    :data:`gpslab.adapters.ADAPTERS`, e.g. Gymnasium's ``Pendulum-v1``) is driven
    through that adapter (:func:`gpslab.adapters.make_adapter`, a new one each call; its
    ``env`` is the env given, or the one made from the id with the recipe's wrapper). Anything
    else raises ``TypeError`` naming what is missing; an environment gpslab did not define can
    be driven through :class:`gpslab.adapters.SimulatorAdapter`.
    """
    carried = None if _is_simulator(env) else carried_simulator(env)
    if carried is not None:
        return carried
    if isinstance(env, str):
        if _registered_adapter_id(env) is not None:
            from gpslab.adapters import make_adapter

            return make_adapter(env)  # made by the recipe (its wrapper, shimmy's ids)
        import gymnasium

        import gpslab  # noqa: F401  (registers the gpslab/ ids)

        env = gymnasium.make(env)
    sim = env.unwrapped if hasattr(env, "unwrapped") else env
    missing = [a for a in _PROTOCOL if not hasattr(sim, a)]
    if missing:
        env_id = getattr(getattr(env, "spec", None), "id", None)
        if _registered_adapter_id(env_id) is not None:
            from gpslab.adapters import make_adapter

            return make_adapter(env)
        raise TypeError(
            f"{type(sim).__name__} does not expose the gpslab simulator interface (missing: "
            f"{', '.join(missing)}); wrap it in gpslab.adapters.SimulatorAdapter"
        )
    return sim


#: the attributes every simulator has (:class:`Simulator`)
_PROTOCOL = ("state_dim", "action_dim", "dt", "action_low", "action_high", "cost", "get_state",
             "set_state", "step_state", "state_difference")


def _is_simulator(obj: Any) -> bool:
    """A simulator itself (an adapter, a counted wrapper): not an env, the whole protocol."""
    return not isinstance(obj, str) and not hasattr(obj, "unwrapped") \
        and all(hasattr(obj, a) for a in _PROTOCOL)


def carried_simulator(env: Any) -> Any:
    """The simulator an env carries (:class:`gpslab.adapters.configured.PlanningEnv`'s
    ``planning_simulator``), looked for through Gymnasium wrappers (which forward no
    attributes), or None."""
    e = env
    for _ in range(64):  # a wrapper chain is short; never loop on a cyclic one
        sim = getattr(e, "planning_simulator", None)
        if sim is not None:
            return sim
        e = getattr(e, "env", None)
        if e is None:
            return None
    return None


def _registered_adapter_id(env_id: Any) -> str | None:
    """``env_id`` when :data:`gpslab.adapters.ADAPTERS` has a recipe for it, else None
    (imported on use: only envs without the interface need the recipes)."""
    if not isinstance(env_id, str) or not env_id:
        return None
    from gpslab.adapters.recipes import ADAPTERS

    return env_id if env_id in ADAPTERS else None


class CountedSimulator:
    """A simulator that counts every transition evaluated through it.

    Algorithms wrap their simulator once (:func:`counted`) and pass everything through it:
    rollouts, line searches, finite differences (one row of ``step_state`` = one transition),
    ``rollout`` (B * T), env-provided derivatives that simulate (B times the simulator's
    ``jacobian_transitions`` / ``hessian_transitions``) and compiled rollouts, which report
    their transitions through :meth:`record`. Every other attribute is the wrapped
    simulator's. ``num_transitions`` is the running total.
    """

    _COUNTED = ("rollout", "dynamics_jacobians", "dynamics_hessians")

    def __init__(self, sim: Any):
        object.__setattr__(self, "sim", sim)
        object.__setattr__(self, "num_transitions", 0)

    def __getattr__(self, name: str) -> Any:
        # only reached for names not defined here: the wrapped simulator's attributes
        if name in CountedSimulator._COUNTED:
            fn = getattr(self.sim, name)  # AttributeError when the simulator lacks it
            wrapped = getattr(self, f"_counted_{name}")(fn)
            object.__setattr__(self, name, wrapped)  # made once, then a plain attribute
            return wrapped
        return getattr(self.sim, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "num_transitions":
            object.__setattr__(self, name, int(value))
        else:
            setattr(self.sim, name, value)

    def record(self, n: int) -> None:
        """Count ``n`` transitions evaluated outside ``step_state`` (compiled rollouts)."""
        object.__setattr__(self, "num_transitions", self.num_transitions + int(n))

    def step_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        out = self.sim.step_state(x, u)
        self.record(np.shape(out)[0] if np.ndim(out) == 2 else 1)
        return out

    def _counted_rollout(self, fn):
        def rollout(x0, u, *args, **kwargs):
            out = fn(x0, u, *args, **kwargs)
            self.record(np.shape(u)[0] * np.shape(u)[1])
            return out
        return rollout

    def _counted_derivatives(self, fn, per_point_attr: str):
        """``fn`` (env-provided derivatives at B points) counting B times the simulator's
        ``per_point_attr`` transitions (0: closed-form derivatives simulate nothing)."""
        per_point = int(getattr(self.sim, per_point_attr, 0))

        def derivatives(x, u, *args, **kwargs):
            out = fn(x, u, *args, **kwargs)
            if per_point:
                self.record(np.atleast_2d(x).shape[0] * per_point)
            return out
        return derivatives

    def _counted_dynamics_jacobians(self, fn):
        return self._counted_derivatives(fn, "jacobian_transitions")

    def _counted_dynamics_hessians(self, fn):
        return self._counted_derivatives(fn, "hessian_transitions")

    def __repr__(self) -> str:
        return f"CountedSimulator({self.sim!r}, num_transitions={self.num_transitions})"


def counted(sim: Any) -> CountedSimulator:
    """``sim`` behind a :class:`CountedSimulator` (returned as is if it already is one)."""
    return sim if isinstance(sim, CountedSimulator) else CountedSimulator(sim)


def _diff(sim_or_diff, a, b):
    if sim_or_diff is None:
        return a - b
    if callable(sim_or_diff):
        return sim_or_diff(a, b)
    return sim_or_diff.state_difference(a, b)


def fd_jacobians(step, x: np.ndarray, u: np.ndarray, *, eps: float | np.ndarray = 1e-5,
                 diff=None) -> tuple[np.ndarray, np.ndarray]:
    """Central finite-difference Jacobians of a batched transition (thesis 3.1).

    Parameters
    ----------
    step : callable (B, n), (B, m) -> (B, n)
        Batched transition, e.g. ``sim.step_state``. Called once, on a batch of
        ``T * 2 * (n + m)`` perturbed points: no per-step Python loop.
    x : (T, n), u : (T, m)
        Linearisation points.
    eps : float or (n + m,) array
        Perturbation size per coordinate (state first, then control).
    diff : callable (a, b) -> a - b, optional
        State difference (e.g. ``sim.state_difference``) so wrapped angles difference correctly.

    Returns
    -------
    A : (T, n, n), B : (T, n, m) with ``f(x + dx, u + du) ~ f(x, u) + A dx + B du``.
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    u = np.atleast_2d(np.asarray(u, dtype=float))
    T, n = x.shape
    m = u.shape[1]
    d = n + m
    h = np.broadcast_to(np.asarray(eps, dtype=float), (d,))
    z = np.concatenate([x, u], axis=1)
    E = np.diag(h)
    Z = np.concatenate([z[:, None, :] + E[None], z[:, None, :] - E[None]], axis=1)  # (T, 2d, d)
    Z = Z.reshape(T * 2 * d, d)
    out = np.asarray(step(Z[:, :n], Z[:, n:]), dtype=float).reshape(T, 2, d, n)
    J = _diff(diff, out[:, 0], out[:, 1]) / (2.0 * h[None, :, None])  # (T, d, n): d f / d z_j
    J = np.swapaxes(J, 1, 2)  # (T, n, d)
    return J[:, :, :n].copy(), J[:, :, n:].copy()


def fd_hessians(step, x: np.ndarray, u: np.ndarray, *, eps: float | np.ndarray = 1e-4,
                diff=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Second derivatives of a batched transition by central differences of :func:`fd_jacobians`.

    Returns ``f_xx`` (T, n, n, n), ``f_uu`` (T, n, m, m), ``f_ux`` (T, n, m, n), where
    ``f_xx[t, i]`` is the Hessian of component i of f with respect to x. Used by DDP (thesis
    2.3, eq. 3.11-3.13); costs ``T * 4 * (n + m)**2`` transitions in one batch.
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    u = np.atleast_2d(np.asarray(u, dtype=float))
    T, n = x.shape
    m = u.shape[1]
    d = n + m
    h = np.broadcast_to(np.asarray(eps, dtype=float), (d,))
    z = np.concatenate([x, u], axis=1)
    E = np.diag(h)
    Z = np.concatenate([z[:, None, :] + E[None], z[:, None, :] - E[None]], axis=1).reshape(-1, d)
    # Jacobian of f at each perturbed point (first-order step an order smaller than eps).
    A, B = fd_jacobians(step, Z[:, :n], Z[:, n:], eps=h * 1e-1, diff=diff)
    J = np.concatenate([A, B], axis=2).reshape(T, 2, d, n, d)  # [t, sign, j, i, k] = df_i/dz_k
    H = (J[:, 0] - J[:, 1]) / (2.0 * h[None, :, None, None])  # [t, j, i, k] = d2 f_i / dz_j dz_k
    H = np.transpose(H, (0, 2, 1, 3))  # (T, n, d, d)
    H = 0.5 * (H + np.swapaxes(H, -1, -2))
    return H[:, :, :n, :n].copy(), H[:, :, n:, n:].copy(), H[:, :, n:, :n].copy()


#: ``derivatives`` options of the dynamics derivatives (``"analytic"``: old name of ``"env"``)
DERIVATIVE_MODES = ("auto", "fd", "env")


def inside_limits(u: np.ndarray, low: np.ndarray, high: np.ndarray, margin: float) -> np.ndarray:
    """Controls moved ``margin`` inside the limits, for finite differences.

    The simulator clips controls, so a central difference across a limit sees half the control
    effect (``f(u_max + eps) = f(u_max)``). Limit-hugging controls (the box QP puts them exactly
    on the limit) are differenced just inside it: the one-sided derivative the box QP needs,
    within O(margin) of the true one for smooth dynamics. Limits narrower than the margin are
    left as they are.
    """
    lo, hi = low + margin, high - margin
    ok = hi > lo
    if not np.any(ok & (np.isfinite(lo) | np.isfinite(hi))):
        return u
    return np.where(ok, np.clip(u, np.where(ok, lo, -np.inf), np.where(ok, hi, np.inf)), u)


def _use_env(sim, name: str, derivatives: str) -> bool:
    if derivatives == "fd":
        return False
    if derivatives == "env" and not hasattr(sim, name):
        raise ValueError(f"derivatives='env' but the simulator has no {name}; use 'fd' or 'auto'")
    return hasattr(sim, name)


def linearize(sim: Simulator, x: np.ndarray, u: np.ndarray, *, derivatives: str = "auto",
              eps: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """Dynamics Jacobians ``A`` (T, n, n), ``B`` (T, n, m) of ``sim`` at x (T, n), u (T, m).

    ``derivatives``: ``"env"`` the simulator's ``dynamics_jacobians``; ``"fd"`` central finite
    differences of ``step_state`` in one batched call (``T * 2 (n + m)`` transitions, controls
    on a limit differenced just inside it, :func:`inside_limits`); ``"auto"`` the env's when it
    has them and they do not raise ``NotImplementedError``, else FD. Pass a counted simulator
    (:class:`CountedSimulator`) and every transition this costs is counted.
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    u = np.atleast_2d(np.asarray(u, dtype=float))
    if derivatives != "fd" and (derivatives == "auto" and hasattr(sim, "dynamics_jacobians")
                                or _use_env(sim, "dynamics_jacobians", derivatives)):
        try:
            A, B = sim.dynamics_jacobians(x, u)
            return np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(B, dtype=float)
        except NotImplementedError:  # e.g. an integrator without analytic derivatives
            if derivatives == "env":
                raise
    low = np.asarray(sim.action_low, dtype=float)
    high = np.asarray(sim.action_high, dtype=float)
    with np.errstate(all="ignore"):
        A, B = fd_jacobians(sim.step_state, x, inside_limits(u, low, high, eps), eps=eps,
                            diff=sim.state_difference)
    return np.ascontiguousarray(A), np.ascontiguousarray(B)


def second_derivatives(sim: Simulator, x: np.ndarray, u: np.ndarray, *,
                       derivatives: str = "auto", eps: float = 1e-5):
    """``f_xx`` (T, n, n, n), ``f_uu`` (T, n, m, m), ``f_ux`` (T, n, m, n) (DDP), chosen as in
    :func:`linearize` (FD: :func:`fd_hessians` with a step of at least 1e-4)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    u = np.atleast_2d(np.asarray(u, dtype=float))
    if _use_env(sim, "dynamics_hessians", derivatives if derivatives != "env" else "auto"):
        try:
            return tuple(np.ascontiguousarray(a, dtype=float) for a in sim.dynamics_hessians(x, u))
        except NotImplementedError:
            pass
    h = max(eps, 1e-4)
    low = np.asarray(sim.action_low, dtype=float)
    high = np.asarray(sim.action_high, dtype=float)
    with np.errstate(all="ignore"):
        out = fd_hessians(sim.step_state, x, inside_limits(u, low, high, 1.1 * h), eps=h,
                          diff=sim.state_difference)
    return tuple(np.ascontiguousarray(a, dtype=float) for a in out)
