"""Tests of the SUPERball-MJCF model and the ``gpslab/SUPERball-MJCF-v0`` env.

References are independent of the code under test where possible: brute-force geometry,
``scipy`` Procrustes, MuJoCo's own kinematics/velocity functions, finite differences.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported anywhere below

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from scipy.linalg import orthogonal_procrustes  # noqa: E402

import gpslab  # noqa: E402, F401  (registers the ids)
from gpslab.costs import fd_gradient_hessian  # noqa: E402
from gpslab.envs.superball import (  # noqa: E402
    ScriptedGait,
    SuperballEnv,
    SuperballModel,
    SuperballParams,
    ideal_nodes,
    record_video,
)
from gpslab.simulator import as_simulator, fd_jacobians  # noqa: E402

ENV_ID = "gpslab/SUPERball-MJCF-v0"
L = 1.684


@pytest.fixture(scope="module")
def env():
    e = SuperballEnv(horizon=10**6)
    yield e
    e.close()


def _nominal_action(e):
    return e.control_to_action(e.nominal_rest)


# ----------------------------------------------------------------------------- registration
def test_make_and_check_env():
    from gymnasium.utils.env_checker import check_env

    e = gym.make(ENV_ID)
    assert isinstance(e.unwrapped, SuperballEnv)
    check_env(e.unwrapped, skip_render_check=True)
    assert e.action_space.shape == (12,)
    assert e.observation_space.shape == (84,)
    sim = as_simulator(e)
    assert sim.state_dim == 2 * sim.model.nv + sim.model.na == 84
    assert sim.dt == pytest.approx(0.1)
    e.close()


def test_exported_xml_loads_in_plain_mujoco(tmp_path, env):
    path = env.export_xml(tmp_path)
    assert path.endswith("superball.xml")
    m = mujoco.MjModel.from_xml_path(path)
    assert (m.nbody, m.ntendon, m.nu, m.na, m.nkey) == (7, 24, 30, 12, 8)  # 24 cables, 6 spin
    assert m.body_mass.sum() == pytest.approx(21.0)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 2)
    np.testing.assert_allclose(d.qpos, env._rest_qpos[2], atol=1e-5)  # XML keeps 6 digits
    mujoco.mj_step(m, d, 100)
    assert np.all(np.isfinite(d.qpos))
    # the env kwarg writes it too
    e2 = SuperballEnv(xml_dir=tmp_path / "run")
    assert (tmp_path / "run" / "superball.xml").exists()
    e2.close()


# ----------------------------------------------------------------------------- model
def test_topology_matches_brute_force_geometry():
    P = ideal_nodes(L)
    rod_of = np.repeat(np.arange(6), 2)
    # rods: pairs of parallel rods L/2 apart, each of length L
    for i in range(6):
        assert np.linalg.norm(P[2 * i + 1] - P[2 * i]) == pytest.approx(L)
    for k in range(3):
        a, b = P[4 * k:4 * k + 2], P[4 * k + 2:4 * k + 4]
        np.testing.assert_allclose(np.cross(a[1] - a[0], b[1] - b[0]), 0, atol=1e-12)
        assert np.linalg.norm(a[0] - b[0]) == pytest.approx(L / 2)
    sm = SuperballModel()
    topo = sm.topology
    cables = {tuple(sorted(map(int, c))) for c in topo.cables}
    assert len(cables) == 24
    D = np.linalg.norm(P[:, None] - P[None], axis=-1)
    for n in range(12):
        others = [j for j in range(12) if rod_of[j] // 2 != rod_of[n] // 2]  # non-parallel rods
        nearest = sorted(others, key=lambda j: D[n, j])[:4]
        mine = {j for c in cables for j in c if n in c and j != n}
        assert mine == set(nearest)
        partner = [j for j in range(12) if rod_of[j] == rod_of[n] ^ 1]
        assert min(D[n, partner]) == pytest.approx(L / 2)
        assert L / 2 < D[n, nearest[0]]
    lengths = np.array([D[a, b] for a, b in cables])
    np.testing.assert_allclose(lengths, np.sqrt(3 / 8) * L, rtol=1e-12)
    assert lengths[0] == pytest.approx(1.031, abs=1e-3)
    # 8 closed faces partition the cables; every closed face is a cable triangle
    fc = topo.face_cables
    assert fc.shape == (8, 3) and sorted(fc.ravel().tolist()) == list(range(24))
    for f in range(8):
        tri = set(map(int, topo.triangles[f]))
        for c in fc[f]:
            assert set(map(int, topo.cables[c])) <= tri
    # actuation: 12 cables, two opposite all-passive faces, 2 actuated + 1 passive elsewhere
    assert topo.actuated.sum() == 12
    cent = P[topo.triangles[:8]].mean(axis=1)
    f0, f1 = topo.passive_faces
    np.testing.assert_allclose(cent[f0], -cent[f1], atol=1e-12)
    for f in range(8):
        n_act = topo.actuated[fc[f]].sum()
        assert n_act == (0 if f in topo.passive_faces else 2)
    # belt: 12 triangles alternating closed/open, consecutive ones share an actuated cable
    cyc = topo.belt_cycle
    assert sorted(cyc[cyc < 8].tolist()) == sorted(topo.belt_faces.tolist())
    assert all((cyc[i] < 8) != (cyc[(i + 1) % 12] < 8) for i in range(12))
    shared = set()
    for i in range(12):
        s = set(topo.triangle_cables(cyc[i])) & set(topo.triangle_cables(cyc[(i + 1) % 12]))
        assert len(s) == 1 and topo.actuated[next(iter(s))]
        shared |= s
    assert shared == set(np.flatnonzero(topo.actuated).tolist())


def test_each_rod_end_reaches_three_other_rods():
    """A node's four cables go to both ends of one rod and one end of each rod of the other
    pair: three other rods, not four (the docs said four)."""
    import gpslab.envs.superball.model as model_mod
    import gpslab.envs.superball.topology as topo_mod

    cables = SuperballModel().topology.cables
    rod_of = np.repeat(np.arange(6), 2)
    for n in range(12):
        rods = [int(rod_of[b if a == n else a]) for a, b in cables if n in (a, b)]
        assert len(rods) == 4
        two = [r for r in set(rods) if rods.count(r) == 2]
        ones = sorted(r for r in set(rods) if rods.count(r) == 1)
        assert len(two) == 1 and len(ones) == 2, (n, rods)
        assert ones[0] ^ 1 == ones[1]  # the two single ends: the rods of one parallel pair
        assert two[0] // 2 not in (rod_of[n] // 2, ones[0] // 2)  # the third pair
    docs = [model_mod.__doc__, topo_mod.__doc__]
    path = os.path.join(os.path.dirname(__file__), os.pardir, "docs", "superball.md")
    if os.path.exists(path):
        with open(path) as fh:
            docs.append(fh.read())
    for text in docs:
        text = " ".join(text.split())
        assert "three other rods" in text and "four non-parallel rods" not in text


def test_mass_counts_and_parameters():
    sm = SuperballModel()
    m = sm.model
    assert sm.total_mass == pytest.approx(6 * 3.5)
    np.testing.assert_allclose(m.body_mass[1:], 3.5)
    assert (m.ntendon, m.nu, m.na) == (24, 30, 12)  # 24 cable actuators, then 6 spin dampers
    k = m.actuator_gainprm[:, 0]
    assert np.sum(k == 3150.0) == 12
    # passive cables: gain 0, stiffness 1000 in the bias
    assert np.sum(m.actuator_biasprm[:, 1] == -1000.0) == 12
    np.testing.assert_allclose(m.actuator_forcerange[:, 1], 0.0)  # never pushes
    np.testing.assert_allclose(m.actuator_ctrlrange[:12], [[-0.25, 0.25]] * 12)
    np.testing.assert_allclose(m.actuator_actrange[:12], [[0.6, 1.0]] * 12)
    v2 = SuperballModel(SuperballParams(all_actuated=True))
    assert v2.model.na == 24 and v2.model.nu == 30
    assert SuperballModel(SuperballParams(spin_damping=0.0)).model.nu == 24  # no dampers


def _procrustes_rms(P, Q):
    P0, Q0 = P - P.mean(0), Q - Q.mean(0)
    R, _ = orthogonal_procrustes(P0, Q0)
    return float(np.sqrt(((P0 @ R - Q0) ** 2).sum(1).mean()))


@pytest.mark.parametrize("face", range(8))
def test_rest_pose_on_every_face(env, face):
    obs, info = env.reset(options={"face": face})
    assert info["face"] == face
    c0 = info["centroid"]
    a = _nominal_action(env)
    for _ in range(20):  # 2 s with nominal rest lengths
        obs, _, _, _, info = env.step(a)
    assert info["face"] == face
    d = env.data
    mujoco.mj_forward(env.model, d)
    ten = env.sb.cable_tensions(d)
    assert ten.min() > 5.0  # taut: none slack ...
    assert np.all(d.actuator_force[env.sb.cable_actuator] <= 0.0)  # ... and none pushing
    # no rod interpenetration (signed distances between capsules)
    g = env.sb.rod_geom
    dist = [mujoco.mj_geomDistance(env.model, d, g[i], g[j], 1.0, None)
            for i in range(6) for j in range(i + 1, 6)]
    assert min(dist) > 0.1
    # node positions near the ideal six-bar (rigid alignment), rods rigid
    P = d.site_xpos[env.sb.end_site]
    assert _procrustes_rms(P, ideal_nodes(L)) < 0.08
    np.testing.assert_allclose(np.linalg.norm(P[1::2] - P[0::2], axis=1), L, rtol=1e-9)
    # centroid still
    assert np.linalg.norm(info["centroid"] - c0) < 5e-3
    assert np.linalg.norm(info["centroid_velocity"]) < 5e-3
    assert np.all(P[env.sb.topology.triangles[face], 2] < 0.05)  # the face is on the ground


def _tension_reference(e, d):
    """Pull-only Kelvin-Voigt cable from the parameters: clip(k (l - r) + c ldot, 0, F)."""
    p = e.params
    k = np.where(e.sb.cable_actuated, p.active_stiffness, p.passive_stiffness)
    r = e.sb.nominal_rest.copy()
    r[e.sb.active_cables] = d.act[: e.action_dim]
    tid = e.sb.cable_tendon
    raw = k * (d.ten_length[tid] - r) + p.cable_damping * d.ten_velocity[tid]
    return np.clip(raw, 0.0, p.max_tension), raw


@pytest.mark.parametrize("passive", ["actuator", "tendon"])
def test_pull_only_cables(passive):
    e = SuperballEnv(params={"passive_cable": passive})
    x = e.reset(options={"face": 0})[1]["state"]
    topo = e.sb.topology
    for cable in (int(e.sb.active_cables[0]), int(np.flatnonzero(~e.sb.cable_actuated)[0])):
        n0, n1 = topo.cables[cable]
        P = e.data.site_xpos[e.sb.end_site]
        direction = (P[n1] - P[n0]) / np.linalg.norm(P[n1] - P[n0])
        rod = n0 // 2
        xs = x.copy()
        xs[6 * rod:6 * rod + 3] += 0.2 * direction  # slide rod towards the other end ...
        xs[36 + 6 * rod:36 + 6 * rod + 3] = 0.5 * direction  # ... and keep it moving so
        e.set_state(xs)
        d = e.data
        tid = e.sb.cable_tendon[cable]
        assert d.ten_length[tid] < e.sb.nominal_rest[cable] - 0.1  # shorter than rest length
        assert d.ten_velocity[tid] < -0.4  # and shortening
        ten = e.sb.cable_tensions(d)
        if passive == "actuator" or e.sb.cable_actuated[cable]:
            assert ten[cable] == 0.0  # a damper alone would push with c * 0.5 = 25 N
            ref, raw = _tension_reference(e, d)
            assert raw[cable] < -20.0
            # every pull-only cable follows the reference (in the "tendon" form the passive
            # cables' tendon damping can push while slack: that is why it is not the default)
            ok = e.sb.cable_actuated | (passive == "actuator")
            np.testing.assert_allclose(ten[ok], ref[ok], rtol=1e-9, atol=1e-9)
        else:  # the dead-band tendon form: no spring force when slack (static check)
            xs[36:72] = 0.0
            e.set_state(xs)
            assert e.sb.cable_tensions(e.data)[cable] == 0.0
    e.close()


def test_motor_moves_at_bounded_speed(env):
    env.reset(options={"face": 2})
    r0 = env.data.act.copy()
    target = np.full(12, 0.6)
    env.step(env.control_to_action(target))
    np.testing.assert_allclose(r0 - env.data.act, 0.25 * 0.1, rtol=1e-9)
    for _ in range(30):
        env.step(env.control_to_action(target))
    np.testing.assert_allclose(env.data.act, 0.6, atol=1e-12)  # reached, no overshoot
    ev = SuperballEnv(action_mode="velocity")
    ev.reset(options={"face": 2})
    r0 = ev.data.act.copy()
    ev.step(np.full(12, 0.5, dtype=np.float32))  # half speed, lengthening
    np.testing.assert_allclose(ev.data.act - r0, np.minimum(0.125 * 0.1, 1.0 - r0), rtol=1e-9)
    ev.close()


# ----------------------------------------------------------------------------- env API
def test_observation_matches_mujoco_kinematics(env):
    rng = np.random.default_rng(3)
    env.reset(options={"face": 1})
    for _ in range(5):
        obs, *_ = env.step(rng.uniform(-1, 1, 12))
    m, d = env.model, env.data
    dd = mujoco.MjData(m)
    dd.qpos[:], dd.qvel[:], dd.act[:] = d.qpos, d.qvel, d.act
    mujoco.mj_forward(m, dd)
    P = dd.site_xpos[env.sb.end_site]
    V = np.zeros((12, 3))
    v6 = np.zeros(6)
    for n, s in enumerate(env.sb.end_site):
        mujoco.mj_objectVelocity(m, dd, mujoco.mjtObj.mjOBJ_SITE, s, v6, 0)
        V[n] = v6[3:]
    np.testing.assert_allclose(obs[:36], (P - P.mean(0)).ravel(), atol=1e-12)
    np.testing.assert_allclose(obs[36:72], V.ravel(), atol=1e-9)
    np.testing.assert_allclose(obs[72:], d.act)


def test_sensor_observation_at_rest():
    e = SuperballEnv(obs="sensors")
    obs, info = e.reset(options={"face": 5})
    for _ in range(5):
        obs, *_ = e.step(_nominal_action(e))
    assert obs.shape == (24,) and e.observation_space.contains(obs)
    P = e.data.site_xpos[e.sb.end_site]
    axis = P[1::2] - P[0::2]
    angle = np.arccos(axis[:, 2] / np.linalg.norm(axis, axis=1))
    np.testing.assert_allclose(obs[:6], angle, atol=1e-3)
    # at rest an IMU reads gravity's reaction: +g along the world vertical
    np.testing.assert_allclose(obs[6:12], 9.81 * np.cos(angle), atol=0.2)
    np.testing.assert_allclose(obs[12:], e.data.act)
    e.close()


def test_info_reward_and_cost(env):
    obs, info = env.reset(options={"face": 2})
    gait = ScriptedGait(env)
    x_prev = info["state"]
    np.testing.assert_array_equal(x_prev, env.get_state())
    for t in range(30):
        a, _ = gait.predict(obs)
        obs, r, term, trunc, info = env.step(a)
        u = env.action_to_control(a.astype(float))
        assert r == pytest.approx(-env.cost.running(x_prev[None], u[None], np.array([t]))[0])
        assert r == pytest.approx(info["reward_forward"] + info["reward_ctrl"])
        x_prev = info["state"]
    assert info["tensions"].shape == (24,) and info["centroid"].shape == (3,)
    assert not term and not info["sim_unstable"]
    # the forward term is the centroid velocity along the heading
    v = env.cost.centroid_velocity(x_prev[None])[0]
    np.testing.assert_allclose(v, info["centroid_velocity"], atol=1e-9)
    # analytic cost derivatives against finite differences
    x = x_prev[None]
    u = env.action_to_control(np.random.default_rng(0).uniform(-1, 1, (1, 12)))
    der = env.cost.running_derivatives(x, u, np.zeros(1))
    n = env.state_dim

    def f(z):
        return env.cost.running(z[:, :n], z[:, n:], np.zeros(len(z)))

    _, g, H = fd_gradient_hessian(f, np.concatenate([x, u], 1), eps=1e-4)
    np.testing.assert_allclose(der.lx, g[:, :n], atol=1e-7)
    np.testing.assert_allclose(der.lu, g[:, n:], atol=1e-7)
    np.testing.assert_allclose(der.luu, H[:, n:, n:], atol=1e-4)


def test_full_state_observation_is_the_simulator_state():
    from gymnasium.utils.env_checker import check_env

    e = gym.make(ENV_ID, obs="full_state", horizon=5).unwrapped
    check_env(e, skip_render_check=True)
    assert e.observation_is_state and e.observation_space.shape == (e.state_dim,)
    obs, info = e.reset(seed=0, options={"face": 2})
    assert obs.dtype == np.float64 and e.observation_space.contains(obs)
    np.testing.assert_array_equal(obs, e.get_state())
    np.testing.assert_array_equal(info["state"], e.get_state())
    rng = np.random.default_rng(4)
    for _ in range(3):
        obs, _, _, _, info = e.step(rng.uniform(-1, 1, e.action_dim))
        np.testing.assert_array_equal(obs, e.get_state())
        np.testing.assert_array_equal(info["state"], e.get_state())
    before = e.get_state()
    obs[:] = 0.0  # a copy: the env's state is untouched
    np.testing.assert_array_equal(e.get_state(), before)
    # the default "state" observation has the same size but is not the state
    ref = SuperballEnv(horizon=5)
    ref_obs, ref_info = ref.reset(seed=0, options={"face": 2})
    assert ref_obs.shape == obs.shape and not np.allclose(ref_obs, ref_info["state"])
    ref.close()
    # state_from_observation round-trips, batched, as a float copy
    batch = np.stack([obs, e.get_state()])
    x = e.state_from_observation(batch)
    np.testing.assert_array_equal(x, batch)
    assert x is not batch and x.dtype == np.float64
    np.testing.assert_array_equal(e.state_from_observation(obs.astype(np.float32)),
                                  obs.astype(np.float32).astype(float))
    with pytest.raises(ValueError, match=r"observation must have shape \(\.\.\., 84\).*\(83,\)"):
        e.state_from_observation(obs[:-1])
    e.close()


@pytest.mark.parametrize("obs_mode", ["state", "sensors"])
def test_state_from_observation_refuses_other_modes(obs_mode):
    e = SuperballEnv(obs=obs_mode, horizon=5)
    assert not e.observation_is_state
    obs, info = e.reset(seed=1)
    np.testing.assert_array_equal(info["state"], e.get_state())
    with pytest.raises(ValueError, match=f"obs='{obs_mode}' observations are not the simulator "
                                         "state and cannot be inverted") as err:
        e.state_from_observation(obs)
    assert "obs='full_state'" in str(err.value) and "info['state']" in str(err.value)
    assert "get_state()" in str(err.value)
    obs, _, _, _, info = e.step(_nominal_action(e))
    np.testing.assert_array_equal(info["state"], e.get_state())
    before = e.get_state()
    info["state"][:] = 0.0  # a copy
    np.testing.assert_array_equal(e.get_state(), before)
    e.close()


@pytest.mark.parametrize("action_mode", ["rest_length", "velocity"])
def test_action_and_control_maps_invert_each_other(action_mode):
    e = SuperballEnv(action_mode=action_mode, horizon=5)
    a = np.random.default_rng(6).uniform(-1, 1, (7, e.action_dim))
    np.testing.assert_allclose(e.control_to_action(e.action_to_control(a)), a, rtol=0,
                               atol=1e-12)
    np.testing.assert_array_equal(e.action_to_control(np.ones(e.action_dim)), e.action_high)
    np.testing.assert_array_equal(e.action_to_control(-np.ones(e.action_dim)), e.action_low)
    np.testing.assert_array_equal(e.control_to_action(e.action_high + 1.0), np.ones(e.action_dim))
    with pytest.raises(ValueError, match="action must have shape"):
        e.action_to_control(np.zeros(e.action_dim + 1))
    with pytest.raises(ValueError, match="u must have shape"):
        e.control_to_action(np.zeros((2, e.action_dim - 1)))
    e.close()


@pytest.mark.parametrize("params", [None, {"all_actuated": True}])
def test_jacobian_transitions_counts_the_physics_steps_mujoco_takes(params):
    e = SuperballEnv(params, frame_skip=2, horizon=5)
    m = e.model
    assert e.jacobian_transitions == 1 + (2 * m.nv + m.na) + m.nu + 1
    assert e.jacobian_transitions == (116 if params is None else 128)
    e.reset(options={"face": 2})
    x = np.stack([e.get_state()] * 2)
    # the second point drives the motors at their speed limit: mjd_transitionFD nudges those
    # controls backwards instead of forwards, still one step each
    u = np.stack([e.nominal_rest, e.action_high])
    # MuJoCo calls the control callback once per forward pass, i.e. once per physics step of
    # mj_step and of each of mjd_transitionFD's nominal and perturbed steps
    calls = []
    mujoco.set_mjcb_control(lambda model, data: calls.append(1))
    try:
        e.dynamics_jacobians(x, u)
    finally:
        mujoco.set_mjcb_control(None)
    assert len(calls) == len(x) * e.frame_skip * e.jacobian_transitions
    # the step timer of the Jacobian's MjData (reset per point) counts the last point's steps
    assert e._jac_data.timer[mujoco.mjtTimer.mjTIMER_STEP].number == (
        e.frame_skip * e.jacobian_transitions)
    e.close()


def test_horizon_truncates():
    e = SuperballEnv(horizon=3)
    e.reset(seed=0)
    out = [e.step(_nominal_action(e))[3] for _ in range(3)]
    assert out == [False, False, True]
    e.close()


def test_seeded_resets_are_reproducible():
    e = SuperballEnv(reset_noise_scale=0.01)
    o1, i1 = e.reset(seed=7)
    a = e.action_space.sample()
    s1 = e.step(a)[0]
    o2, i2 = e.reset(seed=7)
    s2 = e.step(a)[0]
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(s1, s2)
    assert i1["face"] == i2["face"]
    o3, _ = e.reset(seed=8)
    assert not np.allclose(o1, o3)
    faces = {e.reset(seed=s)[1]["face"] for s in range(40)}
    assert faces == set(range(8))  # random face when none is given
    e.close()


@pytest.mark.parametrize("kwargs, name", [
    ({"frame_skip": -1}, "frame_skip"),
    ({"frame_skip": 0}, "frame_skip"),
    ({"control_period": 0.0015}, "control_period"),
    ({"obs": "pixels"}, "obs"),
    ({"action_mode": "torque"}, "action_mode"),
    ({"params": {"rest_length_range": (0.9, 0.6)}}, "rest_length_range"),
    ({"params": {"rest_length_range": (0.6, 0.9)}}, "rest_length_range"),  # excludes nominal
    ({"params": {"rod_mass": -1.0}}, "rod_mass"),
    ({"params": {"bogus": 1}}, "params"),
    ({"heading": (0.0, 0.0)}, "heading"),
    ({"horizon": 0}, "horizon"),
    ({"render_mode": "human"}, "render_mode"),
])
def test_bad_kwargs_raise_value_error(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SuperballEnv(**kwargs)


@pytest.mark.parametrize("face", [8, -1, 2.5, "0"])
def test_bad_face_raises(env, face):
    with pytest.raises(ValueError, match="face"):
        env.reset(options={"face": face})


def test_bad_action_shape_raises(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(5))


# ----------------------------------------------------------------------------- simulator
def test_step_state_matches_env_and_leaves_it_alone(env):
    rng = np.random.default_rng(1)
    env.reset(options={"face": 6})
    X = [env.get_state()]
    A = rng.uniform(-1, 1, (4, 12))
    for a in A:
        env.step(a)
        X.append(env.get_state())
    X = np.array(X)
    before = env.get_state()
    U = env.action_to_control(A)
    nxt = env.step_state(X[:-1], U)  # batched over 4 different points
    np.testing.assert_array_equal(env.get_state(), before)
    np.testing.assert_allclose(env.state_difference(nxt, X[1:]), 0.0, atol=1e-8)
    # the multi-step rollout agrees with the env over the same controls
    traj = env.rollout(X[:1], U[None])[0]
    np.testing.assert_allclose(env.state_difference(traj, X), 0.0, atol=1e-8)
    # controls outside the limits are clipped like the env clips them
    over = env.step_state(X[:1], U[:1] + 10.0)
    clipped = env.step_state(X[:1], np.full((1, 12), 1.0))
    np.testing.assert_array_equal(over, clipped)


def test_state_difference_wraps_rotations(env):
    x0 = env.reset(options={"face": 0})[1]["state"]
    a = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    x1, x2 = x0.copy(), x0.copy()
    x1[3:6] = (np.pi - 0.01) * a
    x2[3:6] = -(np.pi - 0.02) * a  # the same axis, just past pi: a 0.03 rad turn away
    dx = env.state_difference(x2, x1)
    np.testing.assert_allclose(dx[3:6], 0.03 * a, atol=1e-12)
    assert np.abs(np.delete(dx, [3, 4, 5])).max() == 0.0
    # the chart difference maps to MuJoCo's tangent difference by the right Jacobian
    from gpslab.envs.superball.rotations import right_jacobian

    x3 = x1.copy()
    x3[3:6] += 1e-6 * np.array([1.0, 2.0, -1.0])
    tan = env.tangent_difference(x3[None], x1[None])[0]
    np.testing.assert_allclose(tan[3:6], right_jacobian(x1[3:6]) @ (x3 - x1)[3:6], atol=1e-11)


def test_dynamics_jacobians_consistent_with_step_state(env):
    env.reset(options={"face": 2})
    for _ in range(3):
        env.step(np.full(12, -0.3))
    x = env.get_state()[None]
    u = env.action_to_control(np.random.default_rng(2).uniform(-0.8, 0.8, (1, 12)))
    A, B = env.dynamics_jacobians(x, u)
    Af, Bf = fd_jacobians(env.step_state, x, u, eps=1e-6, diff=env.state_difference)
    assert A.shape == (1, 84, 84) and B.shape == (1, 84, 12)
    assert np.linalg.norm(A - Af) < 0.01 * np.linalg.norm(Af)
    assert np.linalg.norm(B - Bf) < 0.01 * np.linalg.norm(Bf)
    rng = np.random.default_rng(5)
    dx, du = 1e-5 * rng.normal(size=84), 1e-5 * rng.normal(size=12)
    y0 = env.step_state(x, u)
    y = env.step_state(x + dx, u + du)
    actual = env.state_difference(y, y0)[0]
    pred = A[0] @ dx + B[0] @ du
    assert np.linalg.norm(pred - actual) < 0.02 * np.linalg.norm(actual)


@pytest.mark.usefixtures("in_tmp_dir")  # MuJoCo logs the blow-up to ./MUJOCO_LOG.TXT
def test_blowup_is_truncation_not_nan(env):
    env.reset(options={"face": 3})
    good = env.get_state()
    x = good.copy()
    x[36:72] = 5e3  # absurd velocities: the integration fails
    env.set_state(x)
    obs, r, term, trunc, info = env.step(np.zeros(12))
    assert trunc and not term and info["sim_unstable"]
    assert np.all(np.isfinite(obs)) and np.isfinite(r)
    np.testing.assert_allclose(env.get_state(), x, atol=1e-12)  # rolled back, not reset


@pytest.mark.usefixtures("in_tmp_dir")  # MuJoCo logs the blow-up to ./MUJOCO_LOG.TXT
@pytest.mark.parametrize("speed", [5e3, 1e11])
def test_blowup_is_flagged_for_every_reset_cause(env, speed):
    # 5e3 rad/s makes the accelerations fail, 1e11 trips MuJoCo's bad-velocity check: both make
    # MuJoCo reset the data to the default pose, which must never pass as a real step
    env.reset(options={"face": 3})
    x = env.get_state()
    x[36:72] = speed
    env.set_state(x)
    _, _, _, trunc, info = env.step(np.zeros(12))
    assert trunc and info["sim_unstable"]


@pytest.mark.usefixtures("in_tmp_dir")  # MuJoCo logs the blow-up to ./MUJOCO_LOG.TXT
def test_blowup_inside_step_state_returns_nan_rows(env):
    env.reset(options={"face": 3})
    good = env.get_state()
    bad = good.copy()
    bad[36:72] = 5e3
    u = np.tile(0.5 * (env.action_low + env.action_high), (3, 1))  # physical units
    out = env.step_state(np.stack([good, bad, good]), u)
    assert np.all(np.isfinite(out[[0, 2]])) and np.all(np.isnan(out[1]))
    np.testing.assert_array_equal(out[0], out[2])
    roll = env.rollout(np.stack([good, bad]), np.tile(u[:2, None], (1, 4, 1)))
    assert np.all(np.isfinite(roll[0])) and np.all(np.isnan(roll[1, 1:]))


def test_conflicting_or_non_boolean_kwargs_raise():
    with pytest.raises(ValueError, match="not both"):
        SuperballEnv(control_period=0.1, frame_skip=50)
    with pytest.raises(ValueError, match="all_actuated"):
        SuperballEnv(params={"all_actuated": "no"})


def test_get_set_state_round_trip_then_step(env):
    env.reset(options={"face": 2})
    for _ in range(3):
        env.step(np.full(12, 0.3))
    x = env.get_state()
    a = np.full(12, -0.5)
    ref = env.step(a)[0]
    env.set_state(x)
    np.testing.assert_allclose(env.step(a)[0], ref, atol=1e-10)


@pytest.mark.slow
@settings(max_examples=4, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), bang=st.booleans())
def test_random_actions_stay_finite_for_60s(env, seed, bang):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    for _ in range(600):
        a = rng.choice([-1.0, 1.0], 12) if bang else rng.uniform(-1, 1, 12)
        obs, r, term, trunc, info = env.step(a)
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        assert not info["sim_unstable"]
    assert info["tensions"].max() < env.params.max_tension


# ----------------------------------------------------------------------------- contact, spin
def _mujoco_default_contact():
    """MuJoCo's own default geom solref / solimp (read from a compiled empty geom)."""
    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    return {"contact_solref": tuple(m.geom_solref[0]), "contact_solimp": tuple(m.geom_solimp[0])}


