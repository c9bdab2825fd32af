"""Rough ground for SUPERball (``gpslab.envs.superball.terrain``): the height function, the
MuJoCo height field built from it, and the env on it.

References: closed-form heights far from the start (a plane of the given grade), MuJoCo's own
ray casting (``mj_ray``) against the compiled height field, and contact equilibrium of a probe
capsule; the flat default is checked against the plane model bit for bit.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported anywhere below

import math  # noqa: E402

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import gpslab  # noqa: E402, F401  (registers the ids)
from gpslab.envs.superball import ScriptedGait, SuperballEnv, SuperballModel  # noqa: E402
from gpslab.envs.superball.terrain import BLEND_WIDTH, Ground, height  # noqa: E402

ENV_ID = "gpslab/SUPERball-MJCF-v0"
ROUGH = Ground(bumps=0.08, slope_deg=-6.0, slope_direction=0.7, size=8.0, seed=2)


def _floor(m: mujoco.MjModel) -> int:
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")


def _ray_down(m, d, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World z (k,) where vertical rays at ``xy`` (k, 2) hit, and the geom ids they hit."""
    gid = np.zeros(1, np.int32)
    z, ids = np.empty(len(xy)), np.empty(len(xy), int)
    for n, (x, y) in enumerate(xy):
        dist = mujoco.mj_ray(m, d, np.array([x, y, 20.0]), np.array([0.0, 0.0, -1.0]), None, 1,
                             -1, gid)
        z[n], ids[n] = 20.0 - dist, gid[0]
    return z, ids


# ---------------------------------------------------------------------------- flat default ----
def test_a_flat_ground_is_the_plane_model_unchanged():
    base = SuperballModel()
    xml = base.to_xml()
    for g in (None, {}, Ground(), {"size": 10.0, "seed": 3, "bump_width": 0.3}):
        sm = SuperballModel(ground=g)
        assert sm.ground.flat
        assert sm.to_xml() == xml
    m = base.model
    assert m.nhfield == 0
    assert m.geom_type[_floor(m)] == mujoco.mjtGeom.mjGEOM_PLANE
    np.testing.assert_array_equal(m.geom_pos[_floor(m)], 0.0)


def test_flat_env_rollouts_are_bit_identical_to_the_default():
    actions = np.random.default_rng(0).uniform(-1, 1, size=(15, 12))
    runs = []
    for kw in ({}, {"ground": None}, {"ground": {}}):
        env = gym.make(ENV_ID, horizon=100, **kw)
        obs, _ = env.reset(options={"face": 1})
        out = [obs]
        for a in actions:
            obs, *_ = env.step(a)
            out.append(obs)
        runs.append(np.array(out))
        env.close()
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])
    assert np.abs(runs[0][-1] - runs[0][0]).max() > 1e-3  # the actions did move the robot


def test_rest_poses_are_the_flat_ones_on_any_ground():
    q0, a0 = SuperballModel().rest_poses()
    q1, a1 = SuperballModel(ground=ROUGH).rest_poses()
    assert np.array_equal(q0, q1) and np.array_equal(a0, a1)


# ------------------------------------------------------------------------- height function ----
def test_the_start_disc_is_flat_and_the_bumps_stay_in_range():
    g = Ground(bumps=0.1, slope_deg=7.0, flat_radius=1.5, seed=5)
    rng = np.random.default_rng(1)
    r, phi = 1.5 * np.sqrt(rng.uniform(size=2000)), rng.uniform(0, 2 * np.pi, 2000)
    inside = np.stack([r * np.cos(phi), r * np.sin(phi)], -1)
    assert np.all(height(g, inside) == 0.0)
    b = Ground(bumps=0.1, seed=5)
    z = height(b, rng.uniform(-25, 25, size=(20000, 2)))
    assert z.min() >= 0.0 and z.max() <= 0.1
    assert z.max() > 0.09 and np.mean(z > 0.01) > 0.3  # real bumps, over much of the ground
    # a pure function of the ground: same seed same bumps, another seed others
    xy = rng.uniform(-10, 10, size=(500, 2))
    assert np.array_equal(height(b, xy), height(Ground(bumps=0.1, seed=5), xy))
    assert np.abs(height(b, xy) - height(Ground(bumps=0.1, seed=6), xy)).max() > 0.05


