"""Model-predictive control (receding-horizon planning) with the stable-baselines3 contract.

Example (Gymnasium's ``Pendulum-v1`` through its registered adapter)::

    from gpslab.algos import MPC
    from gpslab.adapters import make_adapter

    sim = make_adapter("Pendulum-v1")          # the env, its own step, its reward as the cost
    model = MPC(sim, window=30, iterations_per_step=3, terminal="lqr", lqr_start=True)
    env = sim.env
    obs, _ = env.reset(seed=0)
    state, start = None, True
    for _ in range(200):
        action, state = model.predict(obs, state=state, episode_start=[start])
        obs, reward, terminated, truncated, _ = env.step(action)
        start = False

The derivative-free planner instead (no derivatives, no state differences)::

    model = MPC(sim, window=30, planner="sampling", sampling={"method": "cem", "samples": 32},
                seed=0)

At every control step :meth:`MPC.predict` maps the observation to the simulator state, shifts
the previous plan by the steps elapsed (warm start: its last control repeated at the end),
asks its planner for a plan of the window from the current state, starting from those
controls (``iterations_per_step`` iterations; ``first_iterations`` at an episode's first step;
no further iteration after ``time_budget_ms``), and applies the plan's first control. The
planners share one interface (:mod:`gpslab.algos.mpc_planners`, in the style of MJPC):
``planner="ilqr"`` restarts an inner :class:`gpslab.algos.ILQR` on the rollout of those
controls (:meth:`gpslab.algos.ILQR.restart`) and runs its own iterations; ``planner="sampling"``
is the derivative-free :class:`gpslab.algos.sampling_planner.SamplingPlanner` (predictive
sampling, CEM, MPPI), which needs no state differences (MuJoCo models with free joints).
Nothing of either is re-implemented here: MPC is the episode loop around the planner.

The plan is charged the task cost over a window of ``window`` steps, its time index offset by
the episode's step (so time-varying costs see the episode's time), and at the window's end the
task cost's terminal term, the LQR cost-to-go at a goal (``terminal="lqr"``) or nothing.
``horizon`` is, as for every algorithm, the episode length (the env's).
Every transition (rollouts, line searches, finite differences) is counted where it is
simulated, by the counted simulator the planner and MPC share (``num_timesteps``).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.algos.base import BaseAlgorithm
from gpslab.algos.mpc_planners import ILQRPlanner, Planner, PlanningModel, WindowCost
from gpslab.algos.mpc_settings import MPCSettings
from gpslab.serialization import PolicyFileError, load_arrays
from gpslab.simulator import counted
from gpslab.state_feedback import StateFeedbackPredict
from gpslab.state_feedback import time_indices as _time_indices
from gpslab.validation import as_array, resolve_horizon

__all__ = ["MPC", "MPCSettings", "WindowCost"]  # WindowCost: gpslab.algos.mpc_planners

_INITS = ("zeros", "constant")


class MPC(StateFeedbackPredict, BaseAlgorithm, name="mpc"):
    """Receding-horizon planning policy (see the module docstring).

    Parameters
    ----------
    env : gymnasium.Env | str | Simulator
        A gpslab env (or id) or a simulator such as an adapter
        (:func:`gpslab.adapters.make_adapter`). Its ``cost`` is planned on.
    window : int, optional
        Planning window H in control steps (default: :class:`MPCSettings`).
    init : "zeros" | "constant" | array (H, m)
        Controls an episode's first plan starts from (``"constant"``: ``init_value``).
    settings : MPCSettings, optional
        All options at once; keyword ``options`` override its fields.
    **options
        Any field of :class:`gpslab.algos.mpc_settings.MPCSettings` (horizon: the episode
        length, which must be the env's; planner, iterations_per_step, first_iterations,
        warm_start, terminal, goal, time_budget_ms, ilqr, sampling, ...).
    seed, verbose, tensorboard_log, log_dir, env_kwargs : see :class:`BaseAlgorithm`.

    Attributes
    ----------
    window : int, the planning window H (control steps).
    horizon : int or None, the episode length T (the settings' or the env's; None when the env
        has none).
    planner : the :class:`gpslab.algos.mpc_planners.Planner` of one step (``planner.x_plan``,
        ``planner.u_plan``: the last plan), or None without a simulator.
    ilqr : the inner :class:`gpslab.algos.ILQR` of ``planner="ilqr"`` (None otherwise).
    P : (n, n) or None, the LQR cost-to-go of ``terminal="lqr"``.
    step_ms, step_transitions, step_iterations : lists, per control step planned: wall time
        (ms), transitions simulated and planner iterations run (:meth:`reset_stats` clears
        them).
    last_gains : dict, per batch row, the first-step feedback gain (m, n) of the row's last
        plan (the planner's ``gain``: iLQR's ``K_0``; None for the sampling planner), so that
        ``u ~ u + K (x' (-) x)`` near the state x it planned from (MDGPS's ``init="mpc"``).
    """

    settings_class = MPCSettings
    #: what acts (the reports' row labels): a planner, online, through the simulator
    policy_kind = "planner"
    #: written by ``learn`` (MPC plans online: the model as configured), so that a killed
    #: ``gps-train algo=mpc`` run resumes its reports from it
    checkpoint_file = "checkpoint.safetensors"

    def __init__(self, env: Any, window: int | None = None, init: Any = "zeros", *,
                 settings: MPCSettings | None = None, env_kwargs: dict | None = None,
                 seed: int | None = None, verbose: int = 0,
                 tensorboard_log: str | os.PathLike | None = None,
                 log_dir: str | os.PathLike | None = None,
                 checkpoint: str | os.PathLike | None = None, _init_setup_model: bool = True,
                 **options: Any):
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        if window is not None:
            options["window"] = window
        base = settings.to_dict() if settings is not None else {}
        self.settings = s = MPCSettings.from_dict(base, **options)  # checked before any env
        if isinstance(init, str) and init not in _INITS:
            raise ValueError(f"init must be one of {_INITS} or an array (H, m), got {init!r}")
        try:
            super().__init__(env, env_kwargs=env_kwargs, seed=seed, verbose=verbose,
                             tensorboard_log=tensorboard_log, log_dir=log_dir)
        except TypeError as exc:
            raise TypeError(f"{exc}; for Gymnasium, MuJoCo and dm_control envs, "
                            "gpslab.adapters.make_adapter(env) builds one") from None
        self.window, self.horizon = s.window, s.horizon
        self.planner: Planner | None = None
        self.P: np.ndarray | None = None
        self._plans: dict[int, tuple[int, np.ndarray]] = {}
        self.last_gains: dict[int, np.ndarray | None] = {}
        self.reset_stats()
        if self.sim is None:
            self._init = init
            return
        self._raw = raw = self.sim.sim
        self._check_episode_length(raw, loading=not _init_setup_model)
        self.state_dim, self.action_dim = int(raw.state_dim), int(raw.action_dim)
        self.action_low = np.asarray(raw.action_low, dtype=float).reshape(self.action_dim)
        self.action_high = np.asarray(raw.action_high, dtype=float).reshape(self.action_dim)
        self._check_differences(raw)
        self._init = self._init_controls(init)
        self._window_cost = WindowCost(raw.cost, "none" if s.terminal == "lqr" else s.terminal,
                                       difference=raw.state_difference)
        self.sim = counted(PlanningModel(raw, self._window_cost))  # the one counter, shared
        if s.planner == "ilqr":
            self.planner = ILQRPlanner(self.sim, self._window_cost, s, seed=seed)
        else:
            from gpslab.algos.sampling_planner import SamplingPlanner

            self.planner = SamplingPlanner(self.sim, self._window_cost, s, self.rng)
        self._lqr_ctrl = None
        if s.terminal == "lqr" or s.lqr_start:
            self._setup_goal_lqr(raw)

    # -- setup ------------------------------------------------------------------------------------
    @property
    def needs_state_differences(self) -> bool:
        """Whether the planner differences states (the iLQR planner's finite differences and
        LQ pieces); checked by :class:`BaseAlgorithm` against the simulator's
        ``difference_error``. ``terminal="lqr"`` and ``lqr_start`` are checked in
        :meth:`_check_differences`, naming themselves."""
        return self.settings.planner == "ilqr"

    def _check_differences(self, raw: Any) -> None:
        """Refuse what needs state differences on a simulator that has none (its
        ``difference_error``, e.g. a MuJoCo model with free joints), naming the option."""
        why = getattr(raw, "difference_error", None)
        if not why:
            return
        s = self.settings
        for needs, what in ((s.planner == "ilqr", "planner='ilqr'"),
                            (s.terminal == "lqr", "terminal='lqr'"),
                            (s.lqr_start, "lqr_start=True")):
            if needs:
                raise ValueError(f"MPC with {what} needs state differences, which this "
                                 f"simulator has none of: {why}")

    def _check_episode_length(self, raw: Any, *, loading: bool) -> None:
        """``horizon`` is the episode length: the env's when the settings give none. One given
        that differs from the env's is refused (the planning window is ``window``); a loaded
        model runs the episode of the env it is given."""
        try:
            env_T = resolve_horizon(None, raw, self.env)
        except ValueError:
            env_T = None  # an env without an episode length: MPC plans step by step regardless
        given = self.settings.horizon
        if given is not None and env_T is not None and given != env_T:
            if not loading:
                raise ValueError(f"horizon is the episode length and must equal the env's "
                                 f"({env_T}), got {given!r}; MPC's planning window is 'window'")
            self.settings = self.settings.replace(horizon=env_T)
        self.horizon = self.settings.horizon if self.settings.horizon is not None else env_T

    def _init_controls(self, init: Any) -> np.ndarray:
        H, m = self.window, self.action_dim
        if isinstance(init, str):
            if init == "zeros":
                u = np.zeros((H, m))
            else:
                v = np.asarray(self.settings.init_value, dtype=float).reshape(-1)
                if v.size not in (1, m):
                    raise ValueError(f"init_value must be a scalar or have shape ({m},), got "
                                     f"shape {v.shape}")
                u = np.broadcast_to(v, (H, m)).copy()
        else:
            u = as_array("init", init)
            if u.ndim == 1 and m == 1 and u.shape[0] == H:
                u = u[:, None]
            if u.shape != (H, m):
                raise ValueError(f"init must have shape (H, m) = ({H}, {m}), got {u.shape}")
        return np.clip(u, self.action_low, self.action_high)

    def _setup_goal_lqr(self, raw: Any) -> None:
        """The infinite-horizon LQR about the goal from the running cost's quadratic model and
        the linearised dynamics there (the shared LQ pieces; its transitions are counted):
        the cost-to-go P of ``terminal="lqr"`` and the feedback law of ``lqr_start``."""
        from gpslab.algos.lqr import infinite_horizon_lqr
        from gpslab.lq import quadratize

        s, n, m = self.settings, self.state_dim, self.action_dim
        goal = s.goal if s.goal is not None else getattr(raw, "goal", None)
        if goal is None:
            raise ValueError("terminal='lqr' and lqr_start need goal (the settings' goal or the "
                             "simulator's goal attribute)")
        goal = as_array("goal", goal, shape=(n,))
        ug = as_array("goal_control", np.zeros(m) if s.goal_control is None else s.goal_control,
                      shape=(m,))
        x_next = np.asarray(self.sim.step_state(goal[None], ug[None]), dtype=float)[0]
        gap = float(np.max(np.abs(raw.state_difference(x_next, goal))))
        if gap > 1e-6 * (1.0 + float(np.max(np.abs(goal)))):
            raise ValueError(f"goal {goal.tolist()} is not held by goal_control {ug.tolist()} "
                             f"(one step moves it by {gap:.3g}); terminal='lqr' and "
                             "lqr_start need an equilibrium")
        lq = quadratize(self.sim, np.stack([goal, x_next]), ug[None],
                        derivatives=s.ilqr["derivatives"], fd_eps=s.ilqr["fd_eps"])
        # thesis convention (no 1/2): Q = lxx / 2, R = luu / 2, V(dx) = dx' P dx
        try:
            res = infinite_horizon_lqr(lq.fx[0], lq.fu[0], 0.5 * lq.lxx[0], 0.5 * lq.luu[0])
        except ValueError as exc:
            raise ValueError(f"no LQR about goal {goal.tolist()} (terminal='lqr', lqr_start): "
                             f"{exc}") from None
        self.P, self.K_goal = res.P, res.K
        self._window_cost.goal, self._window_cost.P = goal, res.P
        if s.terminal == "lqr":
            self._window_cost.mode = "lqr"
        if s.lqr_start:
            from gpslab.lq import LinearGaussianController

            H = self.window
            self._lqr_ctrl = LinearGaussianController(
                np.broadcast_to(res.K, (H, m, n)), np.zeros((H, m)),
                np.broadcast_to(goal, (H + 1, n)), np.broadcast_to(ug, (H, m)))

    @classmethod
    def from_config(cls, cfg: Any, env: Any, *, run_dir: str | os.PathLike | None = None) -> MPC:
        """The MPC of a gps-train config: ``algo`` options, the ``init`` node's first controls
        (:func:`gpslab.algos.config.trajectory_init`)."""
        from gpslab.algos.config import algo_settings, construct, trajectory_init

        init, settings, env = trajectory_init(cfg, env, algo_settings(cfg, cls), cls, run_dir)
        return construct(cls, env, settings, cfg, run_dir, **init)

    # -- training (nothing to tune) ---------------------------------------------------------------
    def learn(self, total_timesteps: int | None = None, callback: Any = None,
              progress_bar: bool = False, **kwargs: Any) -> MPC:
        """MPC plans online at every :meth:`predict`; there is nothing to learn. With a
        ``checkpoint``, the model is written there (what ``resume`` continues from). Returns
        self."""
        if self.checkpoint is not None:
            self.save_checkpoint()
        return self

    def _training_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        return {}, {"finished": True}  # nothing is trained: the model is the whole state

    def _restore_training_state(self, arrays, training, where: str) -> None:
        """Nothing to restore (see :meth:`_training_state`)."""

    # -- acting: predict / predict_state from StateFeedbackPredict, planning in _act ------------
    @property
    def ilqr(self) -> Any:
        """The inner :class:`gpslab.algos.ILQR` of the iLQR planner (None otherwise)."""
        return getattr(self.planner, "ilqr", None)

    def _check_ready(self) -> None:
        if self.planner is None:
            raise ValueError("MPC plans through its simulator and this model has none; pass "
                             "env= to MPC.load()")

    def _act(self, x: np.ndarray, state, episode_start, single: bool):
        t = _time_indices(state, episode_start, x.shape[0])
        u = np.stack([self._plan_step(x[b], int(t[b]), b) for b in range(x.shape[0])])
        a = self._to_action_dtype(self.controls_to_actions(u))
        return (a[0] if single else a), t + 1

    def _start_controls(self, t: int, row: int) -> tuple[np.ndarray, bool]:
        """The controls a step's plan starts from, and whether it is a cold start."""
        prev = self._plans.get(row)
        if t == 0 or prev is None or t < prev[0] or t - prev[0] >= self.window:
            return self._init, True
        if not self.settings.warm_start:
            return self._init, False
        shift = t - prev[0]
        u = prev[1]
        return np.concatenate([u[shift:], np.repeat(u[-1:], shift, axis=0)]), False

    def _plan_step(self, x: np.ndarray, t: int, row: int) -> np.ndarray:
        """Plan from state x at episode step t (row ``row`` of a batch); return the control."""
        s = self.settings
        u0, cold = self._start_controls(t, row)
        t_start = time.perf_counter()
        n0 = self.num_timesteps
        self._window_cost.t0 = t
        if self._lqr_ctrl is not None:
            u0 = self._cheaper_start(x, u0)
        deadline = None if s.time_budget_ms is None else t_start + 1e-3 * s.time_budget_ms
        u, _, iterations = self.planner.plan(x, t, u0, cold=cold, deadline=deadline,
                                             init=self._init)
        self._plans[row] = (t, u)
        gain = self.planner.gain
        self.last_gains[row] = None if gain is None else gain.copy()
        self.step_ms.append(1e3 * (time.perf_counter() - t_start))
        self.step_transitions.append(int(self.num_timesteps - n0))
        self.step_iterations.append(int(iterations))
        return np.clip(u[0], self.action_low, self.action_high)

    def _cheaper_start(self, x: np.ndarray, u0: np.ndarray) -> np.ndarray:
        """``u0`` or the controls of the goal's LQR law rolled out from x, whichever rollout
        has the lower window cost (both through the one sampler, counted)."""
        from gpslab.sampling import open_loop, sample

        lqr = sample(self.sim, self._lqr_ctrl, x, cost=True)
        base = open_loop(self.sim, x, u0, cost=True)
        return lqr.u[0, 0] if lqr.cost[0, 0] < base.cost[0, 0] else u0

    def reset_stats(self) -> None:
        """Clear the per-step statistics (``step_ms``, ``step_transitions``, ``step_iterations``)."""
        self.step_ms: list[float] = []
        self.step_transitions: list[int] = []
        self.step_iterations: list[int] = []

    # -- the contract gps-train uses ------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Figures of the steps planned so far: the ``planner``, ``final_cost`` (the window
        cost of the last plan; NaN before any step) and, once a step is planned,
        ``control_steps``, ``planning_transitions`` (all simulator transitions planning took),
        ms per control step (mean, median, max) against the control period, and transitions
        and iterations per step. (``gps-train`` adds the figures that appear only once the
        model acts after its reports' episodes.)"""
        ms = np.asarray(self.step_ms, dtype=float)
        dt = float(getattr(self.sim, "dt", np.nan)) if self.sim is not None else np.nan
        out: dict[str, Any] = {
            "horizon": None if self.horizon is None else int(self.horizon),
            "window": int(self.window), "planner": self.settings.planner,
            "final_cost": float(self.planner.cost) if self.planner is not None and self.step_ms
            else float("nan"),
            "env_steps": int(self.num_timesteps), "control_period_ms": 1e3 * dt}
        if ms.size:
            out.update(control_steps=int(ms.size), planning_transitions=int(self.num_timesteps),
                       ms_per_step_mean=float(ms.mean()), ms_per_step_median=float(np.median(ms)),
                       ms_per_step_max=float(ms.max()),
                       transitions_per_step=float(np.mean(self.step_transitions)),
                       iterations_per_step=float(np.mean(self.step_iterations)))
        return out

    def plot_data(self) -> dict[str, Any]:
        """The last plan (x (H+1, n), u (H, m)); empty before any step."""
        if self.planner is None or not self.step_ms:
            return {}
        return {"x": self.planner.x_plan, "u": self.planner.u_plan}

    # -- persistence ----------------------------------------------------------------------------
    def _get_arrays(self) -> dict[str, np.ndarray]:
        return {"init": self._init} if isinstance(self._init, np.ndarray) else {}

    def _extra_metadata(self) -> dict[str, Any]:
        return {"adapter_id": getattr(getattr(self, "_raw", None), "adapter_id", None),
                "state_dim": getattr(self, "state_dim", None),
                "action_dim": getattr(self, "action_dim", None)}

    def _set_arrays(self, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        res = metadata.get("results") or {}
        n, m = res.get("state_dim"), res.get("action_dim")
        if self.planner is not None and (n, m) != (self.state_dim, self.action_dim):
            raise ValueError(f"env has state/action dims ({self.state_dim}, {self.action_dim}) "
                             f"but the saved model has ({n}, {m})")
        if "init" in arrays:
            if np.asarray(arrays["init"]).dtype != np.float64:
                raise PolicyFileError(f"MPC file: array 'init' has dtype "
                                      f"{np.asarray(arrays['init']).dtype}, expected float64")
            init = np.asarray(arrays["init"], dtype=float)
            self._init = self._init_controls(init) if self.planner is not None else init

    @classmethod
    def load(cls, path: str | os.PathLike, env: Any = None, **kwargs: Any) -> MPC:
        """:meth:`BaseAlgorithm.load`; without ``env``, a model planned through a registered
        adapter (:data:`gpslab.adapters.ADAPTERS`) re-makes its env and adapter (only
        plain env kwargs are re-applied). A file written before the planning window had its own
        name keeps the window in ``horizon``: it is read as ``window``. Nothing from the file is
        executed."""
        _, meta = load_arrays(path, kind=cls.__name__)
        hyper = meta.get("hyperparameters") if isinstance(meta, dict) else None
        if isinstance(hyper, dict) and "horizon" in hyper and "window" not in hyper:
            kwargs.setdefault("window", hyper["horizon"])
            kwargs.setdefault("horizon", None)
        if env is None:
            adapter_id = ((meta.get("results") or {}).get("adapter_id")
                          if isinstance(meta, dict) else None)
            if adapter_id is not None:
                from gpslab.adapters import ADAPTERS, make_adapter
                from gpslab.algos.files import plain_value as _plain

                if adapter_id not in ADAPTERS or meta.get("env_id") != adapter_id:
                    raise PolicyFileError(f"{str(path)!r} names adapter {adapter_id!r}, which is "
                                          "not a registered adapter of its env; pass env=")
                saved = meta.get("env_kwargs") or {}
                env_kwargs = {k: v for k, v in saved.items() if isinstance(k, str) and _plain(v)
                              and k != "render_mode"} if isinstance(saved, dict) else {}
                env = make_adapter(adapter_id, **env_kwargs)
        return super().load(path, env=env, **kwargs)
