"""Settings of :class:`gpslab.algos.MPC`: every option's default, type and range, once.

Light on purpose (no numba, no mujoco): the Hydra configs import it to register the defaults
(``configs/algo/mpc.yaml`` starts from them) and policy files store an :class:`MPCSettings` as
JSON. The inner iLQR's options are :class:`gpslab.algos.ilqr_settings.ILQRSettings`'s, with
their defaults defined there; ``ilqr`` holds them, filled in from that class.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

from gpslab.algos.ilqr_settings import ILQRSettings
from gpslab.settings import Settings, check_bool, check_choice, check_float, check_int, register, schema

__all__ = ["MPCSettings", "TERMINAL_MODES", "register_configs"]

#: what the plan's last state is charged: the task cost's terminal term, the infinite-horizon
#: LQR cost-to-go of the running cost about ``goal``, or nothing
TERMINAL_MODES = ("cost", "lqr", "none")
#: ILQRSettings fields MPC sets itself (the inner iLQR's horizon is MPC's window; the iterations
#: and the cold-start controls are MPC options)
_OWN = ("horizon", "max_iter", "init_value")


def _ilqr_options(value: Any) -> dict[str, Any]:
    """The inner iLQR's options: ILQRSettings' defaults updated by ``value`` (checked there)."""
    if value is None:
        value = {}
    if not isinstance(value, dict) and hasattr(value, "items"):
        value = dict(value.items())  # an OmegaConf node
    if not isinstance(value, dict):
        raise ValueError(f"ilqr must be a mapping of ILQRSettings options, got {value!r}")
    own = sorted(k for k in value if k in _OWN)
    if own:
        raise ValueError(f"ilqr.{own[0]} is set by MPC itself (window, iterations_per_step / "
                         "first_iterations, init_value are MPC options)")
    full = ILQRSettings.from_dict(value, where="ilqr.").to_dict()
    return {k: v for k, v in full.items() if k not in _OWN}


@dataclasses.dataclass(frozen=True)
class MPCSettings(Settings):
    """Options of receding-horizon iLQR. All are keyword arguments of ``MPC``.

    Attributes
    ----------
    horizon : int >= 1 or None
        Episode length T in control steps, as for every algorithm (the env's ``horizon``
        follows it in the configs); it must equal the env's when the env has one. None: the
        env's. MPC plans ``window`` steps ahead at each of the T steps.
    window : int >= 1
        Planning window H in control steps (the plan covers ``H * dt`` seconds ahead; the inner
        iLQR's horizon).
    iterations_per_step : int >= 1
        iLQR iterations per control step after the first (on the shifted plan).
    first_iterations : int >= 1
        iLQR iterations at an episode's first step, from the ``init`` controls.
    warm_start : bool
        Start each step from the previous plan shifted by the steps elapsed (its last control
        repeated); False: from the ``init`` controls every step.
    init_value : float or list of m floats
        Controls of ``init="constant"`` (default: ILQRSettings' ``init_value``).
    terminal : "cost" | "lqr" | "none"
        The charge on the plan's last state: the task cost's terminal term; the LQR
        cost-to-go ``dx' P dx`` about ``goal`` (P from the infinite-horizon DARE of the running
        cost's quadratic model and the linearised dynamics there); or nothing.
    lqr_start : bool
        Also roll out the goal's LQR feedback law ``u = u_goal + K (x (-) goal)`` (clipped)
        from the current state at every step, and start the plan from its controls when its
        window cost is lower than that of the shifted plan (or the ``init`` controls): iLQR
        started from controls that let the system fall stays in that basin (measured in
        docs/own_env.md, "Full horizon or receding horizon?").
    goal : list of n floats or None
        Goal state of ``terminal="lqr"`` and ``lqr_start``; None: the simulator's ``goal``.
    goal_control : list of m floats or None
        Control that holds the goal (None: zeros).
    time_budget_ms : float > 0 or None
        Planning time per control step: no further iteration starts once it is spent (the
        step's first iteration always runs). None: no budget.
    ilqr : dict
        Options of the inner iLQR (any :class:`ILQRSettings` field except horizon, max_iter
        and init_value, which MPC sets from ``window``, its iteration counts and its
        ``init_value``); filled in from ILQRSettings' defaults, so the saved settings hold them.
    """

    horizon: int | None = None
    window: int = 50
    iterations_per_step: int = 2
    first_iterations: int = 20
    warm_start: bool = True
    init_value: float | tuple[float, ...] = ILQRSettings.init_value
    terminal: Literal["cost", "lqr", "none"] = "cost"
    lqr_start: bool = False
    goal: tuple[float, ...] | None = None
    goal_control: tuple[float, ...] | None = None
    time_budget_ms: float | None = None
    ilqr: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        put(self, "horizon", check_int("horizon", self.horizon, 1, optional=True))
        put(self, "window", check_int("window", self.window, 1))
        put(self, "iterations_per_step", check_int("iterations_per_step",
                                                   self.iterations_per_step, 1))
        put(self, "first_iterations", check_int("first_iterations", self.first_iterations, 1))
        put(self, "warm_start", check_bool("warm_start", self.warm_start))
        # init_value is checked exactly as ILQRSettings checks it
        put(self, "init_value", ILQRSettings(init_value=self.init_value).init_value)
        put(self, "terminal", check_choice("terminal", self.terminal, TERMINAL_MODES))
        put(self, "lqr_start", check_bool("lqr_start", self.lqr_start))
        for name in ("goal", "goal_control"):
            v = getattr(self, name)
            if v is None:
                continue
            v = v.tolist() if hasattr(v, "tolist") else v
            if isinstance(v, (str, bytes)) or not hasattr(v, "__iter__") or not list(v):
                raise ValueError(f"{name} must be null or a non-empty list of numbers, got {v!r}")
            put(self, name, tuple(check_float(f"{name}[{i}]", e) for i, e in enumerate(v)))
        put(self, "time_budget_ms", check_float("time_budget_ms", self.time_budget_ms, low=0.0,
                                                low_open=True, optional=True))
        put(self, "ilqr", _ilqr_options(self.ilqr))

    def ilqr_settings(self, max_iter: int) -> ILQRSettings:
        """The inner iLQR's settings for a step of ``max_iter`` iterations."""
        return ILQRSettings.from_dict(self.ilqr, horizon=self.window, max_iter=max_iter,
                                      init_value=self.init_value)


def register_configs() -> None:
    """Register ``algo/mpc_settings`` (the defaults above plus ``name: mpc``) with Hydra; its
    ``ilqr`` sub-node is typed by ILQRSettings' fields (less those MPC sets)."""
    inner = schema(ILQRSettings, class_name="MPCInnerILQRNode", exclude=_OWN)
    register("algo", "mpc_settings", MPCSettings, name="mpc", nested={"ilqr": inner})
