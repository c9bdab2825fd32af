"""Tests of the iLQR vs crocoddyl benchmark (scripts/bench_ilqr.py): the crocoddyl problem is
the gpslab problem, and gpslab's ILQR reaches crocoddyl's cost (+1%). No timing assertions."""

from __future__ import annotations

import json

import numpy as np
import pytest

crocoddyl = pytest.importorskip("crocoddyl")
pytest.importorskip("pinocchio")

from gpslab.scripts import bench_ilqr  # noqa: E402


@pytest.fixture(scope="module")
def env():
    return bench_ilqr.make_env(horizon=137, max_torque=5.0)


@pytest.fixture(scope="module")
def croc(env):
    return bench_ilqr.CrocoddylPendulum(env)


def _wrapped_abs_err(a, b):
    d = np.asarray(a) - np.asarray(b)
    d[..., 0] = (d[..., 0] + np.pi) % (2 * np.pi) - np.pi
    return np.abs(d)


def test_one_step_dynamics_match_env(env, croc):
    """crocoddyl's Euler step == env.step_state (fails with crocoddyl 3.2.1 + pin 4.1.0)."""
    rng = np.random.default_rng(1)
    x = np.stack([rng.uniform(-np.pi, np.pi, 50), rng.uniform(-6.0, 6.0, 50)], axis=1)
    u = rng.uniform(-5.0, 5.0, (50, 1))
    ref = env.unwrapped.step_state(x, u)
    got = croc.step(x, u)
    assert _wrapped_abs_err(got, ref).max() < 1e-12
    # gravity acts: hanging at rest is an equilibrium, horizontal at rest falls at g
    acc = croc.acceleration(np.array([[0.0, 0.0], [np.pi / 2, 0.0]]), np.zeros((2, 1)))
    np.testing.assert_allclose(acc, [0.0, -9.81], atol=1e-12)


def test_rollout_matches_env_replay(env, croc):
    rng = np.random.default_rng(2)
    us = rng.uniform(-5.0, 5.0, (137, 1))
    xg = bench_ilqr.replay(env, us)
    xc = croc.rollout(us)
    assert np.abs(xg[:, 1]).max() < env.unwrapped.physics.max_speed  # clip not active
    assert _wrapped_abs_err(xc, xg).max() < 1e-9


def test_cost_matches_env_cost(env, croc):
    """crocoddyl's running (x dt) and terminal costs == env.cost on a random control sequence."""
    rng = np.random.default_rng(3)
    us = rng.uniform(-5.0, 5.0, (137, 1))
    xs = bench_ilqr.replay(env, us)
    cost = env.unwrapped.cost
    run_g = cost.running(xs[:-1], us, np.arange(137)).sum()
    term_g = cost.terminal(xs[-1:])[0]
    run_c, term_c = croc.cost_terms(xs, us)
    assert run_c == pytest.approx(0.01 * 0.01 / 2 * np.sum(us**2), rel=1e-12)
    assert run_c == pytest.approx(run_g, rel=1e-12)
    assert term_c == pytest.approx(term_g, rel=1e-12)
    assert run_c + term_c == pytest.approx(cost.total(xs, us), rel=1e-12)


def test_verification_passes(env, croc):
    v = bench_ilqr.verify_crocoddyl(env, croc)
    assert bench_ilqr.check_verification(v) == []


def test_crocoddyl_reference_solution(croc, env):
    """Box-FDDP from zero controls: the known ~0.264 swing-up, long way round, within limits."""
    res = bench_ilqr.solve_crocoddyl(croc)
    assert res["converged"]
    us = res["us"]
    assert np.abs(us).max() <= 5.0 + 1e-12
    xs = bench_ilqr.replay(env, us)
    assert env.unwrapped.cost.total(xs, us) == pytest.approx(res["own_cost"], rel=1e-9)
    assert 0.25 < res["own_cost"] < 0.28
    # long way round: swings down through the bottom (theta = 0) before reaching upright
    assert np.abs(xs[:, 0]).min() < 0.2


def test_benchmark_gpslab_reaches_crocoddyl_cost(tmp_path):
    """The full benchmark (repeats=1): both sides finite, gpslab's cost <= 1.01 x crocoddyl's."""
    results = bench_ilqr.run_benchmark(repeats=1)
    assert results["gpslab"] is not None, results["gpslab_error"]
    assert results["verification_failed"] == []
    g, c = results["gpslab"], results["crocoddyl"]
    for r in (g, c):
        assert np.isfinite(r["cost"]) and r["iterations"] >= 1
        assert np.abs(r["us"]).max() <= 5.0 + 1e-9
    assert g["cost"] <= bench_ilqr.COST_TARGET * c["cost"], (
        f"gpslab cost {g['cost']:.6f} > 1.01 x crocoddyl {c['cost']:.6f}")
    text = bench_ilqr.format_table(results)
    assert "gpslab ILQR" in text and "crocoddyl Box-FDDP" in text
    path = tmp_path / "bench.json"
    path.write_text(json.dumps(results, default=float))
    assert json.loads(path.read_text())["crocoddyl"]["iterations"] == c["iterations"]


def test_cli_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        bench_ilqr.main(["--repeats", "0"])
    assert "--repeats" in capsys.readouterr().err
