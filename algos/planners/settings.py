"""Settings of the kinodynamic planners: every option's default, type and range, once.

:class:`RRTSettings` and :class:`SSTSettings` are the single source of the options of
:func:`gpslab.algos.planners.plan` (which builds one from its keyword arguments), of the Hydra
``init`` group (:func:`register_configs` registers ``init/rrt_settings`` and
``init/sst_settings``; ``configs/init/rrt.yaml`` and ``sst.yaml`` start from them and only
override) and of the docs (``docs/planners.md`` points here).

Light on purpose: this module imports only :mod:`gpslab.settings` (no OMPL, numba, torch,
numpy or scipy), because the Hydra configs import it when they load.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar, Literal

from gpslab.settings import Settings, check_bool, check_choice, check_float, check_int, register

__all__ = [
    "BACKENDS",
    "DEFAULTS",
    "PLANNERS",
    "SETTINGS",
    "PlannerSettings",
    "RRTSettings",
    "SSTSettings",
    "make_settings",
    "register_configs",
]

PLANNERS = ("rrt", "sst")
BACKENDS = ("auto", "ompl", "numpy")


def _tolist(value: Any) -> Any:
    """Arrays (anything with ``tolist``) as lists; other values unchanged."""
    return value.tolist() if hasattr(value, "tolist") else value


def _is_sequence(value: Any) -> bool:
    return isinstance(value, (list, tuple))


def _numbers(name: str, value: Any, *, low: float | None = None) -> tuple[float, ...]:
    """A non-empty sequence of finite numbers (>= ``low``) as a tuple of floats."""
    value = _tolist(value)
    if not _is_sequence(value) or not value:
        raise ValueError(f"{name} must be a non-empty list of numbers, got {value!r}")
    return tuple(check_float(f"{name}[{i}]", v, low=low) for i, v in enumerate(value))


@dataclasses.dataclass(frozen=True)
class PlannerSettings(Settings):
    """Options shared by RRT and SST; use :class:`RRTSettings` or :class:`SSTSettings`.

    Attributes
    ----------
    goal_tolerance : float > 0
        Radius of the goal region ``d(x, goal) <= goal_tolerance`` in the weighted L1 metric
        ``d(x, g) = sum_i w_i |x - g|_i`` (angle differences wrapped).
    goal_weights : list of n floats >= 0 (not all zero), or None
        Metric weights ``w``; None: ``2 pi / (high_i - low_i)`` per coordinate of the state
        box, which puts every coordinate in "radians of a full turn".
    max_iterations : int >= 1
        Tree extensions before the search stops: the deterministic budget.
    time_budget : float > 0
        Wall-clock cap in seconds; a safety net only (when it stops the search the plan
        depends on CPU speed).
    horizon : int >= 1 or None
        Pad (holding zero control, clipped into the limits) or truncate the plan to exactly
        this many steps; None: the planner's own length (the planner chooses N).
    goal_bias : float in [0, 1]
        Probability of sampling the goal state as the tree's target.
    min_duration, max_duration : int >= 1, min_duration <= max_duration
        Range (env steps, inclusive) of how long a sampled control is held.
    state_bounds : [low, high] with two lists of n finite numbers, or None
        The state box. None: ``sim.state_low``/``sim.state_high`` when the simulator has
        them, else ``[-pi, pi]`` for angles and ``+-physics.max_speed`` for the velocity of a
        2-state pendulum-like simulator; otherwise it must be given. Angle coordinates are
        always ``[-pi, pi)``.
    angle_dims : list of int >= 0, or None
        Coordinates that wrap to [-pi, pi); None: found by probing ``state_difference``.
    backend : "auto" | "ompl" | "numpy"
        ``auto``: OMPL for RRT, numpy for SST (OMPL's SST cannot be constructed from Python).
    stop_on_first : bool
        Stop at the first solution (RRT's default) or spend the whole budget improving it
        (SST's default).
    intermediate_states : bool or None
        Check the goal at every step of a motion rather than at its end only. None: True for
        the numpy backend (a motion stops where it enters the goal region), False for OMPL
        (where True also adds every intermediate state as a tree node, about 10x the nodes).
    batch_size : int >= 1
        numpy backend: extensions sampled against the same tree and propagated together by
        one batched ``step_state`` call per step.
    allow_approximate : bool
        Return the trajectory ending nearest the goal instead of raising ``PlanningError``
        when none reaches the goal region.
    """

    goal_tolerance: float = 0.1
    goal_weights: tuple[float, ...] | None = None
    max_iterations: int = 20_000
    time_budget: float = 30.0
    horizon: int | None = None
    goal_bias: float = 0.05
    min_duration: int = 1
    max_duration: int = 20
    state_bounds: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    angle_dims: tuple[int, ...] | None = None
    backend: Literal["auto", "ompl", "numpy"] = "auto"
    stop_on_first: bool = True
    intermediate_states: bool | None = None
    batch_size: int = 16
    allow_approximate: bool = False

    #: the planner these settings belong to ("rrt" | "sst"); set by the subclasses
    planner: ClassVar[str] = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.planner:
            raise TypeError("PlannerSettings is the shared base: use RRTSettings or SSTSettings")
        put = object.__setattr__
        positive = dict(low=0.0, low_open=True)
        put(self, "goal_tolerance", check_float("goal_tolerance", self.goal_tolerance, **positive))
        if self.goal_weights is not None:
            w = _numbers("goal_weights", self.goal_weights, low=0.0)
            if not any(v > 0 for v in w):
                raise ValueError(f"goal_weights must be >= 0 and not all zero, got {list(w)}")
            put(self, "goal_weights", w)
        put(self, "max_iterations", check_int("max_iterations", self.max_iterations, 1))
        put(self, "time_budget", check_float("time_budget", self.time_budget, **positive))
        put(self, "horizon", check_int("horizon", self.horizon, 1, optional=True))
        put(self, "goal_bias", check_float("goal_bias", self.goal_bias, low=0.0, high=1.0))
        put(self, "min_duration", check_int("min_duration", self.min_duration, 1))
        put(self, "max_duration", check_int("max_duration", self.max_duration, 1))
        if self.max_duration < self.min_duration:
            raise ValueError(f"max_duration ({self.max_duration}) must be >= min_duration "
                             f"({self.min_duration})")
        if self.state_bounds is not None:
            sb = _tolist(self.state_bounds)
            if not _is_sequence(sb) or len(sb) != 2:
                raise ValueError(f"state_bounds must be a pair [low, high] of lists, got {sb!r}")
            low = _numbers("state_bounds[0]", sb[0])
            high = _numbers("state_bounds[1]", sb[1])
            if len(low) != len(high):
                raise ValueError(f"state_bounds must have low and high of equal length, got "
                                 f"{len(low)} and {len(high)}")
            put(self, "state_bounds", (low, high))
        if self.angle_dims is not None:
            dims = _tolist(self.angle_dims)
            if not _is_sequence(dims):
                raise ValueError(f"angle_dims must be a list of coordinate indices, got {dims!r}")
            put(self, "angle_dims", tuple(check_int(f"angle_dims[{i}]", d, 0)
                                          for i, d in enumerate(dims)))
        self._check_backend()
        put(self, "stop_on_first", check_bool("stop_on_first", self.stop_on_first))
        if self.intermediate_states is not None:
            put(self, "intermediate_states",
                check_bool("intermediate_states", self.intermediate_states))
        put(self, "batch_size", check_int("batch_size", self.batch_size, 1))
        put(self, "allow_approximate", check_bool("allow_approximate", self.allow_approximate))

    def _check_backend(self) -> None:
        object.__setattr__(self, "backend", check_choice("backend", self.backend, BACKENDS))

    def resolved_backend(self) -> str:
        """The backend that runs: ``backend``, with "auto" resolved (OMPL for RRT, numpy for SST)."""
        if self.backend != "auto":
            return self.backend
        return "ompl" if self.planner == "rrt" else "numpy"


@dataclasses.dataclass(frozen=True)
class RRTSettings(PlannerSettings):
    """Options of kinodynamic RRT (thesis 3.5.3): the fields of :class:`PlannerSettings`.

    RRT stops at its first solution (``stop_on_first=True``); ``backend="auto"`` runs OMPL's
    ``ompl.control.RRT``, ``"numpy"`` the numpy tree planner.
    """

    planner: ClassVar[str] = "rrt"


@dataclasses.dataclass(frozen=True)
class SSTSettings(PlannerSettings):
    """Options of Stable Sparse-RRT (Li, Littlefield & Bekris 2016): those of
    :class:`PlannerSettings` plus the two SST radii.

    SST keeps improving the trajectory's duration until the budget is spent
    (``stop_on_first=False``). It runs on the numpy backend only: ``ompl.control.SST`` has no
    constructor in the OMPL 2.0.1 Python bindings.

    Attributes
    ----------
    selection_radius : float > 0 or None
        Best-near radius (metric units): a new extension starts from the cheapest active node
        within it. None: ``2 * goal_tolerance``.
    pruning_radius : float > 0 or None
        Witness radius (metric units): one representative node per witness ball. None:
        ``goal_tolerance / 2`` (with OMPL's own defaults, 0.2 and 0.1, the witness balls are
        as large as a 0.1 goal region and SST often never lands a representative inside it).
    """

    stop_on_first: bool = False
    selection_radius: float | None = None
    pruning_radius: float | None = None

    planner: ClassVar[str] = "sst"

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("selection_radius", "pruning_radius"):
            object.__setattr__(self, name, check_float(name, getattr(self, name), low=0.0,
                                                       low_open=True, optional=True))

    def _check_backend(self) -> None:
        if self.backend == "ompl":
            raise ValueError("backend='ompl' cannot run SST: ompl.control.SST has no constructor "
                             "in the OMPL 2.0.1 Python bindings; use backend='numpy' (what "
                             "'auto' picks)")
        object.__setattr__(self, "backend", check_choice("backend", self.backend,
                                                         ("auto", "numpy")))

    def resolved_radii(self) -> tuple[float, float]:
        """(selection_radius, pruning_radius) with the None defaults resolved."""
        tol = self.goal_tolerance
        sel = 2.0 * tol if self.selection_radius is None else self.selection_radius
        prune = 0.5 * tol if self.pruning_radius is None else self.pruning_radius
        return sel, prune


#: planner name -> its settings class
SETTINGS: Mapping[str, type[PlannerSettings]] = MappingProxyType(
    {"rrt": RRTSettings, "sst": SSTSettings})


def _shared_defaults() -> dict[str, Any]:
    rrt, sst = RRTSettings().to_dict(), SSTSettings().to_dict()
    return {k: v for k, v in sst.items() if k not in rrt or rrt[k] == v}


#: Read-only view, derived from the classes above, of the defaults that RRT and SST share plus
#: SST's radii (``stop_on_first`` differs, so it is left out). Kept for callers of the old
#: module-level dict; prefer ``RRTSettings()`` / ``SSTSettings()``.
DEFAULTS: Mapping[str, Any] = MappingProxyType(_shared_defaults())


def make_settings(planner: str, settings: PlannerSettings | Mapping[str, Any] | None = None,
                  **options: Any) -> PlannerSettings:
    """The settings of ``planner``: ``settings`` (an instance of its class, a mapping such as a
    Hydra node or a policy file's JSON, or None for the defaults) with ``options`` overriding.

    ``ValueError`` for an unknown planner, settings of the other planner, an unknown key (an
    SST-only key given to RRT says so) or a bad value (naming key and value).
    """
    if planner not in SETTINGS:
        raise ValueError(f"planner must be one of {list(PLANNERS)}, got {planner!r}")
    cls = SETTINGS[planner]
    if settings is None:
        values: dict[str, Any] = {}
    elif isinstance(settings, PlannerSettings):
        if not isinstance(settings, cls):
            raise ValueError(f"settings must be a {cls.__name__} for planner {planner!r}, got "
                             f"{type(settings).__name__}")
        values = settings.to_dict()
    elif isinstance(settings, Mapping):
        values = dict(settings)
    else:
        raise ValueError(f"settings must be a {cls.__name__}, a mapping or None, got "
                         f"{type(settings).__name__}")
    values.update(options)
    names = set(cls.field_names())
    for other, other_cls in SETTINGS.items():
        foreign = sorted(k for k in values if k not in names and k in other_cls.field_names())
        if foreign:
            what = (f"{foreign[0]} is an {other.upper()}-only option" if len(foreign) == 1
                    else f"{foreign} are {other.upper()}-only options")
            raise ValueError(f"{what}; {planner.upper()} does not use it (valid keys: "
                             f"{sorted(names)})")
    return cls.from_dict(values)


def register_configs() -> None:
    """Register ``init/rrt_settings`` and ``init/sst_settings`` with Hydra: each planner's
    defaults plus ``kind: <planner>``, the node ``configs/init/<planner>.yaml`` starts from."""
    for planner, cls in SETTINGS.items():
        register("init", f"{planner}_settings", cls, kind=planner)
