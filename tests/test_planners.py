"""Kinodynamic RRT / SST planners (gpslab.algos.planners, thesis 3.5.3).

References are independent of the planners: goal reaching is checked by stepping the Gymnasium
env itself (``env.step``, not ``step_state``), the double integrator's dynamics are written out
here, and iLQR's cost is compared with the task cost of the planned trajectory.
"""

from __future__ import annotations

import csv
import dataclasses
import inspect
import json
import re
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest
import yaml
from omegaconf import OmegaConf

import gpslab  # noqa: F401  (registers the env ids)
from gpslab.algos.planners import PlanningError, plan, planned_cost
from gpslab.algos.planners import settings as planner_settings
from gpslab.algos.planners.settings import (
    SETTINGS,
    PlannerSettings,
    RRTSettings,
    SSTSettings,
    make_settings,
)
from gpslab.costs import Cost
from gpslab.trajectory import Trajectory

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
GOAL = np.array([np.pi, 0.0])
# seeds whose plans are found quickly (a few hundred tree extensions), keeping the tests fast
FAST = dict(rrt_ompl=3, rrt_numpy=1, sst=1)


def pendulum(horizon: int = 240):
    return gymnasium.make("gpslab/Pendulum-track-state-v0", cost="time_varying", horizon=horizon,
                          max_torque=5.0)


def weighted_distance(x, goal=GOAL, w=(1.0, 2 * np.pi / 14.0)):
    """The documented goal metric, written out: sum_i w_i |wrapped difference_i|."""
    e = np.array([(x[0] - goal[0] + np.pi) % (2 * np.pi) - np.pi, x[1] - goal[1]])
    return float(np.abs(e) @ np.asarray(w))


# ------------------------------------------------------------------ a tiny generic simulator ----
class _QuadCost(Cost):
    state_dim, action_dim, horizon = 4, 2, None

    def running(self, x, u, t):
        return 0.5 * 0.01 * np.sum(np.atleast_2d(u) ** 2, axis=1)

    def terminal(self, x):
        return 0.5 * np.sum((np.atleast_2d(x) - [1.0, 1.0, 0.0, 0.0]) ** 2, axis=1)


class DoubleIntegrator2D:
    """Planar point mass: x = (px, py, vx, vy), u = (ax, ay) in [-1, 1]^2, explicit Euler."""

    state_dim, action_dim, dt = 4, 2, 0.05
    action_low, action_high = -np.ones(2), np.ones(2)
    state_low = np.array([-0.5, -0.5, -1.0, -1.0])
    state_high = np.array([1.5, 1.5, 1.0, 1.0])
    goal = np.array([1.0, 1.0, 0.0, 0.0])

    def __init__(self):
        self.cost = _QuadCost()
        self._x = np.zeros(4)

    def get_state(self):
        return self._x.copy()

    def set_state(self, state):
        self._x = np.asarray(state, dtype=float).copy()

    def step_state(self, x, u):
        x, u = np.atleast_2d(x), np.clip(np.atleast_2d(u), -1.0, 1.0)
        return np.concatenate([x[:, :2] + self.dt * x[:, 2:], x[:, 2:] + self.dt * u], axis=1)

    def state_difference(self, x1, x0):
        return np.asarray(x1, dtype=float) - np.asarray(x0, dtype=float)


class NoBounds(DoubleIntegrator2D):
    state_low = state_high = None

    def __getattribute__(self, name):
        if name in ("state_low", "state_high"):
            raise AttributeError(name)
        return super().__getattribute__(name)


# ----------------------------------------------------------------------------- pendulum ----
@pytest.mark.parametrize("planner, backend, seed", [
    ("rrt", "ompl", FAST["rrt_ompl"]), ("rrt", "numpy", FAST["rrt_numpy"]),
    ("sst", "numpy", FAST["sst"])])
