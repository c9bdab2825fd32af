"""The algorithm contract, proved end to end: an algorithm and an env defined only in this file
run through ``gps-train``'s own ``run`` (no edit to train.py), and the registry, the reports
and the checkpoint/resume of the base class serve them (docs/architecture.md's recipes)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from hydra import compose, initialize_config_module
from hydra.core.config_store import ConfigStore

from gpslab.algos.base import BaseAlgorithm
from gpslab.algos.registry import REGISTRY, available_algorithms, get_algorithm
from gpslab.costs import Cost
from gpslab.sampling import sample
from gpslab.settings import Settings, check_int, register
from gpslab.state_feedback import time_indices
from gpslab.validation import resolve_horizon

# -- an algorithm a user adds: open-loop random shooting ------------------------------------------


@dataclasses.dataclass(frozen=True)
class ShootingSettings(Settings):
    """``samples`` random control sequences, uniform within the limits; the best is kept."""

    horizon: int | None = None
    samples: int = 64

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "samples", check_int("samples", self.samples, 1))


class RandomShooting(BaseAlgorithm, name="random_shooting"):
    """The best of ``samples`` random open-loop control sequences from the env's start."""

    settings_class = ShootingSettings

    def __init__(self, env, *, settings=None, env_kwargs=None, seed=None, verbose=0,
                 log_dir=None, _init_setup_model=True, **options):
        self.settings = ShootingSettings.from_dict(settings.to_dict() if settings else {},
                                                   **options)
        super().__init__(env, env_kwargs=env_kwargs, seed=seed, verbose=verbose, log_dir=log_dir)
        self.u = None
        self.cost = float("nan")
        if self.sim is not None:
            self.horizon = resolve_horizon(self.settings.horizon, self.sim, self.env)

    def learn(self, total_timesteps=None, callback=None, progress_bar=False):
        sim, T, S = self.sim, self.horizon, self.settings.samples
        self.env.reset(seed=self.seed)
        x0 = sim.get_state()
        low, high = np.asarray(sim.action_low), np.asarray(sim.action_high)
        U = self.rng.uniform(low, high, size=(S, T, low.shape[0]))
        run = sample(sim, lambda x, t: U[:, t], x0[None], n_samples=S, horizon=T)
        best = int(np.argmin(run.cost[0]))
        self.u, self.cost = run.u[0, best], float(run.cost[0, best])
        return self

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=float)
        t = time_indices(state, episode_start, 1 if obs.ndim == 1 else obs.shape[0])
        a = self.controls_to_actions(self.u[np.minimum(t, len(self.u) - 1)])
        return (a[0] if obs.ndim == 1 else a), t + 1

    def progress(self):
        return {"done": int(self.u is not None), "total": 1, "unit": "iterations",
                "env_steps": int(self.num_timesteps)}

    def summary(self):
        return {"final_cost": self.cost, "env_steps": int(self.num_timesteps),
                "horizon": int(self.horizon)}

    def _get_arrays(self):
        return {"u": self.u}

    def _set_arrays(self, arrays, metadata):
        self.u = np.asarray(arrays["u"], dtype=float)


register("algo", "random_shooting", ShootingSettings, name="random_shooting")


# -- an env a user adds: a double integrator with a quadratic cost --------------------------------


class QuadraticCost(Cost):
    """0.5 (x' Q x + u' R u) dt per step, 0.5 x' Qf x at the end (its derivatives by the base
    class's finite differences)."""

    def __init__(self, Q, R, Qf, dt):
        self.Q, self.R, self.Qf, self.dt = Q, R, Qf, dt
        self.state_dim, self.action_dim = Q.shape[0], R.shape[0]

    def running(self, x, u, t):
        return 0.5 * self.dt * (np.einsum("bi,ij,bj->b", x, self.Q, x)
                                + np.einsum("bi,ij,bj->b", u, self.R, u))

    def terminal(self, x):
        x = np.atleast_2d(x)
        return 0.5 * np.einsum("bi,ij,bj->b", x, self.Qf, x)


