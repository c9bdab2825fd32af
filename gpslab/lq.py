"""Typed LQ data shared by iLQR, MPC and MDGPS: the LQ approximation of a trajectory and the
linear-Gaussian controller that a backward pass produces, and the two functions that build
the approximation: :func:`quadratize` (a simulator's dynamics and cost along a trajectory) and
:func:`quadratize_cost` (the cost alone, for dynamics from elsewhere, e.g. fitted from samples).
The records' constructors check their arrays; the optimisers' hot paths build them through
:mod:`gpslab._fastpath`, which says what it skips.

Conventions (the DDP convention, used by every optimiser in gpslab; ``gpslab.algos.lqr``
uses the thesis's LQR convention and names the difference in its docstring):

- Deviations are taken from a reference trajectory ``(x_ref (T+1, n), u_ref (T, m))``:
  ``dx_t = x_t (-) x_ref_t`` (the simulator's ``state_difference``, angles wrapped) and
  ``du_t = u_t - u_ref_t``.
- Dynamics to first order: ``dx_{t+1} = fx_t dx_t + fu_t du_t + fc_t`` with the defect
  ``fc_t = f(x_ref_t, u_ref_t) (-) x_ref_{t+1}`` (zero along a rollout).
- Cost with 1/2 factors: ``l_t ~ l_t + lx_t' dx + lu_t' du + 1/2 dx' lxx_t dx + 1/2 du' luu_t du
  + du' lux_t dx``; terminal ``l_T ~ l_T + vx' dx + 1/2 dx' vxx dx``.
- The controller acts on deviations: ``u_t = u_ref_t + k_t + K_t dx_t (+ noise)``. So ``K``
  here is minus the ``K`` of the textbook LQR law ``u = -K x``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from gpslab import _fastpath
from gpslab.simulator import linearize, second_derivatives
from gpslab.validation import as_array

__all__ = ["LQApproximation", "LinearGaussianController", "quadratize", "quadratize_cost"]


def _c(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


class _Sizes:
    """T, n, m of a record holding ``x_ref`` (T+1, n) and ``u_ref`` (T, m)."""

    @property
    def horizon(self) -> int:
        return self.u_ref.shape[0]

    @property
    def state_dim(self) -> int:
        return self.x_ref.shape[1]

    @property
    def action_dim(self) -> int:
        return self.u_ref.shape[1]


#: field -> shape key (T steps, n states, m controls; "T1" = T + 1)
_LQ_SHAPES = (("x_ref", "T1n"), ("u_ref", "Tm"), ("fx", "Tnn"), ("fu", "Tnm"), ("lx", "Tn"),
              ("lu", "Tm"), ("lxx", "Tnn"), ("luu", "Tmm"), ("lux", "Tmn"), ("vx", "n"),
              ("vxx", "nn"), ("fc", "Tn"), ("l", "T"), ("fxx", "Tnnn"), ("fuu", "Tnmm"),
              ("fux", "Tnmn"), ("dyn_cov", "Tnn"))


@dataclasses.dataclass(eq=False)
class LQApproximation(_Sizes):
    """Linear dynamics and quadratic cost along a reference trajectory (crocoddyl's action
    data, as arrays over the horizon). Shapes: T steps, n states, m controls.

    Attributes
    ----------
    x_ref (T+1, n), u_ref (T, m) : the reference the deviations are taken from.
    fx (T, n, n), fu (T, n, m) : dynamics Jacobians; fc (T, n) : defect (see module docstring).
    l (T,), lx (T, n), lu (T, m), lxx (T, n, n), luu (T, m, m), lux (T, m, n) : running cost
        value and derivatives.
    l_final : float, vx (n,), vxx (n, n) : terminal cost value, gradient and Hessian.
    fxx (T, n, n, n), fuu (T, n, m, m), fux (T, n, m, n) : second-order dynamics terms (DDP),
        or None. ``fxx[t, i]`` is the Hessian of component i of f in x.
    dyn_cov (T, n, n) : covariance of the transition noise (fitted dynamics), or None.

    A record of arrays: treat it as read-only (use :meth:`replace` for a changed copy).
    """

    x_ref: np.ndarray
    u_ref: np.ndarray
    fx: np.ndarray
    fu: np.ndarray
    lx: np.ndarray
    lu: np.ndarray
    lxx: np.ndarray
    luu: np.ndarray
    lux: np.ndarray
    vx: np.ndarray
    vxx: np.ndarray
    fc: np.ndarray | None = None
    l: np.ndarray | None = None
    l_final: float = 0.0
    fxx: np.ndarray | None = None
    fuu: np.ndarray | None = None
    fux: np.ndarray | None = None
    dyn_cov: np.ndarray | None = None

    def __post_init__(self) -> None:
        T, m = np.shape(self.u_ref)
        n = np.shape(self.x_ref)[1]
        want = {"T1n": (T + 1, n), "Tm": (T, m), "Tnn": (T, n, n), "Tnm": (T, n, m),
                "Tn": (T, n), "Tmm": (T, m, m), "Tmn": (T, m, n), "n": (n,), "nn": (n, n),
                "T": (T,), "Tnnn": (T, n, n, n), "Tnmm": (T, n, m, m), "Tnmn": (T, n, m, n)}
        for name, key in _LQ_SHAPES:
            v = getattr(self, name)
            if v is None:
                continue
            v = _c(v)
            object.__setattr__(self, name, v)
            shape = want[key]
            if v.shape != shape:
                raise ValueError(f"LQApproximation.{name} must have shape {shape}, got {v.shape}")
        object.__setattr__(self, "l_final", float(self.l_final))

    @property
    def second_order(self) -> bool:
        """Whether the DDP terms are present."""
        return self.fxx is not None

    def replace(self, **changes: Any) -> LQApproximation:
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True, eq=False)
class LinearGaussianController(_Sizes):
    """Time-varying linear-Gaussian controller ``u_t ~ N(u_ref_t + k_t + K_t dx_t, cov_t)``.

    ``dx_t = x_t (-) x_ref_t`` (pass the simulator's ``state_difference`` to :meth:`act`).
    The deterministic iLQR policy is the zero-covariance case (``cov=None``). Past the
    horizon (t >= T) the last step's terms are held about ``x_ref_T``.

    Attributes
    ----------
    K (T, m, n), k (T, m), x_ref (T+1, n), u_ref (T, m)
    cov (T, m, m) or None : control covariance; ``chol`` (lower Cholesky factor) and
        ``inv_cov`` are derived from it (the backward pass of the KL-constrained C-step gives
        ``cov = Q_uu^{-1}``, ``inv_cov = Q_uu``).
    """

    K: np.ndarray
    k: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    cov: np.ndarray | None = None
    chol: np.ndarray | None = dataclasses.field(default=None, repr=False)
    inv_cov: np.ndarray | None = dataclasses.field(default=None, repr=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        u_ref = as_array("u_ref", self.u_ref, ndim=2)
        T, m = u_ref.shape
        x_ref = as_array("x_ref", self.x_ref, ndim=2)
        n = x_ref.shape[1]
        if x_ref.shape[0] != T + 1:
            raise ValueError(f"x_ref must have shape (T+1, n) = ({T + 1}, {n}), got {x_ref.shape}")
        K = as_array("K", self.K, shape=(T, m, n))
        k = as_array("k", self.k, shape=(T, m))
        for name, v in (("K", K), ("k", k), ("x_ref", x_ref), ("u_ref", u_ref)):
            put(self, name, _c(v))
        if self.cov is not None:
            cov = as_array("cov", self.cov, shape=(T, m, m))
            cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
            try:
                chol = np.linalg.cholesky(cov) if self.chol is None else \
                    as_array("chol", self.chol, shape=(T, m, m))
            except np.linalg.LinAlgError:
                bad = [t for t in range(T) if np.linalg.eigvalsh(cov[t])[0] <= 0]
                raise ValueError(f"cov must be positive definite at every step; it is not at "
                                 f"t = {bad[:5]}") from None
            inv = np.linalg.inv(cov) if self.inv_cov is None else \
                as_array("inv_cov", self.inv_cov, shape=(T, m, m))
            put(self, "cov", _c(cov))
            put(self, "chol", _c(chol))
            put(self, "inv_cov", _c(inv))
        elif self.chol is not None or self.inv_cov is not None:
            raise ValueError("chol and inv_cov are derived from cov; give cov")

    @classmethod
    def _trusted(cls, K, k, x_ref, u_ref) -> LinearGaussianController:
        """A deterministic controller from arrays an optimiser just computed (float64,
        C-contiguous, consistent shapes), without the checks (:func:`gpslab._fastpath.unchecked`)."""
        return _fastpath.unchecked(cls, {"K": K, "k": k, "x_ref": x_ref, "u_ref": u_ref})

    @property
    def stochastic(self) -> bool:
        return self.cov is not None

    # -- derived controllers --------------------------------------------------------------------
    def deterministic(self) -> LinearGaussianController:
        """The same controller without noise (the mean)."""
        return LinearGaussianController(self.K, self.k, self.x_ref, self.u_ref)

    def with_step(self, alpha: float) -> LinearGaussianController:
        """The controller with its feed-forward term scaled by ``alpha`` (a line-search step)."""
        return dataclasses.replace(self, k=alpha * self.k, chol=None, inv_cov=None)

    def with_covariance(self, cov: np.ndarray | None) -> LinearGaussianController:
        """The controller with covariance ``cov`` (T, m, m) (None: deterministic)."""
        return LinearGaussianController(self.K, self.k, self.x_ref, self.u_ref, cov)

    # -- acting -----------------------------------------------------------------------------------
    def mean(self, x: np.ndarray, t: np.ndarray | int, state_difference=None) -> np.ndarray:
        """Mean control ``u_ref_t + k_t + K_t dx`` at states x (B, n) and times t (B,) or int.

        ``state_difference(a, b)``: the simulator's (None: plain subtraction). Times past the
        horizon hold the last step's terms about ``x_ref_T``.
        """
        x = np.atleast_2d(np.asarray(x, dtype=float))
        T = self.horizon
        t = np.broadcast_to(np.asarray(t, dtype=np.int64), (x.shape[0],))
        tc = np.minimum(t, T - 1)
        ref = np.where((t >= T)[:, None], self.x_ref[T], self.x_ref[tc])
        dx = x - ref if state_difference is None else state_difference(x, ref)
        return self.u_ref[tc] + self.k[tc] + np.einsum("bmn,bn->bm", self.K[tc], dx)

    def noise(self, eps: np.ndarray, t: np.ndarray | int) -> np.ndarray:
        """Control noise ``chol_t eps`` for standard-normal eps (B, m); zero if deterministic."""
        eps = np.atleast_2d(np.asarray(eps, dtype=float))
        if self.chol is None:
            return np.zeros_like(eps)
        t = np.minimum(np.broadcast_to(np.asarray(t, dtype=np.int64), (eps.shape[0],)),
                       self.horizon - 1)
        return np.einsum("bij,bj->bi", self.chol[t], eps)

    def act(self, x: np.ndarray, t: np.ndarray | int, eps: np.ndarray | None = None,
            state_difference=None) -> np.ndarray:
        """A control at states x (B, n), times t: the mean plus ``chol_t eps`` when given."""
        u = self.mean(x, t, state_difference)
        return u if eps is None else u + self.noise(eps, t)

    # -- files ----------------------------------------------------------------------------------
    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The arrays (for :func:`gpslab.serialization.save_arrays`)."""
        out = {f"{prefix}K": self.K, f"{prefix}k": self.k, f"{prefix}x_ref": self.x_ref,
               f"{prefix}u_ref": self.u_ref}
        if self.cov is not None:
            out[f"{prefix}cov"] = self.cov
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], prefix: str = ""
                    ) -> LinearGaussianController:
        """Inverse of :meth:`to_arrays`; ``ValueError`` naming a missing or mis-shaped array."""
        need = [f"{prefix}{k}" for k in ("K", "k", "x_ref", "u_ref")]
        missing = [k for k in need if k not in arrays]
        if missing:
            raise ValueError(f"controller arrays {missing} are missing")
        return cls(*(arrays[k] for k in need), cov=arrays.get(f"{prefix}cov"))


