"""Domain randomisation of the SUPERball model: :class:`ModelRandomization` and
:func:`apply_model_factors`.

A randomisation is a set of ranges of *multiplicative factors* on the nominal parameters
(:class:`~gpslab.envs.superball.params.SuperballParams`); ``(1.0, 1.0)`` leaves a parameter
alone. :meth:`ModelRandomization.draw` draws one factor per parameter (uniform in its range) and
:func:`apply_model_factors` writes a draw into a live env's compiled ``MjModel`` *in place*,
without recompiling: the env's ``mujoco.rollout`` thread pool, its scratch ``MjData`` and its
renderer share ``env.model``, so every simulator method sees the drawn model at once.
``SuperballEnv(randomize=...)`` draws and applies a new model at every ``reset``.

What each factor changes:

- ``rod_mass``: every rod's ``body_mass`` and ``body_inertia`` together (uniform capsules: the
  inertia is proportional to the mass), then ``mj_setConst`` (the inverse weights the contact
  solver scales its softness with, subtree masses, ``actuator_acc0``, ``dof_M0``) and the
  solver's ``stat.meanmass`` / ``stat.meaninertia``, as a recompiled model would have them.
- ``active_stiffness``, ``passive_stiffness``: the spring constant of the actuated and of the
  passive cables (actuator gain and bias; tendon stiffness for ``passive_cable="tendon"``) at
  *unchanged rest lengths*, so the cable tensions scale with it. Two fields, not one: on
  SUPERball the actuated and the passive cables are different springs with independent
  uncertainty, and their ratio sets the robot's equilibrium shape and how far one contraction
  tips it, which one common factor would never vary.
- ``pretension``: the stretch of every cable at the ideal geometry, ``l_ideal - r``, so the
  nominal rest lengths ``r`` of both kinds of cable change (the passive cables' fixed rest
  length, the actuated cables' nominal motor position ``env.nominal_rest`` and the motor
  positions the resets start from). An actuated cable's nominal rest length is kept inside
  ``rest_length_range`` (the motors cannot pay out more): below a factor of about 0.78 at the
  defaults the actuated cables stop slackening further while the passive ones still do.
- ``motor_speed``: the actuated cables' ``ctrlrange``, ``env.params.motor_speed`` (read by the
  motor model of ``step`` and the simulator methods and by :class:`ScriptedGait`), and in
  ``action_mode="velocity"`` the action bounds ``env.action_low`` / ``env.action_high`` (an
  action of 1 is the drawn motor's full speed).
- ``friction``: the sliding friction of the rods and the floor (MuJoCo takes the larger of the
  two, so contacts get the factor).
- ``sensor_noise``: only drawn and reported (``env.model_factors``, ``info["model_factors"]``),
  for the sensor model (a factor on the noise levels of ``obs="robot"``).

``env.params`` becomes the nominal parameters with the factors applied (:func:`randomized_params`),
so it always describes the model being simulated (the drawn tensions at the ideal geometry are
``active_pretension`` / ``passive_pretension``). Left nominal on purpose: ``env.sb`` (the model
builder: its spec and MJCF export are the nominal model), the task cost (``u_ref``, ``u_span``:
the reward is the same function of state and control for every draw, so returns compare across
models) and the cached resting poses ``qpos``: with another pretension, stiffness or mass
the nominal pose is off the drawn model's equilibrium, and the robot settles into it at the
start of the episode (measured at the training ranges widened 1.5x, holding the draw's nominal
motor positions: rod centres move up to about 2 cm, at up to about 0.2 m/s in the first 0.3 s,
under 0.03 m/s after 2 s, and the robot stays on its face). That transient is far smaller
than one rolling step, so we accept it rather than settle 8 poses (40 s of physics) per reset.

Objects that copy these values when they are made keep the ones of that moment: a
:class:`ScriptedGait` copies ``env.nominal_rest`` (build it after ``reset``); the env's own
task cost keeps the nominal ones by design (above).

Reversible bit for bit: the nominal values are stored once per env (on the first call) and every
draw is computed from them, so factors of 1 (``apply_model_factors(env, {})``) restore the
compiled nominal model exactly.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import mujoco
import numpy as np

from gpslab.envs.superball.params import SuperballParams

__all__ = ["FACTOR_NAMES", "ModelRandomization", "apply_model_factors", "randomized_params"]

FACTOR_NAMES = ("rod_mass", "active_stiffness", "passive_stiffness", "pretension",
                "motor_speed", "friction", "sensor_noise")
"""The randomised parameters, in the order of :meth:`ModelRandomization.draw`'s uniforms."""