def test_the_slope_is_a_plane_of_the_grade_beyond_the_blend():
    g = Ground(slope_deg=8.0, slope_direction=2.0, flat_radius=2.0)
    d, n = np.array([math.cos(2.0), math.sin(2.0)]), np.array([-math.sin(2.0), math.cos(2.0)])
    s = np.linspace(3.01, 25.0, 50)
    grade = math.tan(math.radians(8.0))
    for t in (-7.0, 0.0, 4.0):  # constant across the slope direction
        ahead = height(g, s[:, None] * d + t * n)
        behind = height(g, -s[:, None] * d + t * n)
        np.testing.assert_allclose(ahead, grade * (s - 2.0 - BLEND_WIDTH / 2), rtol=1e-12)
        np.testing.assert_allclose(behind, -ahead, rtol=1e-12)
    # the blend joins grade 0 to the full grade with a continuous slope (no kink)
    u = np.linspace(-3.5, 3.5, 7001)
    z = height(g, u[:, None] * d)
    dz = np.diff(z) / np.diff(u)
    assert np.abs(np.diff(dz)).max() < 1e-3
    assert abs(dz[0] - grade) < 1e-9 and abs(dz[3500]) < 1e-12
    downhill = Ground(slope_deg=-8.0, slope_direction=2.0)
    np.testing.assert_allclose(height(downhill, s[:, None] * d), -grade * (s - 2.5), rtol=1e-12)


# ---------------------------------------------------------------------------- height field ----
def test_the_height_field_follows_height_at_world_points():
    sm = SuperballModel(ground=ROUGH)
    flat = SuperballModel().model
    m = sm.model
    d = mujoco.MjData(m)
    d.qpos[2::7] += 50.0  # the robot out of the rays' way (they start at z = 20)
    mujoco.mj_forward(m, d)
    f, f0 = _floor(m), _floor(flat)
    assert m.nhfield == 1 and m.geom_type[f] == mujoco.mjtGeom.mjGEOM_HFIELD
    for attr in ("geom_friction", "geom_solref", "geom_solimp", "geom_contype",
                 "geom_conaffinity", "geom_condim", "geom_matid"):
        np.testing.assert_array_equal(getattr(m, attr)[f], getattr(flat, attr)[f0], err_msg=attr)
    x, _ = ROUGH.grid()
    h = x[1] - x[0]
    rng = np.random.default_rng(3)
    # at the samples the surface is height() up to float32 storage
    idx = rng.integers(1, len(x) - 1, size=(300, 2))
    nodes = np.stack([x[idx[:, 0]], x[idx[:, 1]]], -1)
    z, ids = _ray_down(m, d, nodes)
    assert np.all(ids == f)
    np.testing.assert_allclose(z, height(ROUGH, nodes), atol=2e-6)
    assert z.min() < -0.3 and z.max() > 0.3  # below 0 (downhill) and above (uphill, bumps)
    # between them, MuJoCo's triangles stay within the cell's corner heights, and near height()
    xy = rng.uniform(-7.9, 7.9, size=(400, 2))
    z, ids = _ray_down(m, d, xy)
    assert np.all(ids == f)
    i0 = np.floor((xy + ROUGH.size) / h)
    corners = np.stack([height(ROUGH, (i0 + c) * h - ROUGH.size)
                        for c in ([0, 0], [0, 1], [1, 0], [1, 1])])
    assert np.all(z >= corners.min(0) - 2e-6) and np.all(z <= corners.max(0) + 2e-6)
    assert np.abs(z - height(ROUGH, xy)).max() < 0.02


def test_a_capsule_rests_on_the_slope_at_the_right_height():
    g = Ground(slope_deg=8.0, size=8.0)
    sm = SuperballModel(ground=g)
    spec = sm.spec.copy()
    th = math.radians(8.0)
    r = 0.05
    starts = [(5.0, 1.0), (-5.0, -1.0), (0.0, 1.0)]  # uphill (z > 0), downhill (z < 0), flat
    for k, (x, y) in enumerate(starts):
        # axis along the fall line, tilted by the grade: it lies on the incline along its length
        quat = [math.cos((math.pi / 2 - th) / 2), 0.0, math.sin((math.pi / 2 - th) / 2), 0.0]
        if x == 0.0:
            quat = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]
        body = spec.worldbody.add_body(name=f"probe{k}", quat=quat,
                                       pos=[x, y, float(height(g, [x, y])) + r + 0.05])
        body.add_freejoint()
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, 0.3, 0], mass=10.0,
                      solref=list(sm.params.contact_solref), solimp=list(sm.params.contact_solimp))
    m = spec.compile()
    d = mujoco.MjData(m)
    q0, a0 = sm.rest_poses()
    d.qpos[:42], d.act[:] = q0[0], a0[0]  # the robot rests in the middle, away from the probes
    mujoco.mj_step(m, d, int(1.5 / m.opt.timestep))
    for k, (x, _y) in enumerate(starts):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"probe{k}")
        c = d.xpos[bid]
        expect = float(height(g, c[:2])) + r / math.cos(th if x != 0.0 else 0.0)
        assert abs(c[2] - expect) < 3e-3, (k, c, expect)  # contact penetration ~ mm
        # no sliding down the fall line (friction 1 > tan(8 deg)); a capsule may roll sideways
        # (a neutral direction: it does so at ~1 mm/s, set off by the triangles' diagonals)
        assert abs(c[0] - x) < 1e-3, (k, c)
    assert np.abs(d.qvel[:36]).max() < 0.05  # the robot rests on the flat start disc


