"""Physical and numerical parameters of the SUPERball model: :class:`SuperballParams`.

One frozen dataclass holds every physics parameter (SI units); :class:`~gpslab.envs.superball.
model.SuperballModel` builds the MuJoCo model from it. Defaults and the measurements behind the
contact and spin-damping choices are in ``docs/superball.md``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from gpslab.validation import check_positive

__all__ = ["SuperballParams", "as_params"]


@dataclass(frozen=True)
class SuperballParams:
    """Physical and numerical parameters of the SUPERball model (SI units).

    Defaults follow the published SUPERball v1 / NTRT models; see ``docs/superball.md``.

    Attributes
    ----------
    rod_length : m, end-cap to end-cap (cable attachment points on the rod axis).
    rod_radius : m, capsule radius (collision and inertia).
    rod_mass : kg per rod (uniform capsule).
    pair_spacing : m, distance between parallel rods; ``None`` means ``rod_length / 2``.
    active_stiffness, passive_stiffness : N/m.
    active_pretension, passive_pretension : N, tension at the ideal cable length; sets the
        nominal rest length ``r0 = l_ideal - pretension / stiffness``.
    cable_damping : N s/m, on every cable (acts only through the pull-only tension).
    max_tension : N, largest cable tension (actuator force limit).
    motor_speed : m/s, largest rest-length rate of an actuated cable.
    rest_length_range : (min, max) m, rest-length range of actuated cables.
    all_actuated : actuate all 24 cables (SUPERball v2) instead of the 12-cable belt.
    passive_cable : ``"actuator"`` (pull-only spring-damper, default) or ``"tendon"`` (dead-band
        tendon spring + tendon damping).
    friction : sliding friction coefficient, rod-ground and rod-rod.
    timestep : s, physics step.
    rod_collisions : rods collide with each other as well as with the ground.
    imu : add accelerometers (one per rod centre); costs a little physics time.
    contact_solref : (timeconst s, dampratio), MuJoCo ``solref`` of every rod contact
        (rod-ground and rod-rod), set on the rod and floor geoms. MuJoCo's default (0.02, 1)
        lets a loaded rod end sink about 1 cm while the robot moves; the default here is the
        stiffest MuJoCo allows without clamping at the default timestep (timeconst
        ``2 * timestep``); ``timeconst`` must be at least that.
    contact_solimp : (dmin, dmax, width m, midpoint, power), MuJoCo ``solimp`` of the same
        contacts: impedance ``dmin`` at zero penetration rising to ``dmax`` at ``width``.
    spin_damping : N m s/rad, viscous damping of each rod's spin about its own axis (and of
        nothing else): one bias-only actuator per rod on its free joint's body-z rotation.
        The cables attach on the rod axis, so nothing else resists that spin. A free spin
        decays with time constant ``I_axial / spin_damping`` (5.6 ms at the defaults). 0 leaves
        it free and adds no actuators.
    """

    rod_length: float = 1.684
    rod_radius: float = 0.031
    rod_mass: float = 3.5
    pair_spacing: float | None = None
    active_stiffness: float = 3150.0
    active_pretension: float = 126.0
    passive_stiffness: float = 1000.0
    passive_pretension: float = 40.0
    cable_damping: float = 50.0
    max_tension: float = 2500.0
    motor_speed: float = 0.25
    rest_length_range: tuple[float, float] = (0.6, 1.0)
    all_actuated: bool = False
    passive_cable: str = "actuator"
    friction: float = 1.0
    timestep: float = 0.002
    rod_collisions: bool = True
    imu: bool = True
    contact_solref: tuple[float, float] = (0.004, 1.0)
    contact_solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)
    spin_damping: float = 0.3

    def __post_init__(self):
        for name in ("all_actuated", "rod_collisions", "imu"):
            if hasattr(self, name) and not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        for name in ("rod_length", "rod_radius", "rod_mass", "active_stiffness",
                     "passive_stiffness", "max_tension", "motor_speed", "timestep"):
            check_positive(name, getattr(self, name))
        for name in ("active_pretension", "passive_pretension", "cable_damping", "friction",
                     "spin_damping"):
            check_positive(name, getattr(self, name), allow_zero=True)
        self._check_contact()
        if self.pair_spacing is not None:
            check_positive("pair_spacing", self.pair_spacing)
        lo, hi = (float(v) for v in self.rest_length_range)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo < hi):
            raise ValueError(f"rest_length_range must be (min, max) with 0 < min < max, "
                             f"got {self.rest_length_range!r}")
        object.__setattr__(self, "rest_length_range", (lo, hi))
        if self.passive_cable not in ("actuator", "tendon"):
            raise ValueError(
                f"passive_cable must be 'actuator' or 'tendon', got {self.passive_cable!r}")
        if 2 * self.rod_radius >= self.spacing:
            raise ValueError(f"rod_radius {self.rod_radius!r} too large for the pair spacing")
        if not lo <= self.active_rest_length <= hi:
            raise ValueError(
                f"rest_length_range {self.rest_length_range!r} must contain the nominal active "
                f"rest length {self.active_rest_length:.4f} m (set by active_pretension)")

    def _check_contact(self) -> None:
        try:
            ref = tuple(float(v) for v in self.contact_solref)
            imp = tuple(float(v) for v in self.contact_solimp)
        except (TypeError, ValueError):
            raise ValueError(f"contact_solref / contact_solimp must be tuples of numbers, got "
                             f"{self.contact_solref!r} / {self.contact_solimp!r}") from None
        if len(ref) != 2 or not all(np.isfinite(ref)) or ref[1] <= 0.0:
            raise ValueError(f"contact_solref must be (timeconst, dampratio) with dampratio > 0, "
                             f"got {self.contact_solref!r}")
        if ref[0] < 2.0 * self.timestep * (1.0 - 1e-9):  # MuJoCo would silently clamp it
            raise ValueError(f"contact_solref timeconst must be >= 2 * timestep = "
                             f"{2.0 * self.timestep:g} s, got {self.contact_solref!r}")
        dmin, dmax, width, mid, power = imp if len(imp) == 5 else (np.nan,) * 5
        if not (0.0 < dmin <= dmax < 1.0 and width > 0.0 and 0.0 < mid < 1.0 and power >= 1.0):
            raise ValueError(f"contact_solimp must be (dmin, dmax, width, midpoint, power) with "
                             f"0 < dmin <= dmax < 1, width > 0, 0 < midpoint < 1, power >= 1, "
                             f"got {self.contact_solimp!r}")
        object.__setattr__(self, "contact_solref", ref)
        object.__setattr__(self, "contact_solimp", imp)

    @property
    def spacing(self) -> float:
        """m, distance between parallel rods."""
        return self.rod_length / 2 if self.pair_spacing is None else float(self.pair_spacing)

    @property
    def ideal_cable_length(self) -> float:
        """m, cable length in the ideal geometry (all cables equal)."""
        L, s = self.rod_length, self.spacing
        return float(np.sqrt((L / 2 - s / 2) ** 2 + (L / 2) ** 2 + (s / 2) ** 2))

    @property
    def active_rest_length(self) -> float:
        """m, nominal rest length of an actuated cable."""
        return self.ideal_cable_length - self.active_pretension / self.active_stiffness

    @property
    def passive_rest_length(self) -> float:
        """m, rest length of a passive cable."""
        return self.ideal_cable_length - self.passive_pretension / self.passive_stiffness

    def replace(self, **changes) -> SuperballParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


def as_params(params) -> SuperballParams:
    """``params`` (None, a SuperballParams or a mapping of its fields) as SuperballParams;
    ValueError naming an unknown or bad field as ``params.<field>``."""
    if params is None:
        return SuperballParams()
    if isinstance(params, SuperballParams):
        return params
    if isinstance(params, Mapping):
        fields = set(SuperballParams.__dataclass_fields__)
        unknown = sorted(set(params) - fields)
        if unknown:
            raise ValueError(f"params has unknown field(s) {unknown}; known: {sorted(fields)}")
        kw = dict(params)
        if "rest_length_range" in kw:
            r = kw["rest_length_range"]
            try:
                if isinstance(r, (str, bytes)):
                    raise TypeError
                kw["rest_length_range"] = tuple(float(v) for v in r)
            except (TypeError, ValueError):
                raise ValueError(f"params.rest_length_range must be (min, max) in m, got "
                                 f"{r!r}") from None
        try:
            return SuperballParams(**kw)
        except (TypeError, ValueError) as exc:  # the field's own message, as params.<field>
            msg = str(exc)
            raise ValueError(f"params.{msg}" if msg.split(" ")[0] in fields else
                             f"params: {msg}") from None
    raise TypeError(f"params must be a SuperballParams or a mapping, got {type(params).__name__}")
