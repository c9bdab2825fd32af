"""Domain randomisation of gpslab/SUPERball-MJCF-v0 (gpslab.envs.superball.randomization).

References are independent of the code under test: the nominal numbers of SuperballParams
(3150 N/m, 126 N, 0.25 m/s, ...) and the six-bar's ideal cable length sqrt(3/8) L, an env that
was never randomised, and MuJoCo stepping a model freshly compiled from the drawn parameters.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import pytest
from omegaconf import OmegaConf

import gpslab  # noqa: F401  (registers the env ids)
from gpslab.algos.config import make_env
from gpslab.envs.superball import ScriptedGait, SuperballEnv, SuperballModel
from gpslab.envs.superball.randomization import (
    FACTOR_NAMES,
    ModelRandomization,
    apply_model_factors,
)

ROOT = Path(__file__).resolve().parents[1]
TRAIN = dict(rod_mass=(0.9, 1.1), active_stiffness=(0.8, 1.2), passive_stiffness=(0.8, 1.2),
             pretension=(0.8, 1.2), motor_speed=(0.8, 1.2), friction=(0.6, 1.5),
             sensor_noise=(0.5, 2.0))
WIDE = ModelRandomization(**TRAIN).scaled(1.5)
L_IDEAL = np.sqrt(3.0 / 8.0) * 1.684  # m, every cable in the ideal six-bar (rod length 1.684 m)


def model_arrays(m: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Every array of the compiled model, and the solver statistics."""
    out = {}
    for name in dir(m):
        if name.startswith("_"):
            continue
        try:
            v = getattr(m, name)
        except Exception:  # noqa: BLE001  (some attributes are not readable)
            continue
        if isinstance(v, np.ndarray):
            out[name] = v.copy()
    out["stat"] = np.array([m.stat.meanmass, m.stat.meaninertia, m.stat.meansize,
                            m.stat.extent, *m.stat.center])
    return out


def assert_same_model(a: mujoco.MjModel, b: mujoco.MjModel) -> None:
    A, B = model_arrays(a), model_arrays(b)
    assert A.keys() == B.keys() and len(A) > 100
    diff = [k for k in A if not np.array_equal(A[k], B[k], equal_nan=True)]
    assert not diff, f"model arrays differ: {diff}"


def run(env, seed: int, steps: int = 12, options=None):
    """Observations (steps+1, d) and rewards of a reset + random-action rollout, the info of
    the reset and the env's random stream state afterwards."""
    obs, info = env.reset(seed=seed, options=options)
    acts = np.random.default_rng(99).uniform(-1.0, 1.0, size=(steps, env.action_space.shape[0]))
    O, R = [obs], []
    for a in acts:
        obs, r, _, _, _ = env.step(a)
        O.append(obs)
        R.append(r)
    return np.array(O), np.array(R), info, env.unwrapped.np_random.bit_generator.state


# ---------------------------------------------------------------------------------- off


def test_off_is_bit_identical_and_leaves_the_random_stream_alone():
    plain, off = SuperballEnv(), SuperballEnv(randomize=None)
    made = gymnasium.make("gpslab/SUPERball-MJCF-v0", randomize=None)
    assert off.randomization is None and off.model_factors is None
    for seed in (0, 1):  # random face: reset itself draws from np_random
        O0, R0, i0, s0 = run(plain, seed)
        for env in (off, made):
            O, R, info, s = run(env, seed)
            assert np.array_equal(O, O0) and np.array_equal(R, R0)
            assert s == s0 and "model_factors" not in info
    assert_same_model(off.model, plain.model)
    # the check can fail: the same seed with randomisation on gives another episode
    O, _, info, s = run(SuperballEnv(randomize=TRAIN), 0)
    O0, _, _, s0 = run(plain, 0)
    assert not np.array_equal(O, O0) and s != s0 and set(info["model_factors"]) == set(
        FACTOR_NAMES)


# ---------------------------------------------------------------- the draw in the model


