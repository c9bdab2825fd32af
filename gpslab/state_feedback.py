"""State-feedback policies behind SB3's ``predict``: the time index an SB3 caller carries in
``state``, and the mixin that maps observations to simulator states and controls to actions.

Shared by every algorithm whose policy acts on simulator states (ILQR's feedback law, MPC's
plans) and by MDGPS's time-indexed linear-Gaussian controllers; it lives in the core so that no
algorithm imports another one's internals.
"""

from __future__ import annotations

import numpy as np

__all__ = ["StateFeedbackPredict", "as_rows", "env_actions", "in_action_dtype", "time_indices"]


def time_indices(state, episode_start, B: int) -> np.ndarray:
    """The time indices (B,) int64 of a time-varying policy's next actions, from SB3's
    ``predict`` arguments.

    ``state``: None (every row at t = 0) or B time indices (any shape holding B entries;
    integers, or floats with integral values), each >= 0: the ``state`` a previous ``predict``
    call returned. ``episode_start``: None, one flag (broadcast to the B rows) or B flags;
    rows whose flag is True start a new episode and get t = 0 whatever ``state`` says.
    ``B``: the number of observations in the batch. Raises ValueError on non-integral, negative
    or wrongly sized ``state`` and on a wrongly sized ``episode_start``.
    """
    if state is None:
        t = np.zeros(B, dtype=np.int64)
    else:
        raw = np.asarray(state).reshape(-1)
        if raw.dtype.kind not in "iu" and not (raw.dtype.kind == "f"
                                               and np.all(np.mod(raw, 1) == 0)):
            raise ValueError(f"state must hold integer time indices, got {state!r}")
        t = raw.astype(np.int64)
        if t.shape[0] != B:
            raise ValueError(f"state must hold one time index per observation ({B}), got "
                             f"shape {np.shape(state)}")
        if np.any(t < 0):
            raise ValueError("state (time indices) must be >= 0")
    if episode_start is not None:
        es = np.asarray(episode_start, dtype=bool).reshape(-1)
        if es.shape[0] == 1 and B > 1:
            es = np.repeat(es, B)
        if es.shape[0] != B:
            raise ValueError(f"episode_start must hold one flag per observation ({B}), got "
                             f"shape {np.shape(episode_start)}")
        t[es] = 0
    return t


def as_rows(name: str, value: np.ndarray) -> tuple[np.ndarray, bool]:
    """``value`` (d,) or (B, d) as float rows (B, d), and whether it was a single row."""
    a = np.asarray(value, dtype=float)
    single = a.ndim == 1
    a2 = np.atleast_2d(a)
    if a2.ndim != 2:
        raise ValueError(f"{name} must have shape (d,) or (B, d), got {a.shape}")
    if not np.all(np.isfinite(a2)):
        raise ValueError(f"{name} contains non-finite entries (NaN or inf)")
    return a2, single


class StateFeedbackPredict:
    """SB3's ``predict`` for policies that act on simulator states (ILQR's feedback law, MPC's
    plans): observations go through the env's observation->state map, controls through its
    control->action map. A subclass implements ``_act(x (B, n), state, episode_start,
    single)`` and ``_check_ready()``; the class it is mixed into provides ``env``,
    ``state_dim``, ``_check_observation``, ``states_from_observations`` and
    ``controls_to_actions`` (as :class:`gpslab.algos.base.BaseAlgorithm` does)."""

    # -- acting ---------------------------------------------------------------------------------
    def predict(self, observation: np.ndarray, state: np.ndarray | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
        """SB3's ``predict``: the state-feedback policy on the env's observations.

        ``observation`` (obs_dim,) or (B, obs_dim) is mapped to simulator states by the env's
        own map (:meth:`gpslab.algos.base.BaseAlgorithm.states_from_observations`), which
        refuses observations that are not states (e.g. SUPERball's default ``obs="state"``:
        make the env with ``obs="full_state"``, or call :meth:`predict_state` with
        ``info["state"]``). ``state`` (B,) holds the time indices (None: 0) and comes back
        incremented; ``episode_start`` (B,) resets the marked ones to 0. ``deterministic`` is
        ignored (the policy is deterministic). Returns ``(action, state)``: actions in the env's
        units (its ``control_to_action`` applied to the controls, which are inside the limits)
        and dtype.
        """
        self._check_ready()
        # the observation's own shape against the env's observation_space, before it is made 2-D
        obs2, single = as_rows("observation", self._check_observation(observation))
        x = self.states_from_observations(obs2)
        return self._act(x, state, episode_start, single)

    def predict_state(self, x: np.ndarray, state: np.ndarray | None = None,
                      episode_start: np.ndarray | None = None, deterministic: bool = True
                      ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict` on simulator states x (n,) or (B, n) instead of observations (e.g.
        ``info["state"]`` or ``env.unwrapped.get_state()``). Actions are in the env's units
        when the model has an env, else in simulator control units."""
        self._check_ready()
        x2, single = as_rows("x", x)
        if x2.shape[1] != self.state_dim:
            raise ValueError(f"x must have {self.state_dim} columns, got shape {x2.shape}")
        return self._act(x2, state, episode_start, single)

    def _to_action_dtype(self, a: np.ndarray) -> np.ndarray:
        """Actions ``a`` in the dtype of the env's action space, still inside its limits."""
        return in_action_dtype(getattr(self.env, "action_space", None)
                               if self.env is not None else None, a)


def in_action_dtype(space, a: np.ndarray) -> np.ndarray:
    """Actions ``a`` (B, m) in the dtype of the action space ``space`` (None: unchanged), still
    inside its limits: a value that rounding to a coarser float put past a limit moves one
    float back."""
    dtype = getattr(space, "dtype", None)
    if dtype is None or dtype == a.dtype or not np.issubdtype(dtype, np.floating):
        return a
    out = a.astype(dtype)
    hi_lim = getattr(space, "high", np.inf)
    lo_lim = getattr(space, "low", -np.inf)
    hi, lo = out > hi_lim, out < lo_lim
    if hi.any():
        out[hi] = np.nextafter(out[hi], dtype.type(-np.inf))
    if lo.any():
        out[lo] = np.nextafter(out[lo], dtype.type(np.inf))
    return out


def env_actions(model, u: np.ndarray) -> np.ndarray:
    """Controls ``u`` (B, m) in simulator units as the env's actions: clipped to the model's
    ``action_low``/``action_high``, mapped by its ``controls_to_actions`` and put in the dtype of
    its env's action space (:func:`in_action_dtype`; no env: simulator units)."""
    a = model.controls_to_actions(np.clip(u, model.action_low, model.action_high))
    env = getattr(model, "env", None)
    return in_action_dtype(getattr(env, "action_space", None) if env is not None else None, a)