def _trajectory(x, u) -> tuple[np.ndarray, np.ndarray]:
    """x (T+1, n), u (T, m) as float64 C-contiguous arrays; ``ValueError`` naming a bad shape."""
    x = np.ascontiguousarray(x, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    if x.ndim != 2 or u.ndim != 2 or x.shape[0] != u.shape[0] + 1:
        raise ValueError(f"x must have shape (T+1, n) and u (T, m), got x {x.shape} and "
                         f"u {u.shape}")
    return x, u


def _cost_expansion(cost: Any, x: np.ndarray, u: np.ndarray, t: np.ndarray | None
                    ) -> dict[str, Any]:
    """The cost fields of an :class:`LQApproximation` along (x (T+1, n), u (T, m)): the
    running cost's derivatives at ``(x_t, u_t, t)`` for the time indices ``t`` (T,) (default
    0..T-1) and the terminal cost's at ``x_T``. ``ValueError`` when the cost returns arrays
    of the wrong shapes."""
    T, n, m = u.shape[0], x.shape[1], u.shape[1]
    rd = cost.running_derivatives(x[:-1], u, _fastpath.time_indices(T) if t is None else t)
    td = cost.terminal_derivatives(x[-1:])
    c = np.ascontiguousarray
    fields = {"l": c(rd.l, dtype=float), "lx": c(rd.lx, dtype=float),
              "lu": c(rd.lu, dtype=float), "lxx": c(rd.lxx, dtype=float),
              "luu": c(rd.luu, dtype=float), "lux": c(rd.lux, dtype=float),
              "vx": c(td.lx[0], dtype=float), "vxx": c(td.lxx[0], dtype=float)}
    got = (fields["l"].shape, fields["lx"].shape, fields["lu"].shape, fields["lxx"].shape,
           fields["luu"].shape, fields["lux"].shape, fields["vx"].shape, fields["vxx"].shape)
    want = ((T,), (T, n), (T, m), (T, n, n), (T, m, m), (T, m, n), (n,), (n, n))
    if got != want:
        bad = [f"{k} {g} (expected {w})" for k, g, w in zip(fields, got, want) if g != w]
        raise ValueError(f"the cost's derivatives have wrong shapes: {bad}")
    fields["l_final"] = float(td.l[0])
    return fields


def quadratize_cost(cost: Any, x: np.ndarray, u: np.ndarray, t: np.ndarray | None = None
                    ) -> LQApproximation:
    """The quadratic expansion of ``cost`` (a :class:`gpslab.costs.Cost`) along
    (x (T+1, n), u (T, m)), as an :class:`LQApproximation` whose dynamics ``fx``, ``fu`` are
    zero (the caller supplies them: MDGPS's C-step takes its dynamics from the fit).

    ``l``, ``lx``, ``lu``, ``lxx``, ``luu``, ``lux`` (T, ...) are
    ``cost.running_derivatives(x[:-1], u, t)`` with time indices ``t`` (T,) (default
    ``0..T-1``); ``l_final``, ``vx`` (n,), ``vxx`` (n, n) are
    ``cost.terminal_derivatives(x[-1:])``. The reference is (x, u): deviations are from it.
    :func:`quadratize` gives the same cost fields together with the simulator's dynamics.
    """
    x, u = _trajectory(x, u)
    T, n, m = u.shape[0], x.shape[1], u.shape[1]
    fields = _cost_expansion(cost, x, u, t)
    fields.update(x_ref=x, u_ref=u, fx=np.zeros((T, n, n)), fu=np.zeros((T, n, m)))
    # what the cost returned is checked in _cost_expansion; the rest is built here
    return _fastpath.unchecked(LQApproximation, fields)


def quadratize(sim: Any, x: np.ndarray, u: np.ndarray, *, derivatives: str = "auto",
               fd_eps: float = 1e-5, second_order: bool = False) -> LQApproximation:
    """The LQ approximation of ``sim``'s dynamics and cost along (x (T+1, n), u (T, m)).

    Dynamics from :func:`gpslab.simulator.linearize` (env-provided or finite differences, see
    ``derivatives``), DDP terms from :func:`gpslab.simulator.second_derivatives` when
    ``second_order``; the cost fields are :func:`quadratize_cost`'s (``sim.cost``'s own
    derivatives, analytic or FD). The reference is (x, u) itself, so the defect ``fc`` is
    zero when x is u's rollout.
    """
    x, u = _trajectory(x, u)
    T, n, m = u.shape[0], x.shape[1], u.shape[1]
    fx, fu = linearize(sim, x[:-1], u, derivatives=derivatives, eps=fd_eps)
    fx, fu = np.ascontiguousarray(fx, dtype=float), np.ascontiguousarray(fu, dtype=float)
    if fx.shape != (T, n, n) or fu.shape != (T, n, m):
        raise ValueError(f"the simulator's Jacobians have wrong shapes: fx {fx.shape} "
                         f"(expected {(T, n, n)}), fu {fu.shape} (expected {(T, n, m)})")
    fields = _cost_expansion(sim.cost, x, u, None)
    fields.update(x_ref=x, u_ref=u, fx=fx, fu=fu)
    if second_order:
        fxx, fuu, fux = second_derivatives(sim, x[:-1], u, derivatives=derivatives, eps=fd_eps)
        return LQApproximation(fxx=fxx, fuu=fuu, fux=fux, **fields)
    # the shapes of what the simulator and the cost returned are checked above; the record's
    # general checks would run again on every iLQR iteration
    return _fastpath.unchecked(LQApproximation, fields)