def _physics_watch(e, policy, steps):
    """Drive e's MuJoCo model for ``steps`` control periods with rest-length targets
    ``policy(k, data) -> (m,)``, one physics step at a time (the steps ``env.step`` takes, with
    the motor law written out here); return the deepest contact penetration (m, from
    ``data.contact.dist``), the fastest rod spin about its own axis (rad/s, ``qvel``'s body-z
    rates) and MuJoCo's warning count."""
    m, d = e.model, e.data
    vmax, n = e.params.motor_speed, e.action_dim
    pen = spin = 0.0
    for k in range(steps):
        d.ctrl[:n] = np.clip((policy(k, d) - d.act[:n]) / e.dt, -vmax, vmax)
        for _ in range(e.frame_skip):
            mujoco.mj_step(m, d)
            if d.ncon:
                pen = max(pen, -float(d.contact.dist[: d.ncon].min()))
            spin = max(spin, float(np.abs(d.qvel[5::6]).max()))
    return pen, spin, int(sum(w.number for w in d.warning))


def _gait_targets(e):
    """The scripted gait's rest-length targets as ``policy(k, data)``, reading the face on the
    ground from the end-site positions."""
    gait, last = ScriptedGait(e), [None]
    tri = e.sb.topology.triangles

    def policy(k, d):
        P = d.site_xpos[e.sb.end_site]
        last[0] = gait.target_rest_lengths(int(np.argmin(P[tri, 2].max(axis=1))), last[0])
        return last[0]

    return policy


