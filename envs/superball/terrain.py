"""Rough ground for SUPERball: random bumps and a slope, as a pure height function.

:class:`Ground` describes the terrain (all lengths in m, angles as named); :func:`height` gives
its height (m) at world points. :class:`~gpslab.envs.superball.model.SuperballModel` turns a
non-flat ground into a MuJoCo height field sampled from :func:`height` (the flat default stays
the plane it always was), and tests compare the compiled height field against the same function.

The terrain is flat (z = 0) on a disc of radius ``flat_radius`` around the origin, where the
robot starts from resting poses settled on flat ground, and blends smoothly (over
:data:`BLEND_WIDTH`) into the rough ground outside it:

- **bumps**: one bump per cell of a ``bump_width`` grid, at a uniformly random position in its
  cell with a peak height uniform in ``[bumps / 2, bumps]``: a Gaussian of standard deviation
  ``bump_width / 4``, lowered by its value at ``bump_width`` from the centre and clipped there
  (compact support; ``bump_width`` across at 13 % of the peak); where bumps overlap
  the ground follows the highest one (the maximum, not the sum), so the ground height lies in
  ``[0, bumps]``. The draw depends only on ``seed`` and the grid (``bump_width``, ``size``).
- **slope**: an incline of ``slope_deg`` rising along ``slope_direction``. To keep the start
  flat the ramp is a plateau strip ``|s| <= flat_radius`` (``s`` the distance along
  ``slope_direction``) joined, with a grade rising smoothly over :data:`BLEND_WIDTH`, to planes of
  the full grade on both sides: ``z = tan(slope) * (s - flat_radius - BLEND_WIDTH / 2)`` far
  ahead, and the mirror image (``z < 0`` for a positive slope) far behind.

Example::

    g = Ground(bumps=0.05, seed=3)            # 5 cm bumps outside a 2 m flat start disc
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", ground={"slope_deg": 5.0})
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["BLEND_WIDTH", "MAX_SLOPE_DEG", "Ground", "height"]

BLEND_WIDTH = 1.0
"""m, width of the ring (bumps) and strips (slope) over which the flat start blends into the
rough ground."""

MAX_SLOPE_DEG = 20.0
"""deg, steepest slope accepted (the robot's rolling and MuJoCo's height-field contacts are
only meant for gentle terrain)."""

_MAX_POINTS = 4_000_000  # height-field samples (2000 x 2000): beyond this memory and compile suffer


def _real(name: str, value, *, low: float | None = None, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"ground.{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"ground.{name} must be finite, got {value!r}")
    if positive and v <= 0:
        raise ValueError(f"ground.{name} must be > 0, got {value!r}")
    if low is not None and v < low:
        raise ValueError(f"ground.{name} must be >= {low}, got {value!r}")
    return v


@dataclass(frozen=True)
class Ground:
    """The terrain under SUPERball (see the module docstring for the shapes).

    Attributes
    ----------
    bumps : m, peak height of the random bumps (>= 0; 0 = no bumps, the default).
    bump_width : m, typical bump diameter (> 0, default 0.5): the bump grid's spacing, four
        standard deviations of a bump.
    slope_deg : deg, inclination of the ground (default 0, at most ``MAX_SLOPE_DEG`` either way);
        positive rises along ``slope_direction``, negative falls.
    slope_direction : rad, the horizontal direction in which the ground rises (0 = +x, pi/2 = +y).
    flat_radius : m, radius of the flat disc (z = 0) around the origin where the robot starts
        (>= 0, default 2.0); the rough ground blends in over the next ``BLEND_WIDTH``.
    size : m, half-extent of the square terrain ``[-size, size]^2`` (> 0, default 30); beyond it
        there is no ground when the ground is not flat.
    resolution : m per height-field cell (> 0, default 0.1; the grid has
        ``round(2 size / resolution) + 1`` samples a side, at most 2000); at most
        ``bump_width / 2`` when there are bumps, so that the cells resolve them.
    seed : int, the bumps' random draw (default 0).
    """

    bumps: float = 0.0
    bump_width: float = 0.5
    slope_deg: float = 0.0
    slope_direction: float = 0.0
    flat_radius: float = 2.0
    size: float = 30.0
    resolution: float = 0.1
    seed: int = 0

    def __post_init__(self):
        set_ = object.__setattr__  # frozen: store the checked, normalised values
        set_(self, "bumps", _real("bumps", self.bumps, low=0.0))
        set_(self, "bump_width", _real("bump_width", self.bump_width, positive=True))
        s = _real("slope_deg", self.slope_deg)
        if abs(s) > MAX_SLOPE_DEG:
            raise ValueError(f"ground.slope_deg must lie in [-{MAX_SLOPE_DEG}, {MAX_SLOPE_DEG}] "
                             f"deg, got {self.slope_deg!r}")
        set_(self, "slope_deg", s)
        set_(self, "slope_direction", _real("slope_direction", self.slope_direction))
        set_(self, "flat_radius", _real("flat_radius", self.flat_radius, low=0.0))
        set_(self, "size", _real("size", self.size, positive=True))
        set_(self, "resolution", _real("resolution", self.resolution, positive=True))
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"ground.seed must be an integer, got {self.seed!r}")
        if self.seed < 0:
            raise ValueError(f"ground.seed must be >= 0, got {self.seed!r}")
        set_(self, "seed", int(self.seed))
        if self.samples > 2000:
            raise ValueError(f"ground.resolution {self.resolution!r} m gives {self.samples} "
                             f"samples a side over size {self.size!r} m (at most 2000): make "
                             f"it coarser or the terrain smaller")
        if self.bumps > 0 and self.resolution > self.bump_width / 2:
            raise ValueError(f"ground.resolution must be at most bump_width / 2 = "
                             f"{self.bump_width / 2} m to resolve the bumps, got "
                             f"{self.resolution!r}")
        if self.flat_radius + BLEND_WIDTH >= self.size:
            raise ValueError(f"ground.size must exceed flat_radius + {BLEND_WIDTH} m = "
                             f"{self.flat_radius + BLEND_WIDTH} m, got {self.size!r}")

    @property
    def flat(self) -> bool:
        """True when the ground is the plain plane z = 0 (no bumps, no slope)."""
        return self.bumps == 0 and self.slope_deg == 0

    @property
    def samples(self) -> int:
        """Height-field samples per side: ``round(2 size / resolution) + 1``."""
        return int(round(2 * self.size / self.resolution)) + 1

    @classmethod
    def from_value(cls, value) -> Ground:
        """A :class:`Ground` from ``None`` (flat), a ``Ground`` or a mapping of its fields
        (unknown keys are refused, naming the known ones)."""
        if value is None:
            return cls()
        if isinstance(value, Ground):
            return value
        if isinstance(value, Mapping):
            fields = [f.name for f in dataclasses.fields(cls)]
            unknown = sorted(str(k) for k in value if k not in fields)
            if unknown:
                raise ValueError(f"ground has unknown key(s) {unknown}; known: {fields}")
            return cls(**dict(value))
        raise TypeError(f"ground must be None, a Ground or a mapping of its fields, got "
                        f"{type(value).__name__}")

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Height-field sample coordinates: ``x`` (n,) and ``y`` (n,) in m, n = :attr:`samples`,
        from ``-size`` to ``size``."""
        t = np.linspace(-self.size, self.size, self.samples)
        return t, t.copy()


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _ramp(u: np.ndarray, b: float) -> np.ndarray:
    """Integral of ``smoothstep(t / b)`` from 0 to ``u`` (0 for u <= 0): a C1 corner from grade 0
    to grade 1 over ``[0, b]``, ``u - b / 2`` beyond."""
    u = np.maximum(u, 0.0)
    v = np.minimum(u, b) / b
    return np.where(u >= b, u - 0.5 * b, b * (v ** 3 - 0.5 * v ** 4))


