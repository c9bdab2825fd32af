"""State/control trajectories exchanged by planners, iLQR, TVLQR and (later) MDGPS."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpslab.validation import as_array

__all__ = ["Trajectory", "open_loop_states"]


def open_loop_states(sim, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """States (T+1, n) from applying controls ``u`` (T, m) open loop from ``x0`` (n,), through
    the one sampler (:func:`gpslab.sampling.open_loop`)."""
    from gpslab.sampling import open_loop

    return open_loop(sim, x0, u).x[0, 0]


@dataclass
class Trajectory:
    """A discrete trajectory at a fixed step.

    Attributes
    ----------
    x : (T+1, n)  states x_0 .. x_T
    u : (T, m)    controls u_0 .. u_{T-1} (u_t is held from x_t to x_{t+1})
    dt : float    seconds per step
    info : dict   free-form JSON-serialisable details (planner name, cost, seed, ...)
    """

    x: np.ndarray
    u: np.ndarray
    dt: float
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        self.x = as_array("x", self.x, ndim=2)
        self.u = as_array("u", self.u, ndim=2)
        if self.x.shape[0] != self.u.shape[0] + 1:
            raise ValueError(f"x must have one more row than u, got x {self.x.shape}, u {self.u.shape}")
        self.dt = float(self.dt)

    @property
    def horizon(self) -> int:
        """Number of control steps T."""
        return self.u.shape[0]

    def replay(self, sim) -> np.ndarray:
        """States (T+1, n) from replaying ``u`` open loop from ``x[0]`` through ``sim.step_state``."""
        return open_loop_states(sim, self.x[0], self.u)

    def save(self, path):
        """Write as a pickle-free gpslab file (see :mod:`gpslab.serialization`); return the path."""
        from gpslab.serialization import save_arrays

        return save_arrays(path, {"x": self.x, "u": self.u}, kind="Trajectory",
                           metadata={"dt": self.dt, "info": self.info})

    @classmethod
    def load(cls, path) -> Trajectory:
        """Read a file written by :meth:`save`."""
        from gpslab.serialization import PolicyFileError, load_arrays

        arrays, meta = load_arrays(path, kind="Trajectory")
        for k in ("x", "u"):
            if k not in arrays or arrays[k].dtype != np.float64 or arrays[k].ndim != 2:
                got = "missing" if k not in arrays else f"{arrays[k].dtype} {arrays[k].shape}"
                raise PolicyFileError(f"{str(path)!r}: Trajectory array {k!r} must be a float64 "
                                      f"matrix, got {got}")
        if not isinstance(meta, dict) or not isinstance(meta.get("dt"), (int, float)):
            raise PolicyFileError(f"{str(path)!r}: Trajectory metadata lacks a numeric 'dt'")
        return cls(arrays["x"], arrays["u"], meta["dt"], meta.get("info", {}))
