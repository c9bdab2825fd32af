"""The time-varying feedback policy of an optimised trajectory: SB3's ``predict`` through the
env's observation/action maps, closed-loop rollouts, the pickle-free file layout, and the other
way round, the initial controls of an optimisation (zeros, a constant, given controls, a
:class:`gpslab.trajectory.Trajectory`, or another policy rolled out).

Used by :class:`gpslab.algos.ILQR` (and receding-horizon planners): the result of an
optimisation is ``model.policy``, a zero-covariance :class:`gpslab.lq.LinearGaussianController`
``u_t = u_bar_t + K_t (x_t (-) x_bar_t)``, held about the final state past the horizon.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gpslab.lq import LinearGaussianController
from gpslab.sampling import sample
from gpslab.serialization import PolicyFileError
from gpslab.state_feedback import StateFeedbackPredict, time_indices
from gpslab.trajectory import Trajectory
from gpslab.validation import as_array

__all__ = ["ILQRDivergenceError", "TimeVaryingPolicyMixin"]

_ARRAYS = ("x_bar", "u_bar", "K", "k", "x_init", "u_init", "x0", "action_low", "action_high")


class ILQRDivergenceError(RuntimeError):
    """The simulator or the cost produced non-finite values that iLQR could not get around."""


class TimeVaryingPolicyMixin(StateFeedbackPredict):
    """``predict`` / ``predict_state`` / ``rollout`` and file layout of a trajectory optimiser
    (needs ``x_bar``, ``u_bar``, ``K``, ``k``, ``x_init``, ``u_init``, ``x0``, limits)."""

    def _make_policy(self) -> None:
        # arrays the optimiser made or _set_arrays checked: no need to check them again
        self.policy = LinearGaussianController._trusted(
            np.ascontiguousarray(self.K, dtype=float), np.zeros_like(self.k, dtype=float),
            np.ascontiguousarray(self.x_bar, dtype=float),
            np.ascontiguousarray(self.u_bar, dtype=float))

    def _check_ready(self) -> None:
        if getattr(self, "u_bar", None) is None:
            raise ValueError("the model has no trajectory yet")

    def _act(self, x: np.ndarray, state, episode_start, single: bool):
        t = time_indices(state, episode_start, x.shape[0])
        diff = self.sim.state_difference if self.sim is not None else None
        u = np.clip(self.policy.mean(x, t, diff), self.action_low, self.action_high)
        a = self._to_action_dtype(self.controls_to_actions(u))
        return (a[0] if single else a), t + 1

    # -- the initial controls ---------------------------------------------------------------
    def _initial_controls(self, init: Any) -> tuple[np.ndarray, np.ndarray | None]:
        """The controls (T, m) ``init`` stands for (see :class:`gpslab.algos.ILQR`), not yet
        clipped, and the states (T+1, n) a Trajectory init's first iteration tracks (else
        None); needs ``x0``, ``horizon`` and ``settings.init_value``."""
        sim, T, n, m = self.sim, self.horizon, self.state_dim, self.action_dim
        if isinstance(init, str):
            v = as_array("init_value", self.settings.init_value)
            if init == "zeros":
                return np.zeros((T, m)), None
            if v.size not in (1, m):
                raise ValueError(f"init_value must be a scalar or have shape ({m},), got "
                                 f"shape {v.shape}")
            return np.broadcast_to(v.reshape(-1), (T, m)).copy(), None
        if isinstance(init, Trajectory):
            u = self._check_init_array(init.u, "init (Trajectory.u)")
            xs = as_array("init (Trajectory.x)", init.x, shape=(T + 1, n))
            gap = np.abs(np.asarray(sim.state_difference(xs[0], self.x0), dtype=float))
            if np.max(gap) > 1e-6:
                raise ValueError(f"init (Trajectory) starts at {xs[0].tolist()} but x0 is "
                                 f"{self.x0.tolist()}; pass x0=init.x[0] (or init=init.u to "
                                 "reuse only its controls)")
            return u, np.ascontiguousarray(xs)
        if hasattr(init, "predict") and callable(init.predict):
            return self._policy_controls(init), None
        return self._check_init_array(init, "init"), None

    def _check_init_array(self, value: Any, name: str) -> np.ndarray:
        T, m = self.horizon, self.action_dim
        u = as_array(name, value)
        if u.ndim == 1 and m == 1 and u.shape[0] == T:
            u = u[:, None]
        if u.shape != (T, m):
            raise ValueError(f"{name} must have shape (T, m) = ({T}, {m}), got {u.shape}")
        return u

    def _policy_controls(self, policy: Any) -> np.ndarray:
        """Controls (T, m) of ``policy`` rolled out through the simulator from x0."""
        sim, m = self.sim, self.action_dim
        observe = getattr(sim, "observation", None)
        memo = {"state": None, "start": np.array([True])}

        def act(x: np.ndarray, t: int) -> np.ndarray:
            obs = observe(x[0]) if callable(observe) else x[0]
            try:
                out = policy.predict(obs, state=memo["state"], episode_start=memo["start"],
                                     deterministic=True)
            except TypeError:  # a predict(obs) without SB3's keyword arguments
                out = policy.predict(obs)
            action, memo["state"] = out if isinstance(out, tuple) else (out, None)
            memo["start"] = np.array([False])
            a = as_array(f"init policy action at t={t}", action).reshape(1, m)
            return self.actions_to_controls(a)

        run = sample(sim, act, self.x0, horizon=self.horizon, cost=False)
        if not run.finite[0, 0]:
            bad = np.flatnonzero(~np.all(np.isfinite(run.x[0, 0]), axis=1))[0]
            raise ILQRDivergenceError(f"the initial policy rollout is not finite from step "
                                      f"{bad}; choose another init or x0")
        return run.u[0, 0]

    # -- closed loop ----------------------------------------------------------------------------
    def rollout(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Closed-loop rollout of the policy (on states) from ``x0`` (default x0) through the
        simulator. Returns x (T+1, n), u (T, m); its transitions are counted."""
        x0 = self.x0 if x0 is None else as_array("x0", x0, shape=(self.state_dim,))
        run = sample(self.sim, self.policy, x0, cost=False)
        return run.x[0, 0], run.u[0, 0]

    # -- the contract gps-train uses ------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        return {"horizon": int(self.u_bar.shape[0]), "final_cost": float(self.cost),
                "initial_cost": float(self.history[0]["cost"]) if self.history else None,
                "iterations": len(self.history) - 1 if self.history else 0,
                "converged": bool(self.converged), "stop_reason": self.stop_reason,
                "env_steps": int(self.num_timesteps)}

    def plot_data(self) -> dict[str, Any]:
        return {"x": self.x_bar, "u": self.u_bar, "x_init": self.x_init, "u_init": self.u_init,
                "costs": [h["cost"] for h in self.history]}

    # -- persistence ----------------------------------------------------------------------------
    def _get_arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in _ARRAYS}

    def _extra_metadata(self) -> dict[str, Any]:
        return {"cost": self.cost, "cost_init": self.cost_init, "converged": self.converged,
                "stop_reason": self.stop_reason, "n_iter": self.n_iter, "init": self.init_kind,
                "state_dim": self.state_dim, "action_dim": self.action_dim,
                "history": self.history}

    def _set_arrays(self, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        res = metadata.get("results") or {}
        missing = [k for k in _ARRAYS if k not in arrays]
        if missing:
            raise PolicyFileError(f"{type(self).__name__} file lacks arrays {missing}")
        for k in _ARRAYS:  # the bytes are only what the header says (an edited I64 reads 1e18)
            if np.asarray(arrays[k]).dtype != np.float64:
                raise PolicyFileError(f"{type(self).__name__} file: array {k!r} has dtype "
                                      f"{np.asarray(arrays[k]).dtype}, expected float64")
        a = {k: np.ascontiguousarray(arrays[k], dtype=float) for k in _ARRAYS}
        T, m = a["u_bar"].shape if a["u_bar"].ndim == 2 else (-1, -1)
        n = a["x_bar"].shape[1] if a["x_bar"].ndim == 2 else -1
        ok = (T > 0 and a["x_bar"].shape == (T + 1, n) and a["K"].shape == (T, m, n)
              and a["k"].shape == (T, m) and a["x0"].shape == (n,)
              and a["action_low"].shape == (m,) and a["action_high"].shape == (m,)
              and all(np.all(np.isfinite(v)) for v in a.values()))
        if not ok:
            raise PolicyFileError(f"{type(self).__name__} file holds arrays of inconsistent "
                                  "shapes or non-finite values")
        if self.sim is not None and (self.state_dim, self.action_dim) != (n, m):
            raise ValueError(f"env has state/action dims ({self.state_dim}, {self.action_dim}) "
                             f"but the saved model has ({n}, {m})")
        for k, v in a.items():  # an env's own limits win over the file's
            if self.sim is None or k not in ("action_low", "action_high"):
                setattr(self, k, v)
        self.state_dim, self.action_dim, self.horizon = n, m, T
        get = lambda key, default: res.get(key) if res.get(key) is not None else default  # noqa: E731
        self.cost = float(get("cost", np.nan))
        self.cost_init = float(get("cost_init", np.nan))
        self.converged = bool(res.get("converged", False))
        self.stop_reason = res.get("stop_reason")
        self.n_iter = int(res.get("n_iter", 0))
        self.init_kind = res.get("init", "zeros")
        self.history = list(res.get("history") or [])
        self._make_policy()
