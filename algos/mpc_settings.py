"""Settings of :class:`gpslab.algos.MPC`: every option's default, type and range, once.

Light on purpose (no numba, no mujoco): the Hydra configs import it to register the defaults
(``configs/algo/mpc.yaml`` starts from them) and policy files store an :class:`MPCSettings` as
JSON. The inner iLQR's options are :class:`gpslab.algos.ilqr_settings.ILQRSettings`'s, with
their defaults defined there; ``ilqr`` holds them, filled in from that class. The sampling
planner's options are :class:`SamplingSettings`'s, held the same way in ``sampling``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

from gpslab.algos.ilqr_settings import ILQRSettings
from gpslab.settings import Settings, check_bool, check_choice, check_float, check_int, register, schema

__all__ = ["INTERPOLATIONS", "MPCSettings", "PLANNERS", "SAMPLING_METHODS", "SamplingSettings",
           "TERMINAL_MODES", "register_configs"]

#: what the plan's last state is charged: the task cost's terminal term, the infinite-horizon
#: LQR cost-to-go of the running cost about ``goal``, or nothing
TERMINAL_MODES = ("cost", "lqr", "none")
#: the planners of one control step: the inner iLQR restarted on the shifted plan, or the
#: derivative-free sampling planner (:mod:`gpslab.algos.sampling_planner`)
PLANNERS = ("ilqr", "sampling")
#: how the sampling planner updates its nominal plan from the scored candidates
SAMPLING_METHODS = ("predictive", "cem", "mppi")
#: how the sampling planner's knots become one control per step
INTERPOLATIONS = ("zero", "linear", "cubic")
#: ILQRSettings fields MPC sets itself (the inner iLQR's horizon is MPC's window; the iterations
#: and the cold-start controls are MPC options)
_OWN = ("horizon", "max_iter", "init_value")


def _mapping(name: str, value: Any, cls: type) -> dict[str, Any]:
    """A sub-node's options as a dict (None: none; an OmegaConf node: its items)."""
    if value is None:
        return {}
    if not isinstance(value, dict) and hasattr(value, "items"):
        value = dict(value.items())  # an OmegaConf node
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be a mapping of {cls.__name__} options, got {value!r}")
    return value


def _ilqr_options(value: Any) -> dict[str, Any]:
    """The inner iLQR's options: ILQRSettings' defaults updated by ``value`` (checked there)."""
    value = _mapping("ilqr", value, ILQRSettings)
    own = sorted(k for k in value if k in _OWN)
    if own:
        raise ValueError(f"ilqr.{own[0]} is set by MPC itself (window, iterations_per_step / "
                         "first_iterations, init_value are MPC options)")
    full = ILQRSettings.from_dict(value, where="ilqr.").to_dict()
    return {k: v for k, v in full.items() if k not in _OWN}


@dataclasses.dataclass(frozen=True)
class SamplingSettings(Settings):
    """Options of the sampling planner (``MPC(planner="sampling", sampling={...})``).

    Each round scores ``samples`` candidate plans (the nominal plan and ``samples - 1`` noisy
    copies of its knots) by one batched rollout of the window, then updates the nominal by
    ``method``. Why the defaults: below, per field (the trials: closed loops on
    InvertedPendulum-v5 through its registered adapter, one round per step, seeds 2000-2002).

    Attributes
    ----------
    method : "predictive" | "cem" | "mppi"
        ``predictive`` (default: MJPC's predictive sampling) keeps the best candidate; the
        nominal is a candidate, so a round never makes the plan worse. ``cem``: the mean and
        standard deviation of the ``elites`` best (cross-entropy method); ``mppi``: the average
        of the candidates weighted by ``exp(-(J - J_min) / (temperature * (J_max - J_min)))``.
    samples : int >= 1
        Candidates per round, the nominal included (one sample: the nominal alone). 32: with a
        window of 10 and 3 linear knots, 32 held the pole for 200 steps from 3 of 3 starts, 16
        from 2 of 3.
    noise : float >= 0
        Standard deviation of the Gaussian noise on the knots, as a fraction of each control's
        range ``high - low`` where both limits are finite, in control units otherwise. 0.05 is
        MJPC's default (0.1 on a [-1, 1] actuator); 0.1 dropped the pole after 18 and 50 steps
        where 0.05 held it for 200 and 52 (16 samples, 5 knots, window 15, two starts).
    knots : int >= 1
        Knots of the control spline, evenly spread over the window (at most one per step: a
        window shorter than ``knots`` has a knot at every step). Fewer knots: smoother plans
        in a smaller search space (``knots * m`` numbers).
    interpolation : "zero" | "linear" | "cubic"
        Controls between knots: held, linear, or cubic Hermite with finite-difference slopes
        (MJPC's three; cubic is MJPC's default).
    elites : int >= 1
        Candidates the ``cem`` mean and deviation are taken over (at most ``samples``; checked
        for ``cem`` only). 8: a quarter of the default samples.
    min_noise : float >= 0
        ``cem``'s floor on the deviation, as a fraction of the range like ``noise`` (a fifth of
        the default noise): keeps it exploring after the elites agree.
    temperature : float > 0
        ``mppi``'s temperature relative to the round's cost spread: small values approach
        ``predictive``, large ones the plain average. 0.1: the worst candidate weighs
        ``exp(-10)`` of the best.
    check_average : bool
        ``cem`` / ``mppi``: roll the final average out once more (one row) and plan the round's
        best candidate instead where that is cheaper (an average of two good plans can be a bad
        one). False: plan the average unchecked, as published MPPI does, which saves that
        one-row rollout (it runs on one thread while the candidates share the pool: on dm_control
        cartpole with 6 samples it was a seventh of the transitions and about a quarter of the
        planning time); the plan's states and cost are then the best candidate's.
    """

    method: Literal["predictive", "cem", "mppi"] = "predictive"
    samples: int = 32
    noise: float = 0.05
    knots: int = 5
    interpolation: Literal["zero", "linear", "cubic"] = "cubic"
    elites: int = 8
    min_noise: float = 0.01
    temperature: float = 0.1
    check_average: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        put(self, "method", check_choice("method", self.method, SAMPLING_METHODS))
        put(self, "samples", check_int("samples", self.samples, 1))
        put(self, "noise", check_float("noise", self.noise, low=0.0))
        put(self, "knots", check_int("knots", self.knots, 1))
        put(self, "interpolation", check_choice("interpolation", self.interpolation,
                                                INTERPOLATIONS))
        put(self, "elites", check_int("elites", self.elites, 1))
        if self.method == "cem" and self.elites > self.samples:
            raise ValueError(f"elites must be at most samples ({self.samples}) with method "
                             f"'cem', got {self.elites!r}")
        put(self, "min_noise", check_float("min_noise", self.min_noise, low=0.0))
        put(self, "check_average", check_bool("check_average", self.check_average))
        put(self, "temperature", check_float("temperature", self.temperature, low=0.0,
                                             low_open=True))