def test_contact_parameters_reach_every_rod_contact():
    p = SuperballParams()
    sm = SuperballModel(p)
    m = sm.model
    np.testing.assert_allclose(m.geom_solref, [p.contact_solref] * m.ngeom)  # floor + 6 rods
    np.testing.assert_allclose(m.geom_solimp, [p.contact_solimp] * m.ngeom)
    assert p.contact_solref[0] >= 2 * p.timestep  # MuJoCo would clamp a smaller time constant
    with pytest.raises(ValueError, match="contact_solref"):
        SuperballParams(contact_solref=(0.003, 1.0))  # < 2 * timestep
    with pytest.raises(ValueError, match="contact_solimp"):
        SuperballParams(contact_solimp=(0.99, 0.9, 0.001, 0.5, 2.0))  # dmin > dmax


def test_ground_contact_is_stiff():
    """Penetration at rest, rolling and under bang-bang actions stays far below what MuJoCo's
    default contact softness gives (a rod end sinks about 1 cm while the robot rolls)."""
    lo, hi = SuperballParams().rest_length_range
    bang = np.random.default_rng(1).choice([lo, hi], (150, 12))  # 15 s, switching every 0.1 s
    out = {}
    for name, params in (("stiff", None), ("mujoco", _mujoco_default_contact())):
        e = SuperballEnv(params)
        out[name] = []
        for policy, steps in ((lambda k, d, r=e.nominal_rest: r, 10), (_gait_targets(e), 100),
                              (lambda k, d: bang[k], 150)):
            e.reset(options={"face": 2})
            pen, _, warnings = _physics_watch(e, policy, steps)
            assert warnings == 0
            out[name].append(pen)
        e.close()
    rest, gait, bangbang = out["stiff"]
    assert rest < 1e-4  # < 0.1 mm (MuJoCo's default: 0.6 mm)
    assert gait < 3e-3 and bangbang < 3e-3  # about 2 and 1 mm measured
    # the test is sharp: the same runs sink 4-8 times deeper with MuJoCo's default softness
    np.testing.assert_array_less(3 * np.array(out["stiff"]), out["mujoco"])
    assert out["mujoco"][1] > 5e-3


