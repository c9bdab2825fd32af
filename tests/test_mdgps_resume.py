"""MDGPS training checkpoints: resume continues the interrupted run exactly; continuing
conditions start where the previous samples ended; the logger appends after a resume."""

from __future__ import annotations

import csv

import gymnasium
import numpy as np
import pytest
from conftest import edit_header  # tests/ is on sys.path
from safetensors.numpy import load_file

import gpslab  # noqa: F401
from gpslab.algos import MDGPS
from gpslab.serialization import PolicyFileError

T = 40
CONDS = np.array([[np.pi / 2 - 0.2, 0.0], [np.pi / 2 + 0.2, 0.0]])
SMALL = dict(samples_per_condition=3, policy_iterations=60, hidden=(16,), init="modelfree",
             min_samples_per_cluster=10, seed=3)


def make_env():
    return gymnasium.make("gpslab/Pendulum-track-state-v0", cost="time_varying", horizon=T,
                          max_torque=5.0)


def _stop_after(n):
    return lambda locals_, globals_: locals_["iteration"] < n - 1


@pytest.mark.parametrize("variant,on_policy", [("mdgps", False), ("trajopt", False),
                                               ("mdgps", True)])
def test_resume_equals_the_uninterrupted_run(tmp_path, variant, on_policy):
    env = make_env()
    full = MDGPS(env, CONDS, iterations=4, variant=variant, on_policy=on_policy,
                 **SMALL).learn()
    ck = tmp_path / "ck.safetensors"
    part = MDGPS(env, CONDS, iterations=4, variant=variant, on_policy=on_policy,
                 checkpoint=ck, **SMALL)
    part.learn(callback=_stop_after(2))  # "killed" after iteration 1
    assert part.iteration_count == 2
    res = MDGPS.resume(ck, env=make_env())
    assert res.iteration_count == 2 and res.num_timesteps == part.num_timesteps
    names = set(load_file(ck))
    # the previous models are refitted from the kept samples, never stored whole; an
    # on-policy MDGPS iteration reads no controller of the last one, so none is stored
    assert "train.samples.X" in names if variant == "mdgps" else "train.samples.X" not in names
    assert not any(k.startswith("train.prev") and k != "train.prev_obj" for k in names)
    assert any(k.startswith("train.ctrl") for k in names) != on_policy
    if variant == "mdgps":  # the rebuilt previous models are the ones the run had
        for (a, oa), (b, ob) in zip(res._prev, part._prev):
            assert oa == ob
            for key in ("fx", "fu", "fc", "dyn_cov", "x_ref", "x0_cov"):
                np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    res.learn()
    assert res.iteration_count == 4
    np.testing.assert_allclose([h["cost_mean"] for h in res.history],
                               [h["cost_mean"] for h in full.history], rtol=1e-9)
    np.testing.assert_allclose([h["kl"] for h in res.history],
                               [h["kl"] for h in full.history], rtol=1e-7, atol=1e-10)
    assert res.num_timesteps == full.num_timesteps
    obs = np.random.default_rng(0).normal(size=(7, 3))
    np.testing.assert_allclose(res.predict(obs)[0], full.predict(obs)[0], atol=1e-6)
    for a, b in zip(res.controllers, full.controllers):
        np.testing.assert_allclose(a.K, b.K, rtol=1e-7, atol=1e-9)


def test_a_policy_file_is_not_a_checkpoint(tmp_path):
    env = make_env()
    model = MDGPS(env, CONDS, iterations=1, **SMALL).learn()
    path = model.save(tmp_path / "policy")
    MDGPS.load(path)  # a policy file loads as a policy ...
    with pytest.raises(PolicyFileError, match="without training state"):
        MDGPS.resume(path, env=env)  # ... but holds no training state


def test_checkpoint_loads_as_a_policy(tmp_path):
    env = make_env()
    ck = tmp_path / "ck.safetensors"
    model = MDGPS(env, CONDS, iterations=1, checkpoint=ck, **SMALL).learn()
    loaded = MDGPS.load(ck)
    obs = np.random.default_rng(1).normal(size=(4, 3))
    np.testing.assert_allclose(loaded.predict(obs)[0], model.predict(obs)[0])


def test_continuing_conditions_start_where_samples_ended():
    env = make_env()
    model = MDGPS(env, CONDS, iterations=2, continue_conditions=True, **SMALL)
    assert model.x0s.shape == (4, 2)
    # model-free references stay at their start: the continuing ones start there at first
    np.testing.assert_allclose(model.x0s[2:], CONDS)
    seen = []

    def grab(locals_, globals_):
        seen.append(locals_["self"].x0s.copy())
        return True

    model.learn(callback=grab)
    # after every iteration the continuing starts are a final sampled state of their source
    # (different from the source's own start), and the given starts never move
    for x0s in seen:
        np.testing.assert_allclose(x0s[:2], CONDS)
        assert np.all(np.abs(x0s[2:] - CONDS) > 1e-6)
    assert not np.allclose(seen[0][2:], seen[1][2:])


def test_continuing_conditions_survive_resume(tmp_path):
    env = make_env()
    ck = tmp_path / "ck.safetensors"
    full = MDGPS(env, CONDS, iterations=3, continue_conditions=True, **SMALL).learn()
    part = MDGPS(env, CONDS, iterations=3, continue_conditions=True, checkpoint=ck, **SMALL)
    part.learn(callback=_stop_after(2))
    res = MDGPS.resume(ck, env=env).learn()
    np.testing.assert_allclose(res.x0s, full.x0s)
    np.testing.assert_allclose([h["cost_mean"] for h in res.history],
                               [h["cost_mean"] for h in full.history], rtol=1e-9)


def test_progress_csv_continues_after_resume(tmp_path):
    env = make_env()
    ck = tmp_path / "ck.safetensors"
    part = MDGPS(env, CONDS, iterations=3, checkpoint=ck, log_dir=tmp_path, **SMALL)
    part.learn(callback=_stop_after(2))
    part.logger.close()
    res = MDGPS.resume(ck, env=env, log_dir=tmp_path)
    res.learn()
    res.logger.close()
    rows = list(csv.DictReader((tmp_path / "progress.csv").open()))
    assert len(rows) == 3
    np.testing.assert_allclose([float(r["train/cost"]) for r in rows],
                               [h["cost_mean"] for h in res.history], rtol=1e-6)


@pytest.mark.parametrize("key,change,message", [
    ("train.eta", {"dtype": "I64"}, "dtype int64, expected float64"),
    ("train.ctrl1.K", {"dtype": "I64"}, "dtype int64, expected float64"),
])
def test_edited_checkpoint_headers_are_refused(tmp_path, key, change, message):
    env = make_env()
    ck = tmp_path / "ck.safetensors"
    MDGPS(env, CONDS, iterations=1, checkpoint=ck, **SMALL).learn()
    bad = tmp_path / "bad.safetensors"
    edit_header(ck, bad, key, **change)
    with pytest.raises(PolicyFileError, match=f"{key.replace('.', '[.]')}.*{message}"):
        MDGPS.resume(bad, env=env)


def test_checkpoint_with_a_reshaped_array_is_refused(tmp_path):
    env = make_env()
    ck = tmp_path / "ck.safetensors"
    MDGPS(env, CONDS, iterations=1, checkpoint=ck, **SMALL).learn()
    bad = tmp_path / "bad.safetensors"
    edit_header(ck, bad, "train.dual", shape=[2 * T])  # the same bytes, flattened
    with pytest.raises(PolicyFileError, match=r"train\.dual.*shape \(80,\), expected \(2, 40\)"):
        MDGPS.resume(bad, env=env)