class DoubleIntegrator(gymnasium.Env):
    """Position and velocity, force input, explicit Euler at ``dt``; reward = -cost."""

    metadata = {"render_modes": []}

    def __init__(self, horizon: int = 50, dt: float = 0.1):
        self.horizon, self.dt = int(horizon), float(dt)
        self.A = np.array([[1.0, dt], [0.0, 1.0]])
        self.B = np.array([[0.0], [dt]])
        self.state_dim, self.action_dim = 2, 1
        self.action_low, self.action_high = np.array([-50.0]), np.array([50.0])
        self.cost = QuadraticCost(np.eye(2), np.eye(1), 100.0 * np.eye(2), dt)
        self.cost.horizon = self.horizon
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (2,), np.float64)
        self.action_space = gymnasium.spaces.Box(-50.0, 50.0, (1,), np.float64)
        self.observation_is_state = True
        self._x, self._t = np.array([1.0, 0.0]), 0

    def get_state(self):
        return self._x.copy()

    def set_state(self, state):
        self._x = np.asarray(state, dtype=float).copy()

    def step_state(self, x, u):
        u = np.clip(u, self.action_low, self.action_high)
        return x @ self.A.T + u @ self.B.T

    def state_difference(self, x1, x0):
        return np.asarray(x1) - np.asarray(x0)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._x, self._t = np.array([1.0, 0.0]), 0
        return self._x.copy(), {"state": self._x.copy()}

    def step(self, action):
        u = np.asarray(action, dtype=float).reshape(1, 1)
        x = self._x[None]
        r = -float(self.cost.running(x, u, np.array([self._t]))[0])
        self._x = self.step_state(x, u)[0]
        self._t += 1
        if self._t >= self.horizon:
            r -= float(self.cost.terminal(self._x[None])[0])
        return self._x.copy(), r, False, self._t >= self.horizon, {}


ENV_ID = "gpslab_test/DoubleIntegrator-v0"
if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point=DoubleIntegrator)
ConfigStore.instance().store(group="env", name="double_integrator",
                             node={"id": ENV_ID, "kwargs": {"horizon": "${algo.horizon}"}})


def _config(*overrides: str):
    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        return compose("train", overrides=["name=contract", "verbose=0", *overrides])


def _lqr_cost(env: DoubleIntegrator, x0: np.ndarray) -> float:
    """The optimal cost of the finite-horizon LQ problem, by the Riccati recursion written
    out here (an independent reference to gpslab's backward pass)."""
    A, B, c = env.A, env.B, env.cost
    Q, R, P = c.Q * env.dt, c.R * env.dt, c.Qf
    for _ in range(env.horizon):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
    return float(0.5 * x0 @ P @ x0)


# -- the tests ------------------------------------------------------------------------------------


def test_registry_knows_the_builtin_and_added_algorithms():
    assert REGISTRY["random_shooting"] is RandomShooting
    assert {"ilqr", "mdgps", "mpc", "ppo", "random_shooting"} <= set(available_algorithms())
    assert get_algorithm("ilqr").name == "ilqr"  # imported on first lookup
    with pytest.raises(ValueError, match="algo.name must be one of .*'ilqr'"):
        get_algorithm("no_such_algorithm")


def test_an_added_algorithm_runs_through_gps_train(tmp_path):
    from gpslab.scripts.train import run

    cfg = _config("algo=random_shooting", "algo.samples=32", "seed=3")
    summary = run(cfg, tmp_path)
    assert summary["algo"] == "random_shooting"
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["final_cost"] == pytest.approx(summary["final_cost"])
    # every sampled transition was counted where the simulator was stepped
    assert summary["env_steps"] == 32 * 137
    # the kept controls replayed through the env's own step and reward give the same cost
    assert summary["closed_loop_cost"] == pytest.approx(summary["final_cost"], rel=1e-9)
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", horizon=137, cost="final_only",
                         max_torque=5.0)
    zero = get_algorithm("ilqr")(env, init="zeros", max_iter=1, seed=3)
    assert summary["final_cost"] < zero.cost_init  # better than doing nothing
    model = get_algorithm("random_shooting").load(summary["policy_path"], env=env)
    np.testing.assert_array_equal(model.u, RandomShooting.load(tmp_path / "policy.safetensors",
                                                              env=env).u)


def test_an_added_env_runs_through_gps_train_with_ilqr(tmp_path):
    from gpslab.scripts.train import run

    cfg = _config("~experiment", "env=double_integrator", "algo=ilqr", "algo.horizon=40",
                  "init=zeros")
    summary = run(cfg, tmp_path)
    env = DoubleIntegrator(horizon=40)
    optimum = _lqr_cost(env, np.array([1.0, 0.0]))
    assert summary["final_cost"] == pytest.approx(optimum, rel=1e-6)
    assert summary["closed_loop_cost"] == pytest.approx(optimum, rel=1e-6)
    assert Path(summary["policy_path"]).is_file()


def test_resume_of_an_algorithm_without_checkpoint_is_refused(tmp_path):
    from gpslab.algos.config import ConfigError
    from gpslab.scripts.train import run

    cfg = _config("algo=random_shooting", f"resume={tmp_path}")
    with pytest.raises(ConfigError, match="keeps no checkpoint"):
        run(cfg, tmp_path)
