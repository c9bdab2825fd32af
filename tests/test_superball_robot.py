"""SUPERball as a robot: the sensors a real one has (rod IMUs, encoders, tensions, a position
fix), their noise, the attitude filter, goals in the observation, and Waypoints."""

import gymnasium as gym
import numpy as np
import pytest

import gpslab.envs  # noqa: F401
from gpslab.envs.superball import ScriptedGait
from gpslab.envs.superball.goals import Waypoints, pursuit_bearing
from gpslab.envs.superball.model import MAGNETIC_FIELD
from gpslab.envs.superball.rotations import heading_frame
from gpslab.envs.superball.sensors import AttitudeFilter, SensorNoise, robot_obs_dim, triad_attitude

ID = "gpslab/SUPERball-MJCF-v0"


def robot_env(**kw):
    kw.setdefault("horizon", 10_000)
    return gym.make(ID, obs="robot", **kw).unwrapped


def axis_errors_deg(env, obs):
    """Angle (deg) between each rod axis the observation gives and the true one (goal frame)."""
    est = obs[:18].reshape(6, 3)
    true = env._zax @ env._heading_frame.T
    return np.degrees(np.arccos(np.clip(np.sum(est * true, axis=1), -1.0, 1.0)))


def random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)],
                    axis=1)


def test_compiled_filter_step_equals_the_numpy_reference():
    rng = np.random.default_rng(0)
    R0 = random_rotations(rng, 6)
    a, f = AttitudeFilter(gain=0.7, bias_gain=0.2), AttitudeFilter(gain=0.7, bias_gain=0.2)
    for filt in (a, f):
        filt.R, filt.bias = R0.copy(), np.zeros((6, 3))
    for k in range(20):
        acc = 0.1 * rng.normal(size=(6, 3)) + np.array([0, 0, 9.81]) * (k % 2)  # gated, trusted
        gyro, mag = rng.normal(size=(6, 3)), rng.normal(scale=30.0, size=(6, 3))
        a.update(acc, gyro, mag, 0.002)
        f.update_fast(acc, gyro, mag, 0.002)
    np.testing.assert_allclose(f.R, a.R, atol=1e-12)
    np.testing.assert_allclose(f.bias, a.bias, atol=1e-12)
    np.testing.assert_allclose(np.einsum("rij,rkj->rik", f.R, f.R), np.broadcast_to(np.eye(3), (6, 3, 3)),
                               atol=1e-12)


def test_triad_recovers_a_rotation_from_gravity_and_the_field():
    rng = np.random.default_rng(1)
    R = random_rotations(rng, 5)                        # world-from-body
    up_body = np.einsum("nji,j->ni", R, [0.0, 0.0, 9.81])
    mag_body = np.einsum("nji,j->ni", R, MAGNETIC_FIELD * 1e6)
    np.testing.assert_allclose(triad_attitude(up_body, mag_body), R, atol=1e-12)


def test_magnetometer_and_accelerometer_read_the_world_in_the_rod_frame():
    env = robot_env(sensor_noise={"scale": 0.0})
    env.reset(seed=0, options={"face": 2})
    sl = env.sb.sensor_slices
    R = env.data.xmat[env.sb.rod_body].reshape(6, 3, 3)   # world-from-rod
    mag = env.data.sensordata[sl["magnetometer"]].reshape(6, 3)
    np.testing.assert_allclose(mag, R.transpose(0, 2, 1) @ MAGNETIC_FIELD, atol=1e-12)
    acc = env.data.sensordata[sl["imu"]].reshape(6, 3)     # at rest: +g up, nearly
    up = np.einsum("rij,rj->ri", R, acc)
    assert np.all(np.abs(up[:, 2] - 9.81) < 0.3), up


def test_robot_observation_layout_and_rest_accuracy():
    env = robot_env(sensor_noise={"scale": 0.0})
    obs, info = env.reset(seed=0, options={"face": 0})
    assert obs.shape == (robot_obs_dim(12),) == env.observation_space.shape == (48,)
    assert axis_errors_deg(env, obs).max() < 1.5
    np.testing.assert_allclose(obs[18:36], 0.0, atol=1e-6)          # at rest: no rotation
    np.testing.assert_allclose(obs[36:], env.data.act[:12], atol=1e-12)   # the encoders
    np.testing.assert_allclose(info["position_fix"], info["centroid"][:2], atol=1e-12)
    env2 = robot_env(sensor_tensions=True)
    assert env2.reset(seed=0)[0].shape == (72,)