def test_reaches_goal_region_within_budget(planner, backend, seed):
    env = pendulum()
    traj = plan(env, planner, backend=backend, seed=seed, goal_tolerance=0.1,
                max_iterations=3000, time_budget=20.0, stop_on_first=True)
    assert isinstance(traj, Trajectory)
    info = traj.info
    assert info["solved"] and info["terminated_by"] == "solved"
    assert info["iterations"] <= 3000
    N = traj.horizon
    assert traj.x.shape == (N + 1, 2) and traj.u.shape == (N, 1) and traj.dt == pytest.approx(0.01)
    np.testing.assert_allclose(traj.x[0], [np.pi / 2, 0.0])
    assert np.all(np.abs(traj.u) <= 5.0)
    assert weighted_distance(traj.x[-1]) <= 0.1 + 1e-12
    assert info["goal_distance"] == pytest.approx(weighted_distance(traj.x[-1]))
    # the planner chose the horizon; |u| <= 5 cannot bring the pendulum within 0.1 of the goal
    # in much under 137 steps (iLQR with the final-only cost at N = 133 ends 0.165 away)
    assert 130 <= N <= 20 * info["segments"]


@pytest.mark.parametrize("planner, backend, seed", [
    ("rrt", "ompl", FAST["rrt_ompl"]), ("sst", "numpy", FAST["sst"])])
def test_replay_reproduces_states(planner, backend, seed):
    env = pendulum()
    sim = env.unwrapped
    traj = plan(env, planner, backend=backend, seed=seed, max_iterations=3000,
                stop_on_first=True)
    assert traj.info["replay_error"] <= 1e-12  # planner's node states == replayed states
    np.testing.assert_array_equal(traj.replay(sim), traj.x)
    # independently, through the Gymnasium API (clipping, wrapping and all)
    env.reset(options={"state": traj.x[0]})
    states = [traj.x[0]]
    for u in traj.u:
        *_, info = env.step(u)
        states.append(info["state"])
    np.testing.assert_allclose(np.array(states), traj.x, atol=1e-12, rtol=0)
    # controls are piecewise constant: at most one change per planned segment
    changes = np.count_nonzero(np.any(np.diff(traj.u, axis=0) != 0, axis=1))
    assert changes <= traj.info["segments"] - 1


@pytest.mark.parametrize("planner, backend", [("rrt", "ompl"), ("rrt", "numpy"), ("sst", "numpy")])
def test_deterministic_given_seed(planner, backend):
    env = pendulum()
    kw = dict(backend=backend, max_iterations=600, allow_approximate=True)
    a = plan(env, planner, seed=5, **kw)
    b = plan(env, planner, seed=5, **kw)
    c = plan(env, planner, seed=6, **kw)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.info["iterations"] == b.info["iterations"] and a.info["nodes"] == b.info["nodes"]
    assert a.u.shape != c.u.shape or not np.array_equal(a.u, c.u)


def test_ompl_deterministic_across_threads():
    # OMPL's seed generator is process-wide; concurrent plans must not interleave its draws
    env1, env2 = pendulum(), pendulum()
    ref = plan(env1, "rrt", seed=FAST["rrt_ompl"], max_iterations=3000)
    with ThreadPoolExecutor(2) as pool:
        futs = [pool.submit(plan, e, "rrt", seed=FAST["rrt_ompl"], max_iterations=3000)
                for e in (env1, env2)]
        outs = [f.result() for f in futs]
    for out in outs:
        np.testing.assert_array_equal(out.u, ref.u)