_MARGIN = 1e-9  # relative: a clipped actuated rest length stays strictly inside the motor range


def _range(name: str, value) -> tuple[float, float]:
    """``value`` as a (low, high) pair of finite positive floats with low <= high."""
    bad = ValueError(f"{name} must be a (low, high) pair of finite factors with "
                     f"0 < low <= high, got {value!r}")
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
        raise bad
    if len(value) != 2 or any(isinstance(v, bool) for v in value):
        raise bad
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise bad from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo <= hi):
        raise bad
    return lo, hi


@dataclass(frozen=True)
class ModelRandomization:
    """Ranges ``(low, high)`` of multiplicative factors on the nominal SUPERball parameters.

    Every field defaults to ``(1.0, 1.0)`` (off); each must be a pair of finite numbers with
    ``0 < low <= high``. See the module docstring for what each factor changes in the model.

    Attributes
    ----------
    rod_mass : rod mass and inertia.
    active_stiffness, passive_stiffness : spring constants (N/m) of the actuated / passive
        cables, rest lengths unchanged.
    pretension : every cable's stretch at the ideal geometry (sets the nominal rest lengths).
    motor_speed : the motors' largest rest-length rate (m/s).
    friction : sliding friction of rods and floor.
    sensor_noise : the sensor noise levels (drawn and reported only; for the sensor model).
    """

    rod_mass: tuple[float, float] = (1.0, 1.0)
    active_stiffness: tuple[float, float] = (1.0, 1.0)
    passive_stiffness: tuple[float, float] = (1.0, 1.0)
    pretension: tuple[float, float] = (1.0, 1.0)
    motor_speed: tuple[float, float] = (1.0, 1.0)
    friction: tuple[float, float] = (1.0, 1.0)
    sensor_noise: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self):
        for name in FACTOR_NAMES:
            object.__setattr__(self, name, _range(name, getattr(self, name)))

    @classmethod
    def from_value(cls, value, name: str = "randomize") -> ModelRandomization | None:
        """``None`` (no randomisation) -> None; an instance -> itself; a mapping of some of the
        fields to (low, high) pairs -> an instance (the others off). Unknown keys and bad ranges
        raise ``ValueError`` naming them as ``<name>.<field>``."""
        if value is None or isinstance(value, cls):
            return value
        if not isinstance(value, Mapping):
            raise TypeError(f"{name} must be None, a ModelRandomization or a mapping of "
                            f"{list(FACTOR_NAMES)} to (low, high) factors, got "
                            f"{type(value).__name__}")
        unknown = sorted(str(k) for k in value if k not in FACTOR_NAMES)
        if unknown:
            raise ValueError(f"{name} has unknown key(s) {unknown}; known: {list(FACTOR_NAMES)}")
        try:
            return cls(**dict(value))
        except ValueError as exc:
            raise ValueError(f"{name}.{exc}") from None

    def scaled(self, factor: float) -> ModelRandomization:
        """The ranges widened (``factor`` > 1) or narrowed about 1: each bound's distance from 1
        times ``factor``, e.g. ``(0.9, 1.1).scaled(1.5) = (0.85, 1.15)`` and ``(0.6, 1.5) ->
        (0.4, 1.75)``. For evaluating beyond the ranges a policy was trained on. ``factor`` must
        be finite and >= 0 (0 turns everything off); a low bound pushed to <= 0 raises."""
        try:
            k = float(factor)
        except (TypeError, ValueError):
            raise ValueError(f"factor must be a finite number >= 0, got {factor!r}") from None
        if isinstance(factor, bool) or not (np.isfinite(k) and k >= 0.0):
            raise ValueError(f"factor must be a finite number >= 0, got {factor!r}")
        out = {}
        for name in FACTOR_NAMES:
            lo, hi = getattr(self, name)
            new = (1.0 - k * (1.0 - lo), 1.0 + k * (hi - 1.0))
            if new[0] <= 0.0:
                raise ValueError(f"scaled({factor!r}) makes {name}'s low factor {new[0]:.4g} "
                                 f"<= 0 (range {(lo, hi)}); use a smaller factor")
            out[name] = new
        return ModelRandomization(**out)

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        """One factor per field (uniform in its range), ``{name: factor}`` in FACTOR_NAMES order.

        Always consumes the same ``len(FACTOR_NAMES)`` uniforms of ``rng``, whichever ranges are
        on, so for one seed a wider range (:meth:`scaled`) gives the same model further from
        nominal, and an off field gives exactly 1.0."""
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        u = rng.random(len(FACTOR_NAMES))
        out = {}
        for name, ui in zip(FACTOR_NAMES, u):
            lo, hi = getattr(self, name)
            out[name] = float(lo + (hi - lo) * ui)
        return out

    def as_dict(self) -> dict[str, tuple[float, float]]:
        """``{field: (low, high)}`` (e.g. for logs and configs)."""
        return {name: getattr(self, name) for name in FACTOR_NAMES}