def test_the_height_field_exports_to_mjcf():
    sm = SuperballModel(ground=Ground(bumps=0.05, slope_deg=3.0, size=4.0, resolution=0.2))
    m2 = mujoco.MjModel.from_xml_string(sm.to_xml())
    np.testing.assert_allclose(m2.hfield_data, sm.model.hfield_data, atol=1e-6)
    np.testing.assert_allclose(m2.geom_pos[_floor(m2)], sm.model.geom_pos[_floor(sm.model)],
                               atol=1e-6)  # MJCF keeps about 7 digits
    assert m2.geom_pos[_floor(m2)][2] < -0.05  # the downhill side lies below z = 0


# -------------------------------------------------------------------------------- the env ----
def test_the_scripted_gait_rolls_forward_over_bumps():
    ground = {"bumps": 0.05, "flat_radius": 1.0, "size": 12.0}
    env = gym.make(ENV_ID, ground=ground, horizon=1000)
    assert env.unwrapped.ground == Ground(bumps=0.05, flat_radius=1.0, size=12.0)
    assert env.unwrapped.model.nhfield == 1
    obs, info = env.reset(options={"face": 0})
    x0 = info["centroid"].copy()
    gait, state = ScriptedGait(env), None
    m, d = env.unwrapped.model, env.unwrapped.data
    highest = 0.0  # the highest contact with the floor: the robot did roll over bumps
    for _ in range(200):  # 20 s
        action, state = gait.predict(obs, state)
        obs, _, _, truncated, info = env.step(action)
        assert not info["sim_unstable"]
        for c in d.contact[: d.ncon]:
            if _floor(m) in (c.geom1, c.geom2):
                highest = max(highest, c.pos[2])
    env.close()
    assert info["centroid"][0] - x0[0] > 2.5  # m in 20 s (about 6 m on flat ground)
    assert highest > 0.01


# ---------------------------------------------------------------------------- bad values -----
@pytest.mark.parametrize("field, value", [
    ("bumps", -0.01), ("bumps", float("nan")), ("bumps", "high"), ("bump_width", 0.0),
    ("slope_deg", 25.0), ("slope_deg", -20.5), ("flat_radius", -1.0), ("size", 0.0),
    ("size", 2.5), ("resolution", 0.0), ("resolution", 0.001), ("seed", 1.5), ("seed", True),
    ("seed", -1), ("slope_direction", float("inf")),
])
def test_bad_ground_values_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"ground.{field}"):
        Ground(**{field: value})
    with pytest.raises(ValueError, match=f"ground.{field}"):
        SuperballEnv(ground={field: value})


def test_bumps_need_cells_that_resolve_them():
    Ground(resolution=0.3)  # no bumps: any resolution
    with pytest.raises(ValueError, match="ground.resolution.*bump_width"):
        Ground(bumps=0.05, bump_width=0.5, resolution=0.3)


def test_unknown_keys_and_types_are_refused():
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['bump'\].*'bumps'"):
        Ground.from_value({"bump": 0.05})
    with pytest.raises(ValueError, match="unknown key"):
        gym.make(ENV_ID, ground={"slope": 5.0})
    with pytest.raises(TypeError, match="ground must be"):
        Ground.from_value(0.05)
    assert Ground.from_value(None) == Ground() and Ground.from_value(ROUGH) is ROUGH
    with pytest.raises(ValueError, match=r"xy must have shape \(\.\.\., 2\)"):
        height(ROUGH, np.zeros(3))