def test_a_draw_writes_its_factors_into_the_compiled_model():
    env = SuperballEnv(randomize=WIDE, action_mode="velocity")
    nominal = SuperballEnv(action_mode="velocity")
    _, info = env.reset(seed=3)
    f = info["model_factors"]
    assert f == env.model_factors and list(f) == list(FACTOR_NAMES)
    for name, v in f.items():
        lo, hi = getattr(WIDE, name)
        assert lo <= v <= hi and v != 1.0, name
    m, m0, sb = env.model, nominal.model, env.sb
    rods = sb.rod_body
    np.testing.assert_allclose(m.body_mass[rods], 3.5 * f["rod_mass"], rtol=1e-14)
    np.testing.assert_allclose(m.body_inertia[rods], m0.body_inertia[rods] * f["rod_mass"],
                               rtol=1e-14)
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    geoms = np.append(sb.rod_geom, floor)
    np.testing.assert_allclose(m.geom_friction[geoms, 0], f["friction"], rtol=1e-14)
    np.testing.assert_array_equal(m.geom_friction[:, 1:], m0.geom_friction[:, 1:])
    act = np.arange(12)  # the actuated cables are actuators 0..11
    np.testing.assert_allclose(m.actuator_gainprm[act, 0], 3150.0 * f["active_stiffness"])
    np.testing.assert_allclose(m.actuator_biasprm[act, 1], -3150.0 * f["active_stiffness"])
    assert np.all(m.actuator_biasprm[act, 0] == 0.0)
    pas = sb.cable_actuator[~sb.cable_actuated]
    kp = 1000.0 * f["passive_stiffness"]
    np.testing.assert_allclose(m.actuator_biasprm[pas, 1], -kp)
    np.testing.assert_allclose(m.actuator_biasprm[pas, 0],
                               kp * (L_IDEAL - f["pretension"] * 40.0 / 1000.0), rtol=1e-12)
    np.testing.assert_array_equal(m.actuator_biasprm[:, 2], m0.actuator_biasprm[:, 2])  # damping
    v = 0.25 * f["motor_speed"]
    np.testing.assert_allclose(m.actuator_ctrlrange[act], [[-v, v]] * 12, rtol=1e-14)
    np.testing.assert_allclose(env.action_high, v, rtol=1e-14)
    np.testing.assert_allclose(env.action_low, -v, rtol=1e-14)
    assert env.params.motor_speed == pytest.approx(v, rel=1e-14)
    # the actuated cables' nominal rest and the motors the episode starts with
    rest = L_IDEAL - f["pretension"] * 126.0 / 3150.0
    np.testing.assert_allclose(env.nominal_rest, rest, rtol=1e-12)
    np.testing.assert_allclose(env.data.act, rest, rtol=1e-12)
    # the task cost is the nominal one
    np.testing.assert_array_equal(env.cost.u_ref, nominal.cost.u_ref)
    np.testing.assert_array_equal(env.cost.u_span, nominal.cost.u_span)
    # what a model recompiled from env.params has, derived constants included
    fresh = SuperballModel(env.params).model
    for name in ("actuator_gainprm", "actuator_biasprm", "actuator_ctrlrange", "geom_friction",
                 "body_subtreemass"):
        np.testing.assert_array_equal(getattr(m, name), getattr(fresh, name), err_msg=name)
    for name in ("body_mass", "body_inertia", "body_invweight0", "dof_invweight0",
                 "tendon_invweight0", "actuator_acc0", "dof_M0"):
        np.testing.assert_allclose(getattr(m, name), getattr(fresh, name), rtol=1e-12,
                                   err_msg=name)
    assert m.stat.meaninertia == pytest.approx(fresh.stat.meaninertia, rel=1e-12)
    assert m.stat.meanmass == pytest.approx(fresh.stat.meanmass, rel=1e-12)


def test_low_pretension_keeps_the_actuated_rest_length_in_the_motor_range():
    env = SuperballEnv()
    apply_model_factors(env, {"pretension": 0.7})  # would put it at 1.003 m > 1.0 m
    hi = env.params.rest_length_range[1]
    assert hi - 1e-6 < env.nominal_rest.max() < hi
    pas = env.sb.cable_actuator[~env.sb.cable_actuated]
    k, r = -env.model.actuator_biasprm[pas, 1], env.model.actuator_biasprm[pas, 0]
    np.testing.assert_allclose(r / k, L_IDEAL - 0.7 * 0.04, rtol=1e-12)  # passive: unclipped


@pytest.mark.parametrize("action_mode,passive_cable", [("rest_length", "actuator"),
                                                       ("velocity", "tendon")])