def test_spin_damper_acts_on_the_spin_only():
    e = SuperballEnv()
    m, c = e.model, e.params.spin_damping
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"spin{i}") for i in range(6)]
    assert ids == list(range(24, 30)) == e.sb.spin_actuator.tolist() and c > 0  # after cables
    assert SuperballModel(SuperballParams(spin_damping=0.0)).spin_actuator.size == 0
    d = mujoco.MjData(m)
    qs, acts = e.sb.rest_poses()
    d.qpos[:], d.act[:] = qs[0], acts[0]
    d.qvel[:] = np.random.default_rng(1).normal(size=m.nv)
    d.ctrl[ids] = 123.0  # gain 0: the control does nothing
    mujoco.mj_forward(m, d)
    moment = np.zeros((m.nu, m.nv))
    mujoco.mju_sparse2dense(moment, d.actuator_moment, d.moment_rownnz, d.moment_rowadr,
                            d.moment_colind)
    spin_dof = 6 * np.arange(6) + 5  # free joint dofs: linear (world), angular (body frame)
    np.testing.assert_array_equal(moment[ids], np.eye(m.nv)[spin_dof])
    np.testing.assert_allclose(d.actuator_force[ids], -c * d.qvel[spin_dof], rtol=1e-12)
    # the body z axis is the rod axis (the ends lie on it)
    P = d.site_xpos[e.sb.end_site]
    z = d.xmat[e.sb.rod_body].reshape(6, 3, 3)[:, :, 2]
    np.testing.assert_allclose(np.cross(P[1::2] - P[0::2], z), 0.0, atol=1e-9)
    e.close()