def test_gyroscope_integration_tracks_the_rods_while_rolling():
    """Noise-free, the filter with no correction (gain 0) is the gyroscope alone: it must
    follow every rod through 10 s of rolling to within the start's TRIAD error; the default
    filter (with the accelerometer's pull, which flops disturb) within 10 degrees."""
    for gain, bound in ((0.0, 1.5), (0.3, 10.0)):
        env = robot_env(sensor_noise={"scale": 0.0})
        env.sensors.filter.gain = gain
        env.sensors.filter.bias_gain = 0.0 if gain == 0 else env.sensors.filter.bias_gain
        obs, _ = env.reset(seed=0, options={"face": 0})
        gait, worst = ScriptedGait(env), 0.0
        for _ in range(100):
            a, _ = gait.predict(obs)
            obs, _, _, _, info = env.step(a)
            worst = max(worst, axis_errors_deg(env, obs).max())
        assert info["centroid"][0] > 2.0                 # it rolled
        assert worst < bound, (gain, worst)
    # the angular velocities too: the gyroscope turned into the goal frame by the filter's
    # attitude matches the rods' true ones (the sample is one physics step old)
    env = robot_env(sensor_noise={"scale": 0.0})
    env.set_heading(0.7)
    obs, _ = env.reset(seed=0, options={"face": 0})
    env.set_heading(0.7)
    obs, gait, errs, peak = env.current_observation(), ScriptedGait(env), [], 0.0
    for _ in range(60):
        obs, *_ = env.step(gait.predict(obs)[0])
        R = env.data.xmat[env.sb.rod_body].reshape(6, 3, 3)
        w = np.einsum("rij,rj->ri", R, env.data.qvel.reshape(6, 6)[:, 3:]) @ env._heading_frame.T
        errs.append(np.linalg.norm(obs[18:36].reshape(6, 3) - w, axis=1))
        peak = max(peak, np.linalg.norm(w, axis=1).max())
    assert peak > 2.0 and np.median(errs) < 0.3, (peak, np.median(errs))


def test_noise_levels_and_biases_are_what_the_docs_say():
    env = robot_env()
    env.reset(seed=3, options={"face": 0})
    S, sd = env.sensors, env.data.sensordata.copy()
    S.draw_period(np.random.default_rng(0), 4000)
    acc = np.stack([S._imu(sd, S._noise[k])[0] for k in range(4000)])
    true = sd[env.sb.sensor_slices["imu"]].reshape(6, 3)
    n = SensorNoise()
    assert abs(acc.std(axis=0).mean() - n.accel_std) < 0.1 * n.accel_std
    bias = acc.mean(axis=0) - true
    assert np.all(np.abs(bias) <= n.accel_bias + 0.01) and np.abs(bias).max() > 0.02
    biases = []
    for seed in range(2):
        env.reset(seed=seed)
        biases.append(env.sensors._bias["gyro"].copy())
    assert not np.allclose(biases[0], biases[1])       # drawn per episode
    gyro = np.stack([S._imu(sd, S._noise[k])[1] for k in range(4000)])
    assert abs(gyro.std(axis=0).mean() - n.gyro_std) < 0.1 * n.gyro_std
    mag = np.stack([S._imu(sd, S._noise[k])[2] for k in range(4000)])
    assert abs(mag.std(axis=0).mean() - n.mag_std) < 0.1 * n.mag_std
    fixes = np.array([env.step(np.zeros(12))[4]["position_fix"] - env._P.mean(axis=0)[:2]
                      for _ in range(200)])
    assert 0.07 < fixes.std() < 0.13
    with pytest.raises(ValueError, match="unknown key"):
        robot_env(sensor_noise={"accel_sd": 1.0})
    with pytest.raises(ValueError, match="gyro_std"):
        robot_env(sensor_noise={"gyro_std": -1.0})


def test_set_heading_turns_the_goal_frame_and_the_reward():
    env = robot_env(sensor_noise={"scale": 0.0})
    obs0, _ = env.reset(seed=0, options={"face": 0})
    env.set_heading(np.pi / 2)
    obs1 = env.current_observation()
    world = obs0[:18].reshape(6, 3)                        # heading 0: goal frame = world
    np.testing.assert_allclose(obs1[:18].reshape(6, 3), world @ heading_frame(
        np.array([0.0, 1.0])).T, atol=1e-12)
    np.testing.assert_allclose(obs1[36:], obs0[36:])      # the encoders do not turn
    st = gym.make(ID, horizon=100).unwrapped
    o0, _ = st.reset(seed=0, options={"face": 0})
    st.set_heading(np.pi)                                  # x and y of every rod end flip
    o1 = st.current_observation()
    flip = np.tile([-1.0, -1.0, 1.0], 24)
    np.testing.assert_allclose(o1[:72], o0[:72] * flip, atol=1e-12)
    assert np.abs(o0[:72:3]).max() > 0.5
    np.testing.assert_allclose(st.cost.heading, [-1.0, 0.0], atol=1e-12)
    gait = ScriptedGait(st)
    for _ in range(20):
        x = st.get_state()
        _, _, _, _, info = st.step(gait.predict(None)[0])
    v = st.cost.centroid_velocity(x[None])[0, :2]         # the reward follows the new heading
    assert info["reward_forward"] == pytest.approx(-v[0], abs=1e-12) and abs(v[0]) > 0.05
    with pytest.raises(ValueError, match="heading"):
        st.set_heading([0.0, 0.0])


def test_robot_observations_are_not_a_function_of_the_state():
    env = robot_env()
    _, info = env.reset(seed=0)
    with pytest.raises(ValueError, match="not a function of the state"):
        env.observation(info["state"])