def test_ompl_deterministic_across_processes():
    code = textwrap.dedent(f"""
        import gymnasium, gpslab, numpy as np
        from gpslab.algos.planners import plan
        env = gymnasium.make("gpslab/Pendulum-track-state-v0", max_torque=5.0)
        plan(env, "rrt", seed=0, max_iterations=200, allow_approximate=True)  # RNG in use
        t = plan(env, "rrt", seed={FAST["rrt_ompl"]}, max_iterations=3000)
        print(t.horizon, repr(float(np.sum(t.u))))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout.split()
    ref = plan(pendulum(), "rrt", seed=FAST["rrt_ompl"], max_iterations=3000)
    assert int(out[0]) == ref.horizon and float(out[1]) == float(np.sum(ref.u))


def test_horizon_pads_with_zero_control_and_truncates():
    env = pendulum()
    base = plan(env, "rrt", seed=FAST["rrt_ompl"], max_iterations=3000)
    N = base.horizon
    longer = plan(env, "rrt", seed=FAST["rrt_ompl"], max_iterations=3000, horizon=N + 25)
    assert longer.horizon == N + 25 and longer.info["planned_steps"] == N
    np.testing.assert_array_equal(longer.u[:N], base.u)
    np.testing.assert_array_equal(longer.u[N:], 0.0)
    np.testing.assert_array_equal(longer.x[:N + 1], base.x)
    np.testing.assert_array_equal(longer.replay(env.unwrapped), longer.x)
    shorter = plan(env, "rrt", seed=FAST["rrt_ompl"], max_iterations=3000, horizon=N - 40)
    assert shorter.horizon == N - 40
    np.testing.assert_array_equal(shorter.x, base.x[:N - 39])


def test_ilqr_from_plan_does_not_increase_cost():
    from gpslab.algos import ILQR

    traj = plan(pendulum(), "rrt", seed=FAST["rrt_ompl"], max_iterations=3000)
    env = pendulum(horizon=traj.horizon)  # the planner chose N; the cost's (t/N)^2 uses it
    J_plan = planned_cost(env, traj)
    assert "cost" not in traj.info  # the planning env's cost horizon (240) was not N
    model = ILQR(env, horizon=traj.horizon, init=traj, x0=traj.x[0]).learn()
    assert model.cost_init == pytest.approx(J_plan, rel=1e-9)
    assert model.cost <= J_plan + 1e-9
    np.testing.assert_allclose(model.x_init, traj.x, atol=1e-9)
    err = env.unwrapped.state_difference(model.x_bar[-1], GOAL)
    assert np.all(np.abs(err) < [0.1, 0.5])


def test_planned_cost_refuses_other_horizon():
    traj = plan(pendulum(), "rrt", seed=FAST["rrt_ompl"], max_iterations=3000)
    with pytest.raises(ValueError, match="horizon"):
        planned_cost(pendulum(horizon=traj.horizon + 1), traj)


def test_angle_detection_and_default_bounds():
    traj = plan(pendulum(), "rrt", seed=FAST["rrt_ompl"], max_iterations=3000)
    # weights 2 pi / range: theta range 2 pi, theta_dot range 2 * max_speed = 14
    np.testing.assert_allclose(traj.info["goal_weights"], [1.0, 2 * np.pi / 14])


# ------------------------------------------------------------------------- bad settings ----
@pytest.mark.parametrize("kwargs, match", [
    (dict(goal=(np.pi, 10.0)), "goal .* outside the state bounds in coordinate 1"),
    (dict(start=(0.0, -8.0)), "start .* outside the state bounds"),
    (dict(time_budget=0.0), r"time_budget must be a finite number in \(0.0, inf\), got 0.0"),
    (dict(time_budget=-1.0), "time_budget"),
    (dict(max_iterations=0), "max_iterations must be an integer >= 1"),
    (dict(goal_tolerance=0.0), "goal_tolerance"),
    (dict(goal_bias=1.5), "goal_bias"),
    (dict(min_duration=5, max_duration=2), r"max_duration \(2\) must be >= min_duration \(5\)"),
    (dict(min_duration=0), "min_duration"),
    (dict(horizon=0), "horizon"),
    (dict(goal=(1.0, 2.0, 3.0)), "goal must have shape"),
    (dict(state_bounds=[[-1, -1], [1, -2]]), "low < high"),
    (dict(goal_weights=(0.0, 0.0)), "goal_weights"),
    (dict(backend="scipy"), "backend must be one of"),
    (dict(planner="prm"), "planner must be one of"),
    (dict(max_iterations="abc"), "max_iterations must be an integer >= 1, got 'abc'"),
    (dict(angle_dims=[2]), r"angle_dims entries must be in \[0, 2\)"),
    (dict(state_bounds=[[-1, -1, -1], [1, 1, 1]]), "state_bounds must have shape"),
    (dict(selection_radius=0.3), "SST-only"),
    (dict(bogus=1), r"unknown key\(s\) \['bogus'\]"),
])
def test_bad_settings_raise(kwargs, match):
    kwargs = dict(kwargs)
    planner = kwargs.pop("planner", "rrt")
    with pytest.raises(ValueError, match=match):
        plan(pendulum(), planner, **kwargs)


def test_sst_with_ompl_backend_explains_why_not():
    with pytest.raises(ValueError, match="no constructor"):
        plan(pendulum(), "sst", backend="ompl")


def test_budget_exhausted_raises_or_returns_approximate():
    env = pendulum()
    with pytest.raises(PlanningError, match="no trajectory into the goal region"):
        plan(env, "rrt", seed=0, max_iterations=5)
    traj = plan(env, "rrt", seed=0, max_iterations=5, allow_approximate=True)
    assert not traj.info["solved"] and traj.info["terminated_by"] == "iterations"
    assert traj.info["iterations"] == 5  # the budget is spent exactly, not approximately
    assert traj.info["goal_distance"] == pytest.approx(weighted_distance(traj.x[-1]))
    assert weighted_distance(traj.x[-1]) > 0.1
    np.testing.assert_array_equal(traj.replay(env.unwrapped), traj.x)


@pytest.mark.parametrize("backend", ["ompl", "numpy"])
def test_wall_clock_cap(backend):
    traj = plan(pendulum(), "rrt", backend=backend, seed=0, time_budget=1e-9,
                allow_approximate=True)
    assert traj.info["terminated_by"] == "time" and traj.info["iterations"] <= 1


# ------------------------------------------------------------- generic over simulators ----
@pytest.mark.parametrize("planner, backend", [("rrt", "ompl"), ("rrt", "numpy"), ("sst", "numpy")])
def test_double_integrator_with_obstacle(planner, backend):
    sim = DoubleIntegrator2D()

    def free(x):  # a disk obstacle on the straight line from start to goal
        return np.hypot(x[:, 0] - 0.5, x[:, 1] - 0.5) > 0.25

    traj = plan(sim, planner, backend=backend, seed=0, goal_tolerance=1.0, max_iterations=4000,
                valid_fn=free, stop_on_first=True)
    assert traj.info["solved"]
    assert traj.x.shape[1] == 4 and traj.u.shape[1] == 2 and traj.dt == 0.05
    # independent dynamics: explicit Euler written out here
    x = traj.x[0].copy()
    for t, u in enumerate(traj.u):
        x = np.r_[x[:2] + 0.05 * x[2:], x[2:] + 0.05 * u]
        np.testing.assert_allclose(x, traj.x[t + 1], atol=1e-12)
    assert np.all(free(traj.x))
    assert np.all((traj.x >= sim.state_low - 1e-12) & (traj.x <= sim.state_high + 1e-12))
    w = 2 * np.pi / (sim.state_high - sim.state_low)
    assert np.abs(traj.x[-1] - sim.goal) @ w <= 1.0 + 1e-12
    # horizon-free cost: the plan's cost is reported; _QuadCost written out
    J = 0.5 * 0.01 * np.sum(traj.u ** 2) + 0.5 * np.sum((traj.x[-1] - sim.goal) ** 2)
    assert traj.info["cost"] == pytest.approx(J, rel=1e-12)


def test_double_integrator_needs_bounds():
    sim = NoBounds()
    with pytest.raises(ValueError, match="state_bounds is required"):
        plan(sim, "rrt")
    traj = plan(sim, "rrt", backend="numpy", seed=0, goal_tolerance=1.0, max_iterations=4000,
                state_bounds=(DoubleIntegrator2D.state_low, DoubleIntegrator2D.state_high))
    assert traj.info["solved"]


def test_initialisation_study_writes_tables_and_figures(tmp_path):
    from gpslab.scripts.planner_study import run_initialisation_study

    res = run_initialisation_study(
        tmp_path, cases=[dict(name="c", label="quick", planner="rrt", seed=FAST["rrt_ompl"])],
        seeds=[FAST["rrt_ompl"]], plan_kwargs=dict(max_iterations=3000, stop_on_first=True))
    (case,) = res["cases"]
    assert case["J_final"] <= case["J_init"] and case["N"] >= 137
    assert [s["init"] for s in res["summary"]] == ["rrt", "sst", "zeros@N_rrt", "zeros@N_sst"]
    # success counts recomputed from the sweep rows with the documented criterion
    # (|wrapped theta error| < 0.1 rad and |theta_dot error| < 0.5 rad/s, docs/planners.md)
    csv_rows = {r["init"]: r for r in csv.DictReader((tmp_path / "summary.csv").open())}
    for s in res["summary"]:
        rows = [r for r in res["sweep"] if r["init"] == s["init"]]
        ok = sum(r["N"] is not None and abs(r["err_theta"]) < 0.1
                 and abs(r["err_theta_dot"]) < 0.5 for r in rows)
        assert (s["runs"], s["successes"]) == (len(rows), ok)
        assert s["success_rate"] == ok / len(rows)
        assert int(csv_rows[s["init"]]["successes"]) == ok
    # the bar the docs report: iLQR from every plan reaches the goal
    rate = {s["init"]: s["success_rate"] for s in res["summary"]}
    assert rate["rrt"] == 1.0 and rate["sst"] == 1.0
    for f in res["files"] + res["figures"]:
        assert f.exists() and f.stat().st_size > 0
    assert {f.name for f in res["figures"]} == {"c_phase.png", "c_control.png"}
    header = (tmp_path / "cases.csv").read_text().splitlines()[0].split(",")
    assert {"J_init", "J_final", "err_theta", "err_theta_dot", "success"} <= set(header)


@pytest.mark.slow
def test_sst_improves_on_its_first_solution():
    env = pendulum()
    # a generous wall-clock cap: the iteration budget must decide even on a slow, busy machine
    first = plan(env, "sst", seed=0, max_iterations=20_000, stop_on_first=True, time_budget=600.0)
    full = plan(env, "sst", seed=0, max_iterations=20_000, time_budget=600.0)
    assert full.info["terminated_by"] == "iterations" and full.info["solved"]
    assert full.horizon <= first.horizon
    assert full.horizon < 170  # near the 137-step minimum-time swing-up


# ------------------------------------------------------------------ settings, defined once ----
# Wrong types and wrong values for every field; the test below fails when a field is added
# without cases here.
BAD_VALUES = {
    "goal_tolerance": [0.0, -1.0, "abc", None, float("nan"), True],
    "goal_weights": ["abc", 3.0, [], [0.0, 0.0], [-1.0, 1.0], [1.0, "x"]],
    "max_iterations": ["abc", 0, 2.5, True, None],
    "time_budget": [0.0, -1.0, "abc", float("inf"), None],
    "horizon": [0, "abc", 1.5, True],
    "goal_bias": [1.5, -0.1, "abc", None],
    "min_duration": [0, "abc", 1.5, None],
    "max_duration": [0, "abc", 2.5, None],
    "state_bounds": ["abc", [[0.0, 1.0]], [[0.0], [1.0, 2.0]], [[0.0, "a"], [1.0, 2.0]],
                     [[0.0, float("nan")], [1.0, 2.0]]],
    "angle_dims": ["abc", 3, [-1], [0.5]],
    "backend": ["scipy", 3, None, True],
    "stop_on_first": ["yes", 1, None],
    "intermediate_states": ["yes", 0],
    "batch_size": [0, "abc", 2.5, None],
    "allow_approximate": ["no", 0, None],
    "selection_radius": [0.0, -1.0, "abc"],
    "pruning_radius": [0.0, "abc", float("inf")],
}
_BAD_CASES = [(cls, key, v) for cls in (RRTSettings, SSTSettings) for key in cls.field_names()
              for v in BAD_VALUES.get(key, [])]


def test_every_settings_field_has_bad_value_cases():
    fields = set(RRTSettings.field_names()) | set(SSTSettings.field_names())
    assert set(BAD_VALUES) == fields
    assert set(SSTSettings.field_names()) - set(RRTSettings.field_names()) == {
        "selection_radius", "pruning_radius"}


@pytest.mark.parametrize("cls, key, value", _BAD_CASES,
                         ids=[f"{c.planner}-{k}-{v!r}" for c, k, v in _BAD_CASES])
def test_settings_reject_bad_value_naming_key(cls, key, value):
    with pytest.raises(ValueError, match=rf"^{re.escape(key)}(?![a-z_])") as err:
        cls(**{key: value})
    assert repr(value) in str(err.value) or key in ("goal_weights", "state_bounds", "angle_dims")
    # from_dict (Hydra nodes, policy files) prefixes the path it is given
    with pytest.raises(ValueError, match=rf"^init\.{re.escape(key)}"):
        cls.from_dict({key: value}, where="init.")


def test_settings_cross_field_and_planner_checks():
    with pytest.raises(ValueError, match=r"^max_duration \(3\) must be >= min_duration \(4\)"):
        RRTSettings(min_duration=4, max_duration=3)
    with pytest.raises(ValueError, match="no constructor"):
        SSTSettings(backend="ompl")
    with pytest.raises(TypeError, match="shared base"):
        PlannerSettings()
    with pytest.raises(ValueError, match="^selection_radius is an SST-only option"):
        make_settings("rrt", selection_radius=0.2)
    with pytest.raises(ValueError, match="settings must be a SSTSettings"):
        make_settings("sst", RRTSettings())
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['kind'\]"):
        make_settings("rrt", {"kind": "rrt"})


def test_settings_normalise_types():
    s = RRTSettings(max_iterations=137.0, goal_tolerance=1, goal_weights=np.array([1.0, 0.5]),
                    state_bounds=(np.array([-1.0, -2.0]), np.array([1.0, 2.0])),
                    angle_dims=np.array([0]))
    assert type(s.max_iterations) is int and s.max_iterations == 137
    assert type(s.goal_tolerance) is float
    assert s.goal_weights == (1.0, 0.5) and s.angle_dims == (0,)
    assert s.state_bounds == ((-1.0, -2.0), (1.0, 2.0))
    hash(s)  # frozen and hashable: usable as a cache key


@pytest.mark.parametrize("settings", [
    RRTSettings(), SSTSettings(),
    RRTSettings(goal_tolerance=0.05, goal_weights=[1.0, 0.2], max_iterations=500, horizon=150,
                state_bounds=[[-3.0, -7.0], [3.0, 7.0]], angle_dims=[0], backend="numpy",
                stop_on_first=False, intermediate_states=True, batch_size=4,
                allow_approximate=True),
    SSTSettings(selection_radius=0.3, pruning_radius=0.02, time_budget=5.0, goal_bias=0.0),
])
def test_settings_round_trip_through_json(settings):
    d = settings.to_dict()
    assert list(d) == list(type(settings).field_names())
    back = type(settings).from_dict(json.loads(json.dumps(d)))
    assert back == settings and back.to_dict() == d


def _yaml_overrides(planner):
    node = OmegaConf.to_container(OmegaConf.load(CONFIGS / "init" / f"{planner}.yaml"))
    assert node.pop("defaults") == [f"{planner}_settings", "_self_"]
    return node


@pytest.mark.parametrize("planner", ["rrt", "sst"])
def test_init_yaml_keeps_only_what_differs_from_the_dataclass(planner):
    defaults = SETTINGS[planner]().to_dict()
    for key, value in _yaml_overrides(planner).items():
        assert key in defaults, f"{planner}.yaml sets {key!r}, which is no {planner} option"
        assert value != defaults[key], f"{planner}.yaml repeats the default of {key!r}"


@pytest.mark.parametrize("overrides, planner", [
    (["init=rrt"], "rrt"),
    (["experiment=init_planner"], "rrt"),
    (["experiment=init_planner", "init=sst"], "sst"),
    (["init=sst", "init.goal_tolerance=0.05", "init.max_iterations=500"], "sst"),
])
def test_composed_init_node_is_dataclass_defaults_plus_overrides(overrides, planner):
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="gpslab.configs", version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    node = OmegaConf.to_container(cfg.init, resolve=True)
    cli = {o.split("=")[0].removeprefix("init."): yaml.safe_load(o.split("=")[1])
           for o in overrides if o.startswith("init.")}
    changes = {**_yaml_overrides(planner), **cli}
    cls = SETTINGS[planner]
    assert node == {"kind": planner, **cls().to_dict(), **changes}
    # what gps-train passes to plan() builds exactly these settings
    node.pop("kind")
    assert make_settings(planner, node) == cls(**changes)


def test_plan_signature_lists_every_option():
    # gps-train checks init keys against inspect.signature(plan)
    params = inspect.signature(plan).parameters
    for cls in SETTINGS.values():
        for name in cls.field_names():
            assert params[name].kind is inspect.Parameter.KEYWORD_ONLY
    assert {"start", "goal", "seed", "settings", "valid_fn"} <= set(params)


def test_plan_without_options_uses_the_settings_defaults(monkeypatch):
    env = pendulum()
    seed = FAST["rrt_ompl"]
    traj = plan(env, "rrt", seed=seed)
    assert traj.info["settings"] == RRTSettings().to_dict()
    assert traj.info["terminated_by"] == "solved"  # stop_on_first defaults to True for RRT
    for same in (plan(env, "rrt", seed=seed, settings=RRTSettings()),
                 plan(env, "rrt", seed=seed, **RRTSettings().to_dict())):
        np.testing.assert_array_equal(same.u, traj.u)
    # SST's own default: keep going after the first solution until the budget is spent
    sst = plan(env, "sst", seed=FAST["sst"], max_iterations=400, allow_approximate=True)
    assert sst.info["settings"] == SSTSettings(max_iterations=400,
                                               allow_approximate=True).to_dict()
    assert sst.info["terminated_by"] == "iterations" and sst.info["iterations"] == 400

    # the defaults live only in the class: change the class and plan() follows
    @dataclasses.dataclass(frozen=True)
    class Tiny(RRTSettings):
        max_iterations: Any = 5
        allow_approximate: Any = True

    monkeypatch.setattr(planner_settings, "SETTINGS", {"rrt": Tiny, "sst": SSTSettings})
    tiny = plan(env, "rrt", seed=seed)
    assert tiny.info["iterations"] == 5 and not tiny.info["solved"]


def test_settings_module_is_light():
    code = textwrap.dedent("""
        import sys
        from gpslab.algos.planners.settings import register_configs
        register_configs()
        heavy = [m for m in ("ompl", "numba", "torch", "scipy") if m in sys.modules]
        print(heavy)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout.strip()
    assert out == "[]"


@pytest.mark.parametrize("backend", ["ompl", "numpy"])
def test_plan_counts_its_transitions(backend, step_state_counter):
    env = pendulum()
    sim = step_state_counter(env.unwrapped)
    traj = plan(env, "rrt", backend=backend, seed=0)
    # tree growth goes through step_state; the replay of the plan runs on the compiled step
    assert traj.info["transitions"] == sim.rows_evaluated + traj.horizon