def test_rod_spin_decays_and_stays_small_while_rolling():
    """Cables attach on the rod axis, so only the spin damper resists a rod's spin: without
    it a 40 rad/s spin of the rods in the air lasts, with it it is gone within 0.5 s; and the
    gait's ground friction no longer spins rods up to tens of rad/s."""
    left = {}
    for c in (SuperballParams().spin_damping, 0.0):
        e = SuperballEnv({"spin_damping": c})
        x = e.reset(options={"face": 2})[1]["state"]
        x[36 + 5:72:6] = 40.0
        e.set_state(x)
        _, _, _, _, info = e.step(_nominal_action(e))
        for _ in range(4):
            _, _, _, _, info = e.step(_nominal_action(e))
        left[c] = np.abs(info["state"][36 + 5:72:6]).max()
        e.close()
    assert left[0.0] > 30.0
    assert left[SuperballParams().spin_damping] < 1.0
    e = SuperballEnv()
    gait = ScriptedGait(e)
    obs, info = e.reset(options={"face": 2})
    state, fastest = None, 0.0
    for _ in range(200):  # 20 s (the free-spin model reaches about 24 rad/s here)
        a, state = gait.predict(obs, state)
        obs, _, _, _, info = e.step(a)
        fastest = max(fastest, np.abs(info["state"][36 + 5:72:6]).max())
    assert fastest < 10.0
    e.close()