def _factors(factors: Mapping[str, float]) -> dict[str, float]:
    """All FACTOR_NAMES from a mapping of some of them (the rest 1.0), checked."""
    if not isinstance(factors, Mapping):
        raise TypeError(f"factors must be a mapping of {list(FACTOR_NAMES)} to numbers, got "
                        f"{type(factors).__name__}")
    unknown = sorted(str(k) for k in factors if k not in FACTOR_NAMES)
    if unknown:
        raise ValueError(f"factors has unknown key(s) {unknown}; known: {list(FACTOR_NAMES)}")
    out = {}
    for name in FACTOR_NAMES:
        v = factors.get(name, 1.0)
        try:
            f = float(v)
        except (TypeError, ValueError):
            f = np.nan
        if isinstance(v, bool) or not (np.isfinite(f) and f > 0.0):
            raise ValueError(f"factors.{name} must be a finite number > 0, got {v!r}")
        out[name] = f
    return out


def randomized_params(params: SuperballParams, factors: Mapping[str, float]) -> SuperballParams:
    """The parameters of the model :func:`apply_model_factors` makes from ``params``: a copy with
    ``rod_mass``, the stiffnesses, ``motor_speed`` and ``friction`` times their factors and each
    pretension (tension at the ideal geometry, N) times its stiffness factor and the pretension
    factor, the actuated cables' factor clipped so that their rest length stays inside
    ``rest_length_range``. ``factors``: a mapping of some of :data:`FACTOR_NAMES` (others 1)."""
    f = _factors(factors)
    p = params
    sa, sp, q = f["active_stiffness"], f["passive_stiffness"], f["pretension"]
    stretch = p.active_pretension / p.active_stiffness  # m, nominal l_ideal - r of an actuated cable
    if stretch > 0.0:  # keep l_ideal - q * stretch inside the motor range
        lo, hi = p.rest_length_range
        l0 = p.ideal_cable_length
        q_min, q_max = (l0 - hi) / stretch, (l0 - lo) / stretch
        if q < q_min:
            q = q_min * (1.0 + _MARGIN)
        elif q > q_max:
            q = q_max * (1.0 - _MARGIN)
    return p.replace(rod_mass=p.rod_mass * f["rod_mass"],
                     active_stiffness=p.active_stiffness * sa,
                     passive_stiffness=p.passive_stiffness * sp,
                     active_pretension=p.active_pretension * (sa * q),
                     passive_pretension=p.passive_pretension * (sp * f["pretension"]),
                     motor_speed=p.motor_speed * f["motor_speed"],
                     friction=p.friction * f["friction"])