def test_factors_of_one_restore_the_nominal_model_bit_for_bit(action_mode, passive_cable):
    params = {"passive_cable": passive_cable}
    pristine = SuperballEnv(params, action_mode=action_mode)
    env = SuperballEnv(params, action_mode=action_mode)
    before = model_arrays(env.model)
    for seed in (0, 1):
        f = WIDE.draw(np.random.default_rng(seed))
        apply_model_factors(env, f)
    changed = {k for k, v in model_arrays(env.model).items()
               if not np.array_equal(v, before[k])}
    assert {"body_mass", "body_inertia", "dof_invweight0", "actuator_gainprm",
            "actuator_biasprm", "actuator_ctrlrange", "geom_friction", "stat"} <= changed
    if passive_cable == "tendon":
        assert {"tendon_stiffness", "tendon_lengthspring"} <= changed
        t = env.sb.cable_tendon[~env.sb.cable_actuated]
        np.testing.assert_allclose(env.model.tendon_stiffness[t], 1000 * f["passive_stiffness"])
    assert env.params != pristine.params
    np.testing.assert_array_equal(env.cost.u_ref, pristine.cost.u_ref)  # the task stays
    assert apply_model_factors(env, {}) == dict.fromkeys(FACTOR_NAMES, 1.0)
    assert_same_model(env.model, pristine.model)
    assert env.params == pristine.params
    for name in ("nominal_rest", "_rest_act", "action_low", "action_high"):
        np.testing.assert_array_equal(getattr(env, name), getattr(pristine, name), err_msg=name)
    O, R, _, s = run(env, 4)
    O0, R0, _, s0 = run(pristine, 4)
    assert np.array_equal(O, O0) and np.array_equal(R, R0) and s == s0
    x0 = env.get_state()[None]
    u = env.action_to_control(np.random.default_rng(5).uniform(-1, 1, (1, 6, env.action_dim)))
    assert np.array_equal(env.rollout(x0, u), pristine.rollout(x0, u))  # the thread pool too


def test_same_seed_same_model_and_different_seeds_differ():
    a, b = SuperballEnv(randomize=TRAIN), SuperballEnv(randomize=TRAIN)
    fa = a.reset(seed=7)[1]["model_factors"]
    fb = b.reset(seed=7)[1]["model_factors"]
    assert fa == fb
    assert_same_model(a.model, b.model)
    assert a.reset(seed=8)[1]["model_factors"] != fa
    f1, f2 = a.reset()[1]["model_factors"], a.reset()[1]["model_factors"]
    assert f1 != f2  # every episode a new draw
    # the draw itself: seeded, and a widened range moves the same model further from nominal
    r = ModelRandomization(**TRAIN)
    d = r.draw(np.random.default_rng(11))
    assert d == r.draw(np.random.default_rng(11)) != r.draw(np.random.default_rng(12))
    w = r.scaled(1.5).draw(np.random.default_rng(11))
    for name in FACTOR_NAMES:
        assert w[name] - 1.0 == pytest.approx(1.5 * (d[name] - 1.0), abs=1e-12)
    assert ModelRandomization().draw(np.random.default_rng(0)) == dict.fromkeys(FACTOR_NAMES, 1.0)


def test_a_heavier_robot_changes_a_rollout_as_a_recompiled_one_does():
    nominal = SuperballEnv(action_mode="velocity")
    heavy = SuperballEnv(action_mode="velocity")
    apply_model_factors(heavy, {"rod_mass": 1.3})
    ref_model = SuperballModel(heavy.params).model  # MuJoCo's own model of the heavier robot
    assert ref_model.body_mass[1:] == pytest.approx([4.55] * 6)
    ref = mujoco.MjData(ref_model)
    nominal.reset(options={"face": 1})
    heavy.reset(options={"face": 1})
    ref.qpos[:], ref.qvel[:], ref.act[:] = heavy.data.qpos, heavy.data.qvel, heavy.data.act
    a = np.zeros(12)
    a[[0, 5]] = [-1.0, 0.6]  # pull one cable in, let another out
    for _ in range(10):
        nominal.step(a)
        heavy.step(a)
        ref.ctrl[:] = heavy.data.ctrl
        mujoco.mj_step(ref_model, ref, heavy.frame_skip)
    gap = np.abs(heavy.data.qpos - nominal.data.qpos).max()
    assert gap > 1e-3  # m: the mass shows in the motion
    np.testing.assert_allclose(heavy.data.qpos, ref.qpos, atol=1e-7)
    np.testing.assert_allclose(heavy.data.qvel, ref.qvel, atol=1e-6)


# ------------------------------------------------------------------------ the ranges


