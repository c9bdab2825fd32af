"""Settings of :class:`gpslab.algos.ILQR`: every option's default, type and range, once.

Light on purpose (no numba, no torch): the Hydra configs import it to register the defaults
(``configs/algo/ilqr.yaml`` starts from them), and policy files store a :class:`ILQRSettings`
as JSON.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from gpslab.settings import Settings, check_bool, check_choice, check_float, check_int, register

__all__ = ["DERIVATIVES", "ILQRSettings", "LIMIT_MODES", "SCHEDULES", "register_configs"]

#: ``derivatives`` values; "env" (the env's own dynamics_jacobians / dynamics_hessians) was
#: called "analytic" before, which is kept as an alias
DERIVATIVES = ("auto", "fd", "env")
_DERIVATIVE_ALIASES = {"analytic": "env"}
LIMIT_MODES = ("boxqp", "clamp")
SCHEDULES = ("multiplicative", "quadratic")


@dataclasses.dataclass(frozen=True)
class ILQRSettings(Settings):
    """Options of iLQR / DDP (thesis ch. 3, 2.3). All are keyword arguments of ``ILQR``.

    Attributes
    ----------
    horizon : int or None
        Control steps T; None: the env's ``horizon`` (or its spec's ``max_episode_steps``).
    init_value : float or list of m floats
        Torque of ``init="constant"`` (2.0 N m, thesis 3.5.2).
    max_iter : int >= 1
        Iterations at most (one backward and one batched forward pass each).
    tol : float >= 0
        Stop when an accepted step lowers J by less than ``tol * |J|``, or the backward pass
        expects less than that (at an undamped lambda).
    tol_grad : float >= 0
        Stop when ``max_t,i |k_t,i| / (|u_t,i| + 1) < tol_grad`` (Tassa's gradient norm).
    lambda_init, lambda_min, lambda_max : float > 0
        Levenberg-Marquardt regulariser added to the eigenvalues of Q_uu (thesis 3.3): start,
        floor, and the ceiling above which no step helps any more (3.4) and iLQR stops.
    lambda_factor : float > 1
        lambda is multiplied by it after a rejected step and divided after a full-ish one
        (``"multiplicative"``, thesis 3.4); the base of Tassa's schedule with ``"quadratic"``.
    lambda_schedule : "multiplicative" | "quadratic"
    alphas : list of float in (0, 1] or None
        Line-search step sizes, all evaluated in one batch; None: ``0.5 ** arange(10)``.
    armijo : float in [0, 1)
        Least ratio of actual to expected improvement that accepts a step. 0 accepts any
        improvement (Tassa et al.'s default); the largest acceptable alpha is taken.
    step_thresholds : (lo, hi) with 0 <= lo <= hi <= 1
        After an accepted step with ``alpha >= hi`` lambda falls, with ``alpha <= lo`` it rises
        (as crocoddyl's th_stepdec / th_stepinc).
    derivatives : "auto" | "fd" | "env"
        Dynamics derivatives: central finite differences of ``step_state`` (thesis 3.1), the
        env's own ``dynamics_jacobians``/``dynamics_hessians``, or the env's when it has them
        (auto). ``"analytic"`` is accepted as the old name of ``"env"``.
    fd_eps : float > 0
        Finite-difference perturbation (state and control units).
    second_order : bool
        DDP: keep the second-order dynamics terms ``V_x' f_xx`` etc. of 3.11-3.13.
    control_limits : "boxqp" | "clamp"
        Limits as a box-constrained QP inside the backward pass (clamped controls get zero
        feedback), or an unconstrained pass whose controls the forward pass clips.
    native : "auto" | True | False
        Use the simulator's compiled one-step transition (``native_step()``) for rollouts.
    """

    horizon: int | None = None
    init_value: float | tuple[float, ...] = 2.0
    max_iter: int = 100
    tol: float = 1e-6
    tol_grad: float = 1e-5
    lambda_init: float = 1e-4
    lambda_min: float = 1e-9
    lambda_max: float = 1e10
    lambda_factor: float = 10.0
    lambda_schedule: Literal["multiplicative", "quadratic"] = "multiplicative"
    alphas: tuple[float, ...] | None = None
    armijo: float = 1e-2
    step_thresholds: tuple[float, float] = (0.1, 0.9)
    derivatives: Literal["auto", "fd", "env"] = "auto"
    fd_eps: float = 1e-5
    second_order: bool = False
    control_limits: Literal["boxqp", "clamp"] = "boxqp"
    native: Literal["auto"] | bool = "auto"

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        put(self, "horizon", check_int("horizon", self.horizon, 1, optional=True))
        iv = self.init_value
        if isinstance(iv, (list, tuple)) or hasattr(iv, "tolist"):
            iv = list(iv.tolist() if hasattr(iv, "tolist") else iv)
            if not iv:
                raise ValueError(f"init_value must be a number or a non-empty list, got {iv!r}")
            iv = tuple(check_float(f"init_value[{i}]", v) for i, v in enumerate(iv))
        else:
            iv = check_float("init_value", iv)
        put(self, "init_value", iv)
        put(self, "max_iter", check_int("max_iter", self.max_iter, 1))
        put(self, "tol", check_float("tol", self.tol, low=0.0))
        put(self, "tol_grad", check_float("tol_grad", self.tol_grad, low=0.0))
        for name in ("lambda_init", "lambda_min", "lambda_max"):
            put(self, name, check_float(name, getattr(self, name), low=0.0, low_open=True))
        if self.lambda_min > self.lambda_max:
            raise ValueError(f"lambda_min ({self.lambda_min!r}) must not exceed lambda_max "
                             f"({self.lambda_max!r})")
        if not self.lambda_min <= self.lambda_init <= self.lambda_max:
            raise ValueError(f"lambda_init must lie in [lambda_min, lambda_max] = "
                             f"[{self.lambda_min!r}, {self.lambda_max!r}], got "
                             f"{self.lambda_init!r}")
        put(self, "lambda_factor", check_float("lambda_factor", self.lambda_factor, low=1.0,
                                               low_open=True))
        put(self, "lambda_schedule", check_choice("lambda_schedule", self.lambda_schedule,
                                                  SCHEDULES))
        if self.alphas is not None:
            a = self.alphas.tolist() if hasattr(self.alphas, "tolist") else self.alphas
            if isinstance(a, (str, bytes)) or not hasattr(a, "__iter__") or not list(a):
                raise ValueError(f"alphas must be null or a non-empty list of step sizes in "
                                 f"(0, 1], got {self.alphas!r}")
            a = sorted((check_float(f"alphas[{i}]", v, low=0.0, high=1.0, low_open=True)
                        for i, v in enumerate(a)), reverse=True)
            put(self, "alphas", tuple(a))
        put(self, "armijo", check_float("armijo", self.armijo, low=0.0, high=1.0,
                                        high_open=True))
        st = self.step_thresholds
        if isinstance(st, (str, bytes)) or not hasattr(st, "__len__") or len(st) != 2:
            raise ValueError(f"step_thresholds must be a pair (lo, hi), got {st!r}")
        lo = check_float("step_thresholds[0]", st[0], low=0.0, high=1.0)
        hi = check_float("step_thresholds[1]", st[1], low=0.0, high=1.0)
        if lo > hi:
            raise ValueError(f"step_thresholds must be (lo, hi) with lo <= hi, got {st!r}")
        put(self, "step_thresholds", (lo, hi))
        d = _DERIVATIVE_ALIASES.get(self.derivatives, self.derivatives) \
            if isinstance(self.derivatives, str) else self.derivatives
        put(self, "derivatives", check_choice("derivatives", d, DERIVATIVES))
        put(self, "fd_eps", check_float("fd_eps", self.fd_eps, low=0.0, low_open=True))
        put(self, "second_order", check_bool("second_order", self.second_order))
        put(self, "control_limits", check_choice("control_limits", self.control_limits,
                                                 LIMIT_MODES))
        put(self, "native", check_choice("native", self.native, ("auto", True, False)))


def register_configs() -> None:
    """Register ``algo/ilqr_settings`` (the defaults above plus ``name: ilqr``) with Hydra."""
    register("algo", "ilqr_settings", ILQRSettings, name="ilqr")
