"""Tests of the iLQR vs crocoddyl benchmark (scripts/bench_ilqr.py): the crocoddyl problem is
the gpslab problem, the benchmark's reported numbers are the solvers' own and agree with an
independent replay, and gpslab's ILQR reaches crocoddyl's cost (+1%). No timing assertions
(the speed target is shown by running the script, see docs/benchmarks.md)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

crocoddyl = pytest.importorskip("crocoddyl")
pytest.importorskip("pinocchio")

from gpslab.algos import ILQR  # noqa: E402
from gpslab.scripts import bench_ilqr  # noqa: E402
from gpslab.trajectory import open_loop_states  # noqa: E402
from gpslab.validation import wrap_angle  # noqa: E402

N, U_MAX = 137, 5.0


@pytest.fixture(scope="module")
def env():
    return bench_ilqr.make_env(horizon=N, max_torque=U_MAX)


@pytest.fixture(scope="module")
def croc(env):
    return bench_ilqr.CrocoddylPendulum(env)


@pytest.fixture(scope="module")
def results():
    """The whole benchmark, small: one cold and two warm solves per side."""
    return bench_ilqr.run_benchmark(repeats=2, horizon=N, max_torque=U_MAX)


def _states(env, us):
    sim = env.unwrapped
    return open_loop_states(sim, sim.start, np.asarray(us, dtype=float).reshape(-1, 1))


# -------------------------------------------------------------- the problem is the same ----
def test_one_step_dynamics_match_env(env, croc):
    """crocoddyl's Euler step == env.step_state (fails with crocoddyl 3.2.1 + pin 4.1.0)."""
    rng = np.random.default_rng(1)
    x = np.stack([rng.uniform(-np.pi, np.pi, 50), rng.uniform(-6.0, 6.0, 50)], axis=1)
    u = rng.uniform(-U_MAX, U_MAX, (50, 1))
    ref = env.unwrapped.step_state(x, u)
    got = croc.step(x, u)
    assert np.abs(env.unwrapped.state_difference(got, ref)).max() < 1e-12
    # gravity acts: hanging at rest is an equilibrium, horizontal at rest falls at g
    acc = croc.acceleration(np.array([[0.0, 0.0], [np.pi / 2, 0.0]]), np.zeros((2, 1)))
    np.testing.assert_allclose(acc, [0.0, -9.81], atol=1e-12)


def test_rollout_matches_env_replay(env, croc):
    rng = np.random.default_rng(2)
    us = rng.uniform(-U_MAX, U_MAX, (N, 1))
    xg = _states(env, us)
    xc = croc.rollout(us)
    assert np.abs(xg[:, 1]).max() < env.unwrapped.physics.max_speed  # clip not active
    assert np.abs(env.unwrapped.state_difference(xc, xg)).max() < 1e-9


def test_cost_matches_env_cost(env, croc):
    """crocoddyl's running (x dt) and terminal costs == env.cost on a random control sequence."""
    rng = np.random.default_rng(3)
    us = rng.uniform(-U_MAX, U_MAX, (N, 1))
    xs = _states(env, us)
    cost = env.unwrapped.cost
    run_g = cost.running(xs[:-1], us, np.arange(N)).sum()
    term_g = cost.terminal(xs[-1:])[0]
    run_c, term_c = croc.cost_terms(xs, us)
    assert run_c == pytest.approx(0.01 * 0.01 / 2 * np.sum(us**2), rel=1e-12)
    assert run_c == pytest.approx(run_g, rel=1e-12)
    assert term_c == pytest.approx(term_g, rel=1e-12)
    assert run_c + term_c == pytest.approx(cost.total(xs, us), rel=1e-12)


def test_verification_passes(env, croc):
    v = bench_ilqr.verify_crocoddyl(env, croc)
    assert bench_ilqr.check_verification(v) == []
    assert max(v["step_max_err"], v["accel_max_err"], v["rollout_max_err"]) < 1e-12


def test_verification_catches_missing_gravity(env, monkeypatch):
    """The pin 4.1.0 failure (no gravity) is flagged, and the benchmark refuses to run on it."""
    weightless = gymnasium.make(bench_ilqr.ENV_ID, cost="final_only", horizon=N,
                                max_torque=U_MAX, g=0.0)
    bad = bench_ilqr.CrocoddylPendulum(weightless)
    v = bench_ilqr.verify_crocoddyl(env, bad)
    failed = bench_ilqr.check_verification(v)
    assert {"step_max_err", "accel_max_err", "rollout_max_err"} <= set(failed)

    monkeypatch.setattr(bench_ilqr, "CrocoddylPendulum", lambda _env, nthreads=1: bad)
    with pytest.raises(RuntimeError, match="dynamics disagree"):
        bench_ilqr.run_benchmark(repeats=1)


def test_crocoddyl_reference_solution(croc, env):
    """Box-FDDP from zero controls: the known ~0.264 swing-up, long way round, within limits."""
    res = bench_ilqr.solve_crocoddyl(croc)
    assert res["converged"]
    us = res["us"]
    assert np.abs(us).max() <= U_MAX + 1e-12
    xs = _states(env, us)
    assert env.unwrapped.cost.total(xs, us) == pytest.approx(res["own_cost"], rel=1e-9)
    assert 0.25 < res["own_cost"] < 0.28
    # long way round: swings down through the bottom (theta = 0) before reaching upright
    assert np.abs(xs[:, 0]).min() < 0.2