@lru_cache(maxsize=8)
def _bump_table(seed: int, width: float, size: float):
    """Per cell (i along x, j along y) of the ``width`` grid: bump centre x, y (k, k) m and peak
    height (k, k) relative to ``bumps``, and the grid origin (m): one draw per seed and grid."""
    k = int(math.ceil(2 * size / width)) + 4  # two spare cells beyond the terrain on each side
    origin = -0.5 * k * width
    rng = np.random.default_rng(seed)
    jitter = rng.uniform(0.0, 1.0, size=(2, k, k))
    amp = rng.uniform(0.5, 1.0, size=(k, k))
    i = np.arange(k)
    cx = origin + (i[:, None] + jitter[0]) * width
    cy = origin + (i[None, :] + jitter[1]) * width
    for a in (cx, cy, amp):
        a.setflags(write=False)
    return cx, cy, amp, origin


def _bumps(ground: Ground, xy: np.ndarray) -> np.ndarray:
    """The bump field in [0, 1] at ``xy`` (..., 2): the highest of the bumps around each point.

    A bump is a Gaussian of standard deviation ``w / 4`` lowered and clipped to reach 0 at
    ``w`` from its centre (w = ``bump_width``): compact support, so only the bumps of the 3 x 3
    cells around a point can reach it, and the field is continuous.
    """
    w = ground.bump_width
    cx, cy, amp, origin = _bump_table(ground.seed, w, ground.size)
    k = amp.shape[0]
    x, y = xy[..., 0], xy[..., 1]
    ci = np.floor((x - origin) / w).astype(np.int64)
    cj = np.floor((y - origin) / w).astype(np.int64)
    floor_ = math.exp(-8.0)  # the Gaussian at r = w = 4 sigma
    out = np.zeros(x.shape)
    for di in (-1, 0, 1):
        i = ci + di
        for dj in (-1, 0, 1):
            j = cj + dj
            ok = (i >= 0) & (i < k) & (j >= 0) & (j < k)
            flat = np.where(ok, i * k + j, 0)
            r2 = (x - cx.ravel()[flat]) ** 2 + (y - cy.ravel()[flat]) ** 2
            g = (np.exp(-8.0 * r2 / (w * w)) - floor_) * (ok * amp.ravel()[flat])
            np.maximum(out, g, out=out)
    return out / (1.0 - floor_)


def height(ground: Ground, xy) -> np.ndarray:
    """Ground height (m) at world points ``xy`` (..., 2) in m; returns (...).

    Pure and deterministic (the bumps depend only on ``ground``); exactly 0 on the flat start
    disc ``|xy| <= flat_radius``. Points outside ``[-size, size]^2`` get the same formula (the
    height field stops there).
    """
    g = Ground.from_value(ground)
    p = np.asarray(xy, dtype=float)
    if p.ndim == 0 or p.shape[-1] != 2:
        raise ValueError(f"xy must have shape (..., 2), got {p.shape}")
    z = np.zeros(p.shape[:-1])
    if g.bumps > 0:
        r = np.linalg.norm(p, axis=-1)
        z += g.bumps * _smoothstep((r - g.flat_radius) / BLEND_WIDTH) * _bumps(g, p)
    if g.slope_deg != 0:
        d = np.array([math.cos(g.slope_direction), math.sin(g.slope_direction)])
        s = p @ d
        grade = math.tan(math.radians(g.slope_deg))
        z += grade * (_ramp(s - g.flat_radius, BLEND_WIDTH) - _ramp(-s - g.flat_radius,
                                                                    BLEND_WIDTH))
    return z