@pytest.mark.parametrize("bad", [(1.2, 0.8), (0.0, 1.0), (-1.0, 1.0), (float("nan"), 1.0),
                                 (1.0, float("inf")), "ab", (1.0,), (1.0, 1.1, 1.2), 1.0,
                                 (True, 2.0), {"low": 1.0}])
def test_bad_ranges_are_refused_naming_them(bad):
    with pytest.raises(ValueError, match="friction"):
        ModelRandomization(friction=bad)
    with pytest.raises(ValueError, match=r"randomize\.friction"):
        SuperballEnv(randomize={"friction": bad})


def test_unknown_keys_and_bad_inputs_are_refused():
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['mass'\]; known: .*'rod_mass'"):
        SuperballEnv(randomize={"mass": (0.9, 1.1)})
    with pytest.raises(TypeError, match="randomize"):
        SuperballEnv(randomize=[(0.9, 1.1)])
    env = SuperballEnv()
    with pytest.raises(ValueError, match=r"factors\.friction"):
        apply_model_factors(env, {"friction": 0.0})
    with pytest.raises(ValueError, match="unknown key.*'mass'"):
        apply_model_factors(env, {"mass": 1.1})
    with pytest.raises(TypeError, match="Generator"):
        ModelRandomization().draw(np.random.RandomState(0))
    assert ModelRandomization.from_value(None) is None
    r = ModelRandomization(friction=[0.5, 2])
    assert ModelRandomization.from_value(r) is r and r.friction == (0.5, 2.0)


def test_scaled_widens_the_ranges_about_one():
    w = ModelRandomization(**TRAIN).scaled(1.5)
    expect = dict(rod_mass=(0.85, 1.15), active_stiffness=(0.7, 1.3),
                  passive_stiffness=(0.7, 1.3), pretension=(0.7, 1.3), motor_speed=(0.7, 1.3),
                  friction=(0.4, 1.75), sensor_noise=(0.25, 2.5))
    for name, rng in expect.items():
        assert getattr(w, name) == pytest.approx(rng, abs=1e-12), name
    assert ModelRandomization(friction=(0.9, 1.1)).scaled(1.5).rod_mass == (1.0, 1.0)
    same = ModelRandomization(**TRAIN).scaled(1.0).as_dict()
    assert all(same[k] == pytest.approx(v, abs=1e-15) for k, v in TRAIN.items())
    assert ModelRandomization(**TRAIN).scaled(0) == ModelRandomization()
    with pytest.raises(ValueError, match="friction"):  # 1 - 3 * 0.4 < 0
        ModelRandomization(**TRAIN).scaled(3.0)
    for bad in (-1.0, float("nan"), "x"):
        with pytest.raises(ValueError, match="factor"):
            ModelRandomization(**TRAIN).scaled(bad)


# ------------------------------------------------------------------------ in use


def test_the_yaml_training_ranges_reach_the_env():
    cfg = OmegaConf.create({"env": OmegaConf.load(ROOT / "configs/env/superball_randomized.yaml"),
                            "algo": {"horizon": 20}})
    env = make_env(cfg)
    assert env.unwrapped.randomization == ModelRandomization(**TRAIN)
    _, info = env.reset(seed=0)
    assert set(info["model_factors"]) == set(FACTOR_NAMES)
    plain = OmegaConf.create({"env": OmegaConf.load(ROOT / "configs/env/superball.yaml"),
                              "algo": {"horizon": 20}})
    assert make_env(plain).unwrapped.randomization is None


@pytest.mark.parametrize("seed", [0, 1])
def test_a_drawn_model_rolls_with_the_scripted_gait_for_10_s(seed):
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", randomize=WIDE, horizon=100,
                         action_mode="velocity")
    obs, info = env.reset(seed=seed, options={"face": 0})
    gait = ScriptedGait(env)
    x0, state, u_max = info["centroid"][0], None, 0.0
    for _ in range(100):
        a, state = gait.predict(obs, state)
        obs, _, _, truncated, info = env.step(a)
        u_max = max(u_max, np.abs(env.unwrapped.data.ctrl[:12]).max())  # m/s, the motors
        assert not info["sim_unstable"] and np.all(np.isfinite(obs))
    assert truncated and info["time"] == pytest.approx(10.0)
    assert info["centroid"][0] - x0 > 1.5  # m in 10 s (the nominal gait: about 2.5 m)
    # the gait drives the motors at the drawn model's full speed, not the nominal 0.25 m/s
    assert u_max == pytest.approx(0.25 * env.unwrapped.model_factors["motor_speed"], rel=1e-9)