# ----------------------------------------------------------------------------- gait
def _count_forward_flops(env, gait, face, seconds, heading):
    """Run the gait from ``face``; return the longest run of consecutive closed-face flops that
    each move the centroid forward along ``heading``, the displacement (2,) and the faces."""
    obs, info = env.reset(options={"face": face})
    start = info["centroid"][:2]
    faces, pos = [info["face"]], [start]
    state = None
    for _ in range(int(round(seconds / env.dt))):
        a, state = gait.predict(obs, state)
        obs, _, _, _, info = env.step(a)
        if info["face"] >= 0 and info["face"] != faces[-1]:
            faces.append(info["face"])
            pos.append(info["centroid"][:2])
    along = np.array(pos) @ heading
    # longest run of consecutive flops that each move forward along the heading
    run = best = 0
    for k in range(1, len(along)):
        run = run + 1 if along[k] > along[k - 1] + 0.1 else 0
        best = max(best, run)
    return best, info["centroid"][:2] - start, faces


@pytest.mark.slow
@pytest.mark.parametrize("face", [0, 1, 2, 5, 6, 7])
def test_scripted_gait_rolls_from_every_belt_face(env, face):
    assert face in env.belt_faces
    gait = ScriptedGait(env)
    flops, disp, faces = _count_forward_flops(env, gait, face, 60.0, env.heading)
    assert flops >= 5, faces
    assert disp @ env.heading > 5.0  # > 5 m along +x in 60 s
    # roughly along the heading: the reset turns the belt axis perpendicular to it, and the
    # contractions deform the robot, so the path deviates by about 10 degrees
    assert abs(disp[1]) < 0.3 * disp[0]
    assert set(faces) <= set(env.belt_faces)  # stays on the belt