def test_pursuit_bearing_geometry():
    a, b = np.zeros(2), np.array([10.0, 0.0])
    np.testing.assert_allclose(pursuit_bearing(np.array([2.0, 0.0]), a, b, 3.0), [1.0, 0.0])
    d = pursuit_bearing(np.array([2.0, 3.0]), a, b, 3.0)   # 3 m left of the line: back at 45 deg
    np.testing.assert_allclose(d, [np.sqrt(0.5), -np.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(pursuit_bearing(np.array([9.0, 1.0]), a, b, 3.0),
                               np.array([1.0, -1.0]) / np.sqrt(2))   # clipped at the end


def test_waypoints_advance_and_terminate():
    """The scripted gait rolling along +x past two waypoints on its line shows the bookkeeping:
    reached waypoints are counted once, in order, and the episode ends at the last."""
    env = Waypoints(gym.make(ID, horizon=100), [(1.5, 0.0), (3.0, 0.0)], radius=1.0)
    _, info = env.reset(seed=0, options={"face": 0})
    assert info["waypoint"] == 0 and info["reached"] == 0
    gait = ScriptedGait(env)
    obs, done, steps = env.unwrapped.current_observation(), False, 0
    while not done:
        a, _ = gait.predict(obs)
        obs, _, terminated, truncated, info = env.step(a)
        done, steps = terminated or truncated, steps + 1
    assert terminated and info["reached"] == 2 and steps < 100
    assert info["reached_time"] == sorted(info["reached_time"])
    with pytest.raises(ValueError, match="waypoints"):
        Waypoints(gym.make(ID), [1.0, 2.0])
    with pytest.raises(TypeError, match="set_heading"):
        Waypoints(gym.make("Pendulum-v1"), [(1.0, 2.0)])


def test_max_turn_keeps_the_goal_near_the_direction_of_travel():
    """A goal behind the robot is asked for at most max_turn off its travel direction."""
    env = Waypoints(gym.make(ID, horizon=200), [(-20.0, 0.0)], max_turn=np.deg2rad(20.0),
                    travel_window=2.0)
    obs, info = env.reset(seed=0, options={"face": 0})
    u = env.unwrapped
    a20 = np.deg2rad(20.0)
    np.testing.assert_allclose(np.abs(u.heading), [np.cos(a20), np.sin(a20)], atol=1e-9)
    gait = ScriptedGait(env)
    start = info["centroid"][:2].copy()
    for _ in range(120):
        obs, _, _, _, info = env.step(gait.predict(obs)[0])
    travel = env._trail[-1] - env._trail[-21]
    angle = np.degrees(np.arccos(travel @ u.heading / np.linalg.norm(travel)))
    assert np.linalg.norm(info["centroid"][:2] - start) > 2.5
    assert angle == pytest.approx(20.0, abs=1e-6)   # the gait's own travel + 20 deg
    unlimited = Waypoints(gym.make(ID, horizon=200), [(-20.0, 0.0)])
    unlimited.reset(seed=0, options={"face": 0})
    np.testing.assert_allclose(unlimited.unwrapped.heading, [-1.0, 0.0], atol=0.05)
    with pytest.raises(ValueError, match="max_turn"):
        Waypoints(gym.make(ID), [(1.0, 0.0)], max_turn=-1.0)


@pytest.mark.slow
def test_the_shipped_robot_policy_rolls_from_its_own_sensors():
    """superball_robot (gpslab.policies) along a line for 20 s from two belt faces, on reset
    seeds no training or report used: faster than the scripted gait's 0.29 m/s, near the line."""
    from gpslab.algos import load_policy

    model = load_policy("superball_robot")
    for face, seed in ((0, 424242), (6, 434343)):
        env = Waypoints(gym.make(ID, obs="robot", horizon=200), [(100.0, 0.0)], terminate=False)
        obs, info = env.reset(seed=seed, options={"face": face})
        x0 = info["centroid"][:2].copy()
        for _ in range(200):
            obs, _, _, _, info = env.step(model.predict(obs)[0])
        d = info["centroid"][:2] - x0
        assert d[0] / 20.0 > 0.3 and abs(d[1]) < 1.0, (face, d)


def test_a_reset_restores_the_goal_so_a_seed_gives_the_same_episode():
    env, fresh = robot_env(), robot_env()
    env.reset(seed=0)
    env.set_heading(1.0)
    for _ in range(3):
        env.step(np.zeros(12))
    a, _ = env.reset(seed=4, options={"face": 1})
    b, _ = fresh.reset(seed=4, options={"face": 1})
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(env.heading, [1.0, 0.0])
    np.testing.assert_allclose(env.cost.heading, [1.0, 0.0])


def test_max_turn_holds_while_the_robot_does_not_move():
    """No motion: the goal stays within max_turn of the reset pose's direction, step after step."""
    env = Waypoints(gym.make(ID, horizon=50), [(-20.0, 0.0)], max_turn=np.deg2rad(20.0))
    env.reset(seed=0, options={"face": 0})
    for _ in range(10):
        env.step(np.zeros(12, dtype=np.float32))
        h = env.unwrapped.heading
        assert np.degrees(np.arccos(np.clip(h[0], -1, 1))) == pytest.approx(20.0, abs=1e-6)
