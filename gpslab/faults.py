"""Fault injection: a simulator wrapper that fails on purpose, to test what optimisers do then.

:class:`FaultySimulator` wraps any gpslab simulator (:class:`gpslab.simulator.Simulator`) and,
from a chosen call of ``step_state`` on, does one of three things to chosen rows of the batch:

``"nan"``
    returns NaN rows (what a diverged integration gives; gpslab's SUPERball simulator returns
    NaN for a row whose MuJoCo integration failed);
``"raise"``
    raises :class:`InjectedFault` (a crashed or unreachable simulator);
``"blowup"``
    multiplies the next states of those rows by ``growth ** j`` on the j-th affected call
    (default ``growth`` 1e3): an integration gone unstable, growing exponentially while it
    stays finite for a few steps. :func:`gpslab.sampling.sample` treats a state beyond
    :data:`gpslab.sampling.DIVERGED` in magnitude as diverged;
``"kick"``
    adds ``kick`` (n,) to those rows' states before the wrapped simulator steps them, so that
    the simulator's own physics fails (SUPERball: a 1e4 m/s velocity kick makes MuJoCo reset
    the integration, which its simulator returns as a NaN row).

Everything else is the wrapped simulator's (attributes are forwarded), except the compiled
paths that would bypass ``step_state``: ``native_step()`` returns None and ``rollout`` is
rebuilt from ``step_state``. Calls are counted from 0 in :attr:`FaultySimulator.calls`; every
fault injected is recorded in :attr:`FaultySimulator.injected` as ``(call, rows)``.

Example::

    sim = FaultySimulator(as_simulator(env), "nan", at_call=40, rows=[3])
    model = MDGPS(sim, conditions=x0s, ...)   # row 3 of the 41st step_state call comes back NaN
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["FAULT_MODES", "FaultySimulator", "InjectedFault"]

FAULT_MODES = ("nan", "raise", "blowup", "kick")


class InjectedFault(RuntimeError):
    """Raised by :class:`FaultySimulator` in ``"raise"`` mode."""


class FaultySimulator:
    """``sim`` with a fault injected into ``step_state`` (module docstring).

    Parameters
    ----------
    sim : a gpslab simulator (e.g. ``as_simulator(env)``)
    mode : ``"nan"``, ``"raise"``, ``"blowup"`` or ``"kick"``
    at_call : int >= 0
        The first ``step_state`` call (counted from 0) the fault affects.
    rows : sequence of int, optional
        Rows of the batch affected (None: all rows; rows beyond a call's batch are ignored).
    calls : int or None
        How many calls from ``at_call`` on are affected (default 1; None: every later call).
    growth : float > 1
        ``"blowup"``: the affected rows' next states are multiplied by ``growth ** j`` on the
        j-th affected call (j = 1, 2, ...).
    kick : (n,) array
        ``"kick"``: added to the affected rows' states before the step (required there).
    """

    def __init__(self, sim: Any, mode: str, *, at_call: int, rows: Sequence[int] | None = None,
                 calls: int | None = 1, growth: float = 1e3, kick: Any = None):
        if mode not in FAULT_MODES:
            raise ValueError(f"mode must be one of {FAULT_MODES}, got {mode!r}")
        if isinstance(at_call, bool) or not isinstance(at_call, (int, np.integer)) or at_call < 0:
            raise ValueError(f"at_call must be an int >= 0, got {at_call!r}")
        if calls is not None and (isinstance(calls, bool) or not isinstance(calls, (int, np.integer))
                                  or calls < 1):
            raise ValueError(f"calls must be an int >= 1 or None, got {calls!r}")
        if not (np.isfinite(growth) and growth > 1.0):
            raise ValueError(f"growth must be a finite number > 1, got {growth!r}")
        if mode == "kick":
            kick = np.asarray(kick if kick is not None else np.nan, dtype=float)
            if kick.shape != (int(sim.state_dim),) or not np.all(np.isfinite(kick)):
                raise ValueError(f"mode='kick' needs kick=, a finite array of shape "
                                 f"({int(sim.state_dim)},), got {kick.shape}")
        object.__setattr__(self, "kick", kick)
        object.__setattr__(self, "sim", sim)
        object.__setattr__(self, "mode", mode)
        object.__setattr__(self, "at_call", int(at_call))
        object.__setattr__(self, "rows", None if rows is None else np.asarray(rows, dtype=int))
        object.__setattr__(self, "n_calls", None if calls is None else int(calls))
        object.__setattr__(self, "growth", float(growth))
        object.__setattr__(self, "calls", 0)
        object.__setattr__(self, "injected", [])

    def __getattr__(self, name: str) -> Any:
        return getattr(self.sim, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self.sim, name, value)

    @property
    def unwrapped(self) -> FaultySimulator:
        """Itself: :func:`gpslab.simulator.as_simulator` must not look through the wrapper."""
        return self

    def _active(self, call: int) -> bool:
        return call >= self.at_call and (self.n_calls is None or call < self.at_call + self.n_calls)

    def _mask(self, B: int) -> np.ndarray:
        mask = np.zeros(B, dtype=bool)
        if self.rows is None:
            mask[:] = True
        else:
            mask[self.rows[(self.rows >= 0) & (self.rows < B)]] = True
        return mask

    def step_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        call = self.calls
        object.__setattr__(self, "calls", call + 1)
        if self._active(call) and self.mode == "raise":
            self.injected.append((call, None if self.rows is None else self.rows.tolist()))
            raise InjectedFault(f"injected fault at step_state call {call}")
        if self._active(call) and self.mode == "kick":
            x = np.array(x, dtype=float)
            x2 = np.atleast_2d(x)  # a view: kicks x in place
            mask = self._mask(x2.shape[0])
            x2[mask] += self.kick
            self.injected.append((call, np.flatnonzero(mask).tolist()))
        out = np.array(self.sim.step_state(x, u), dtype=float)
        if self._active(call) and self.mode in ("nan", "blowup"):
            single = out.ndim == 1
            out2 = np.atleast_2d(out)
            mask = self._mask(out2.shape[0])
            if mask.any():
                if self.mode == "nan":
                    out2[mask] = np.nan
                else:  # blowup: growth ** j on the j-th affected call, whatever the physics
                    out2[mask] *= self.growth ** (call - self.at_call + 1)  # clips or wraps
                self.injected.append((call, np.flatnonzero(mask).tolist()))
            out = out2[0] if single else out2
        return out

    def rollout(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Open-loop rollouts through :meth:`step_state` (so the fault applies): (B, T+1, n)."""
        x0 = np.atleast_2d(np.asarray(x0, dtype=float))
        u = np.asarray(u, dtype=float)
        out = np.empty((x0.shape[0], u.shape[1] + 1, x0.shape[1]))
        out[:, 0] = x0
        for t in range(u.shape[1]):
            out[:, t + 1] = self.step_state(out[:, t], u[:, t])
        return out

    def native_step(self) -> None:
        """None: a compiled rollout would bypass the injected fault."""
        return None

    def __repr__(self) -> str:
        return (f"FaultySimulator({self.sim!r}, {self.mode!r}, at_call={self.at_call}, "
                f"rows={None if self.rows is None else self.rows.tolist()}, calls={self.n_calls})")