def test_gait_follows_the_heading():
    e = SuperballEnv(heading=np.pi / 2)
    gait = ScriptedGait(e)
    flops, disp, _ = _count_forward_flops(e, gait, 2, 12.0, e.heading)
    assert flops >= 3
    assert disp[1] > 1.5 and abs(disp[0]) < 0.3 * disp[1]
    e.close()


def test_gait_velocity_mode_and_passive_face():
    e = SuperballEnv(action_mode="velocity")
    gait = ScriptedGait(e)
    flops, disp, _ = _count_forward_flops(e, gait, 1, 12.0, e.heading)
    assert flops >= 3 and disp[0] > 1.5
    # on an all-passive face the gait commands nominal rest lengths and the robot stays put
    obs, info = e.reset(options={"face": int(e.sb.topology.passive_faces[0])})
    tgt = gait.target_rest_lengths(info["ground_triangle"])
    np.testing.assert_allclose(tgt, e.nominal_rest)
    e.close()


# ----------------------------------------------------------------------------- rendering
def _egl_ok():
    try:
        r = mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 8, 8)
        r.close()
        return True
    except Exception:  # noqa: BLE001 (no GL context of any kind)
        return False


@pytest.mark.skipif(not _egl_ok(), reason="no offscreen GL context (set MUJOCO_GL=egl)")
def test_render_and_video(tmp_path):
    import imageio.v2 as imageio

    e = SuperballEnv(render_mode="rgb_array", width=160, height=120)
    e.reset(options={"face": 2})
    frame = e.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8 and frame.std() > 5
    out = record_video(e, ScriptedGait(e), tmp_path / "gait.mp4", seconds=1.0,
                       options={"face": 2})
    frames = imageio.mimread(out)
    assert len(frames) == 11 and frames[0].shape == (120, 160, 3)
    e.close()