# ------------------------------------------------------- the benchmark's reported numbers ----
def test_reported_costs_equal_independent_replay(results, env):
    """Each side's reported cost (and its final-state figures) is ``env.cost.total`` of its
    controls replayed here, and the solver's own cost agrees with it."""
    assert results["gpslab"] is not None, results["gpslab_error"]
    sim = env.unwrapped
    for side in ("gpslab", "crocoddyl"):
        r = results[side]
        us = np.asarray(r["us"]).reshape(-1, 1)
        assert us.shape == (N, 1)
        xs = _states(env, us)
        J = float(sim.cost.total(xs, us))
        assert r["cost"] == pytest.approx(J, rel=1e-12), side
        assert r["own_cost"] == pytest.approx(J, rel=1e-9), side
        assert r["final_angle_err"] == pytest.approx(float(wrap_angle(xs[-1, 0] - np.pi)),
                                                     abs=1e-12)
        assert r["final_speed"] == pytest.approx(xs[-1, 1], abs=1e-12)
        assert r["max_abs_speed"] == pytest.approx(np.abs(xs[:, 1]).max(), abs=1e-12)
        assert np.abs(us).max() <= U_MAX + 1e-9
    g, c = results["gpslab"]["cost"], results["crocoddyl"]["cost"]
    assert g <= bench_ilqr.COST_TARGET * c, f"gpslab cost {g:.6f} > 1.01 x crocoddyl {c:.6f}"
    assert results["cost_target_met"]


def test_reported_iterations_are_the_solvers_own(results, env, croc):
    """Solved again here, directly through each solver's API: same iterations, controls, cost."""
    solver = crocoddyl.SolverBoxFDDP(croc.problem)
    us0 = [np.zeros(1) for _ in range(N)]
    assert solver.solve(croc.problem.rollout(us0), us0, bench_ilqr.DEFAULT_MAX_ITER, True)
    c = results["crocoddyl"]
    assert c["iterations"] == solver.iter
    assert c["own_cost"] == pytest.approx(solver.cost, rel=1e-12)
    np.testing.assert_allclose(np.asarray(c["us"]), np.array(solver.us).ravel(), atol=1e-12)

    model = ILQR(env, init="zeros", control_limits="boxqp",
                 max_iter=bench_ilqr.DEFAULT_MAX_ITER).learn()
    g = results["gpslab"]
    assert model.converged and g["converged"]
    assert g["iterations"] == model.n_iter
    assert g["own_cost"] == pytest.approx(model.cost, rel=1e-12)
    np.testing.assert_allclose(np.asarray(g["us"]), model.u_bar.ravel(), atol=1e-12)
    # the warm solves all returned the same controls
    assert g["deterministic"] and c["deterministic"]


def test_reported_verification_is_small_and_on_the_solution(results):
    v = results["verification"]
    assert results["verification_failed"] == []
    assert max(v["step_max_err"], v["accel_max_err"], v["rollout_max_err"]) < 1e-12
    assert max(val for k, val in v.items() if k.endswith("rel_err")) < 1e-12
    # the solution check ran on crocoddyl's reported controls
    assert v["solution_gpslab_cost"] == pytest.approx(results["crocoddyl"]["cost"], rel=1e-12)


def test_table_columns_follow_the_header(results):
    """The Markdown table puts each solver's numbers under its own name."""
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in bench_ilqr.format_table(results).splitlines() if line.startswith("| ")}
    assert rows[""] == ["gpslab ILQR (boxqp)", "crocoddyl Box-FDDP"]
    assert rows["iterations"] == [str(results[s]["iterations"]) for s in ("gpslab", "crocoddyl")]


def test_cli_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        bench_ilqr.main(["--repeats", "0"])
    assert "--repeats" in capsys.readouterr().err


def test_horizon_sweep_reports_each_horizon_with_both_solvers_costs(tmp_path, capsys):
    """``--horizons``: one row per horizon; gpslab's cost at most crocoddyl's + 1 % at each,
    and the costs are those of an independent replay of a direct solve."""
    out = tmp_path / "sweep.json"
    assert bench_ilqr.main(["--repeats", "1", "--horizons", "78", "240", "--json",
                            str(out)]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| ") and
            ln.split("|")[1].strip().isdigit()]
    assert [int(r.split("|")[1]) for r in rows] == [78, 240]
    for r in rows:
        g_cost, c_cost = (float(c) for c in r.split("|")[2:4])
        assert g_cost <= 1.01 * c_cost
    env = bench_ilqr.make_env(horizon=78, max_torque=U_MAX)
    direct = bench_ilqr.solve_gpslab(env)
    replay = env.unwrapped.cost.total(_states(env, direct["us"]), direct["us"])
    assert float(rows[0].split("|")[2]) == pytest.approx(replay, rel=1e-5)