@dataclass(frozen=True)
class _Nominal:
    """What :func:`apply_model_factors` overwrites, as the env was before its first call."""

    params: SuperballParams
    body_mass: np.ndarray      # (6,) kg, the rods
    body_inertia: np.ndarray   # (6, 3) kg m^2
    meanmass: float
    meaninertia: float
    nominal_rest: np.ndarray   # (m,) m
    rest_act: np.ndarray       # (8, na) m
    scratch: mujoco.MjData     # for mj_setConst


def _nominal(env) -> _Nominal:
    nom = getattr(env, "_nominal_model", None)
    if nom is None:
        m, rods = env.model, env.sb.rod_body
        nom = _Nominal(env.params, m.body_mass[rods].copy(), m.body_inertia[rods].copy(),
                       float(m.stat.meanmass), float(m.stat.meaninertia),
                       env.nominal_rest.copy(), env._rest_act.copy(), mujoco.MjData(m))
        env._nominal_model = nom
    return nom


def apply_model_factors(env, factors: Mapping[str, float]) -> dict[str, float]:
    """Write the factors ``{name: factor}`` (some of :data:`FACTOR_NAMES`; the others 1) into
    ``env``'s model in place, relative to its nominal model; returns all the factors.

    ``env`` is a :class:`~gpslab.envs.superball.SuperballEnv` (or a wrapper of one). Changes
    ``env.model`` (see the module docstring), ``env.params``, ``env.nominal_rest``, the motor
    positions resets start from and, in velocity mode, ``env.action_low`` / ``action_high``;
    sets ``env.model_factors``. ``apply_model_factors(env, {})`` restores the nominal model bit
    for bit. Takes effect from the next physics step; call it before setting a state (``reset``
    does).
    """
    env = getattr(env, "unwrapped", env)
    f = _factors(factors)
    nom = _nominal(env)
    p = randomized_params(nom.params, f)
    m, sb = env.model, env.sb

    rods, fm = sb.rod_body, f["rod_mass"]
    m.body_mass[rods] = nom.body_mass * fm
    m.body_inertia[rods] = nom.body_inertia * fm
    mujoco.mj_setConst(m, nom.scratch)  # invweight0, subtreemass, acc0, M0 from the new masses
    m.stat.meanmass = nom.meanmass * fm  # the compiler's statistics (solver scaling)
    m.stat.meaninertia = nom.meaninertia * fm

    # cables: the same expressions as SuperballModel's defaults classes, from the drawn params
    for k in range(24):
        a = sb.cable_actuator[k]
        if sb.cable_actuated[k]:
            m.actuator_gainprm[a, 0] = p.active_stiffness
            m.actuator_biasprm[a, 1] = -p.active_stiffness
            m.actuator_ctrlrange[a] = [-p.motor_speed, p.motor_speed]
        elif a >= 0:
            m.actuator_biasprm[a, 0] = p.passive_stiffness * p.passive_rest_length
            m.actuator_biasprm[a, 1] = -p.passive_stiffness
        else:  # passive_cable="tendon": a dead-band tendon spring
            t = sb.cable_tendon[k]
            m.tendon_stiffness[t] = p.passive_stiffness
            m.tendon_lengthspring[t, 1] = p.passive_rest_length

    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    m.geom_friction[np.append(sb.rod_geom, floor), 0] = p.friction

    # the env's own copies; new arrays, so the task cost (which holds the nominal ones) stays
    rest = np.full(env.n_active, p.active_rest_length)
    env.params = p
    env.nominal_rest = rest
    env._rest_act = nom.rest_act + (rest - nom.nominal_rest)  # + 0.0 exactly when unchanged
    if env.action_mode == "velocity":
        env.action_low = np.full(env.n_active, -p.motor_speed)
        env.action_high = np.full(env.n_active, p.motor_speed)
    env.model_factors = dict(f)
    return dict(f)
