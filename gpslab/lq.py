"""Typed LQ data shared by iLQR, MPC and MDGPS: the LQ approximation of a trajectory and the
linear-Gaussian controller that a backward pass produces.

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

from gpslab.simulator import linearize, second_derivatives
from gpslab.validation import as_array

__all__ = ["LQApproximation", "LinearGaussianController", "quadratize"]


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
        fields = self.__dict__
        for name, key in _LQ_SHAPES:
            v = fields[name]
            if v is None:
                continue
            if type(v) is not np.ndarray or v.dtype != np.float64 or not v.flags.c_contiguous:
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
        contiguous, consistent shapes): skips the checks, which cost more than an iLQR
        line search on a small system."""
        self = object.__new__(cls)
        # frozen: fields are set through the instance dict, as dataclasses itself does
        self.__dict__.update(K=K, k=k, x_ref=x_ref, u_ref=u_ref, cov=None, chol=None,
                             inv_cov=None)
        return self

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


_ARANGE = np.arange(0)


def _arange(T: int) -> np.ndarray:
    """``np.arange(T)``, reused (time indices of every iteration's cost derivatives)."""
    global _ARANGE
    if _ARANGE.shape[0] < T:
        _ARANGE = np.arange(max(T, 2 * _ARANGE.shape[0]))
        _ARANGE.setflags(write=False)
    return _ARANGE[:T]


def quadratize(sim: Any, x: np.ndarray, u: np.ndarray, *, derivatives: str = "auto",
               fd_eps: float = 1e-5, second_order: bool = False) -> LQApproximation:
    """The LQ approximation of ``sim``'s dynamics and cost along (x (T+1, n), u (T, m)).

    Dynamics from :func:`gpslab.simulator.linearize` (env-provided or finite differences, see
    ``derivatives``), DDP terms from :func:`gpslab.simulator.second_derivatives` when
    ``second_order``; cost derivatives from ``sim.cost`` (its own, analytic or FD). The
    reference is (x, u) itself, so the defect ``fc`` is zero when x is u's rollout.
    """
    x = np.ascontiguousarray(x, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    T = u.shape[0]
    xs = x[:-1]
    fx, fu = linearize(sim, xs, u, derivatives=derivatives, eps=fd_eps)
    cost = sim.cost
    rd = cost.running_derivatives(xs, u, _arange(T))
    td = cost.terminal_derivatives(x[-1:])
    fxx = fuu = fux = None
    if second_order:
        fxx, fuu, fux = second_derivatives(sim, x[:-1], u, derivatives=derivatives, eps=fd_eps)
    n, m = x.shape[1], u.shape[1]
    c = np.ascontiguousarray
    fields = dict(x_ref=x, u_ref=u, fx=c(fx, dtype=float), fu=c(fu, dtype=float),
                  lx=c(rd.l_x, dtype=float), lu=c(rd.l_u, dtype=float),
                  lxx=c(rd.l_xx, dtype=float), luu=c(rd.l_uu, dtype=float),
                  lux=c(rd.l_ux, dtype=float), vx=c(td.l_x[0], dtype=float),
                  vxx=c(td.l_xx[0], dtype=float), l=rd.l, fxx=fxx, fuu=fuu, fux=fux)
    # what the simulator and the cost returned is checked here, cheaply (this runs once per
    # iLQR iteration, where the record's general checks would cost a tenth of the iteration)
    got = (fields["fx"].shape, fields["fu"].shape, fields["lx"].shape, fields["lu"].shape,
           fields["lxx"].shape, fields["luu"].shape, fields["lux"].shape, fields["vx"].shape,
           fields["vxx"].shape)
    want = ((T, n, n), (T, n, m), (T, n), (T, m), (T, n, n), (T, m, m), (T, m, n), (n,), (n, n))
    if got != want:
        names = ("fx", "fu", "lx", "lu", "lxx", "luu", "lux", "vx", "vxx")
        bad = [f"{k} {g} (expected {w})" for k, g, w in zip(names, got, want) if g != w]
        raise ValueError(f"the simulator's or cost's derivatives have wrong shapes: {bad}")
    if second_order:
        return LQApproximation(**fields, l_final=float(np.asarray(td.l).reshape(-1)[0]))
    fields["l_final"] = float(td.l[0])
    fields["fc"] = fields["dyn_cov"] = None
    self = object.__new__(LQApproximation)
    self.__dict__.update(fields)
    return self