def _sampling_options(value: Any) -> dict[str, Any]:
    """The sampling planner's options: SamplingSettings' defaults updated by ``value``."""
    value = _mapping("sampling", value, SamplingSettings)
    return SamplingSettings.from_dict(value, where="sampling.").to_dict()


@dataclasses.dataclass(frozen=True)
class MPCSettings(Settings):
    """Options of MPC (receding-horizon planning). All are keyword arguments of ``MPC``.

    Attributes
    ----------
    horizon : int >= 1 or None
        Episode length T in control steps, as for every algorithm (the env's ``horizon``
        follows it in the configs); it must equal the env's when the env has one. None: the
        env's. MPC plans ``window`` steps ahead at each of the T steps.
    window : int >= 1
        Planning window H in control steps (the plan covers ``H * dt`` seconds ahead; the inner
        iLQR's horizon).
    planner : "ilqr" | "sampling"
        What plans each control step: the inner iLQR restarted on the shifted plan (needs
        state differences and derivatives), or the derivative-free sampling planner (options
        in ``sampling``; contact, free joints and non-smooth costs are fine).
    iterations_per_step : int >= 1
        Planner iterations per control step after the first (on the shifted plan): iLQR
        iterations, or the sampling planner's rounds.
    first_iterations : int >= 1
        Planner iterations at an episode's first step, from the ``init`` controls.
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
        step's first iteration always runs; either planner). None: no budget.
    ilqr : dict
        Options of the inner iLQR (any :class:`ILQRSettings` field except horizon, max_iter
        and init_value, which MPC sets from ``window``, its iteration counts and its
        ``init_value``); filled in from ILQRSettings' defaults, so the saved settings hold them.
    sampling : dict
        Options of the sampling planner (:class:`SamplingSettings`' fields), filled in from
        its defaults likewise.
    """

    horizon: int | None = None
    window: int = 50
    planner: Literal["ilqr", "sampling"] = "ilqr"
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
    sampling: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        put(self, "horizon", check_int("horizon", self.horizon, 1, optional=True))
        put(self, "window", check_int("window", self.window, 1))
        put(self, "planner", check_choice("planner", self.planner, PLANNERS))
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
        put(self, "sampling", _sampling_options(self.sampling))

    def ilqr_settings(self, max_iter: int) -> ILQRSettings:
        """The inner iLQR's settings for a step of ``max_iter`` iterations."""
        return ILQRSettings.from_dict(self.ilqr, horizon=self.window, max_iter=max_iter,
                                      init_value=self.init_value)

    def sampling_settings(self) -> SamplingSettings:
        """The sampling planner's settings."""
        return SamplingSettings.from_dict(self.sampling)


def register_configs() -> None:
    """Register ``algo/mpc_settings`` (the defaults above plus ``name: mpc``) with Hydra; its
    ``ilqr`` sub-node is typed by ILQRSettings' fields (less those MPC sets), its ``sampling``
    sub-node by SamplingSettings'."""
    inner = schema(ILQRSettings, class_name="MPCInnerILQRNode", exclude=_OWN)
    sampling = schema(SamplingSettings, class_name="MPCSamplingNode")
    register("algo", "mpc_settings", MPCSettings, name="mpc",
             nested={"ilqr": inner, "sampling": sampling})
