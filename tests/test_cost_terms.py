"""Costs written as data (gpslab.cost_terms) and the batched kinematics under them
(gpslab.kinematics), against MuJoCo's own mj_forward, mj_jac*, mj_objectVelocity and sensordata,
and against finite differences."""

from __future__ import annotations

import functools
import pickle
import sys
import time

import mujoco
import numpy as np
import pytest

from gpslab.cost_terms import NORMS, TermCost, norm_derivatives, norm_value
from gpslab.costs import fd_gradient_hessian
from gpslab.kinematics import Kinematics

PHYSICS = mujoco.mjtState.mjSTATE_PHYSICS

# a hinge/slide chain: body quats, joint refs, off-origin anchors, two joints in two bodies,
# limited and unlimited hinges, sites with their own orientation, sensors of every stage
CHAIN_XML = """
<mujoco>
  <option timestep="0.01" integrator="{integrator}"/>
  <worldbody>
    <body name="cart" pos="0.1 -0.2 1.0" quat="0.96 0.1 0.2 0.1">
      <joint name="slider" type="slide" axis="1 0.3 0" ref="0.2" limited="true" range="-2 2"/>
      <joint name="lift" type="slide" axis="0 0 1"/>
      <geom type="box" size="0.2 0.1 0.1" mass="1"/>
      <body name="pole" pos="0.05 0 0.1" euler="5 10 15">
        <joint name="hinge_1" type="hinge" axis="0 1 0" pos="0 0 -0.05" ref="0.3"/>
        <joint name="twist" type="hinge" axis="1 0 0.5" pos="0.02 0.01 0" limited="true"
               range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 1" size="0.05"/>
        <site name="tip" pos="0 0.02 1" quat="0.9 0 0.4 0"/>
        <body name="arm" pos="0 0 1" quat="0.8 0.6 0 0">
          <joint name="elbow" axis="0 0 1" pos="0.1 0 0"/>
          <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.04"/>
          <site name="hand" pos="0.5 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="slider" gear="2" ctrlrange="-1 1"/>
    <motor name="spin" joint="hinge_1"/>
    <position name="servo" joint="twist" kp="3"/>
  </actuator>
  <sensor>
    <framepos name="tip_pos" objtype="site" objname="tip"/>
    <subtreelinvel name="cart_vel" body="cart"/>
    <actuatorfrc name="push_frc" actuator="push"/>
    <jointpos name="hinge_pos" joint="hinge_1"/>
  </sensor>
</mujoco>
"""

FREE_XML = """
<mujoco>
  <worldbody>
    <body name="a" pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2">
      <joint name="s1" type="slide" axis="1 0.2 0" ref="0.3"/>
      <joint name="h1" type="hinge" axis="0 1 1" pos="0.1 0 0.2" ref="0.5"/>
      <geom size="0.1"/>
      <site name="tip" pos="0.3 0.1 -0.2" quat="0.7 0.7 0 0"/>
      <body name="b" pos="0.5 0 0" euler="10 20 30">
        <joint name="h2" type="hinge" axis="1 0 0" pos="0 0.1 0"/>
        <joint name="bb" type="ball" pos="0.1 0 0"/>
        <geom size="0.1" pos="0.2 0.1 0"/>
        <site name="s2" pos="0.2 0.3 0.1"/>
      </body>
    </body>
    <body name="f" pos="1 1 1" quat="0.5 0.5 0.5 0.5">
      <freejoint name="free"/>
      <geom size="0.1" pos="0.1 0 0"/>
      <body name="g" pos="0 0 0.4">
        <joint name="h3" type="hinge" axis="0 0 1" pos="0.1 0.1 0"/>
        <geom size="0.1" pos="0.1 0.2 0"/>
        <site name="s3" pos="0.05 0.2 0"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor name="m1" joint="h1"/></actuator>
</mujoco>
"""


def chain_model(integrator: str = "Euler") -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(CHAIN_XML.format(integrator=integrator))


@functools.cache
def gym_model(env_id: str) -> mujoco.MjModel:
    gymnasium = pytest.importorskip("gymnasium")
    env = gymnasium.make(env_id)
    try:
        return env.unwrapped.model
    finally:
        env.close()


@functools.cache
def cartpole_model() -> mujoco.MjModel:
    suite = pytest.importorskip("dm_control.suite")
    return suite.load("cartpole", "swingup").physics.model.ptr


MODELS = {"chain": chain_model, "free_ball": lambda: mujoco.MjModel.from_xml_string(FREE_XML),
          "HalfCheetah-v5": lambda: gym_model("HalfCheetah-v5"),
          "Hopper-v5": lambda: gym_model("Hopper-v5"), "cartpole": cartpole_model}


def random_qpos(m, B, rng):
    """qpos0 plus noise (quaternions un-normalised on purpose: MuJoCo normalises them)."""
    return np.asarray(m.qpos0) + rng.normal(size=(B, m.nq))


def forwarded(m, qpos, qvel=None, ctrl=None):
    """A fresh MjData after mj_forward at (qpos, qvel, ctrl)."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    if qvel is not None:
        d.qvel[:] = qvel
    if ctrl is not None:
        d.ctrl[:] = ctrl
    mujoco.mj_forward(m, d)
    return d


# -- kinematics ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(MODELS))
def test_forward_kinematics_equals_mj_forward(name):
    m = MODELS[name]()
    rng = np.random.default_rng(1)
    q = random_qpos(m, 6, rng)
    kin = Kinematics(m)
    xpos, xmat = kin.forward(q)
    sites = kin.site_pos(q, np.arange(m.nsite)) if m.nsite else None
    assert xpos.shape == (6, m.nbody, 3) and xmat.shape == (6, m.nbody, 3, 3)
    for i in range(len(q)):
        d = forwarded(m, q[i])
        np.testing.assert_allclose(xpos[i], d.xpos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(xmat[i].reshape(-1, 9), d.xmat, rtol=0, atol=1e-12)
        if m.nsite:
            np.testing.assert_allclose(sites[i], d.site_xpos, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", list(MODELS))
def test_jacobians_and_body_velocity_equal_mujoco(name):
    m = MODELS[name]()
    rng = np.random.default_rng(2)
    q, v = random_qpos(m, 3, rng), rng.normal(size=(3, m.nv))
    kin = Kinematics(m)
    jp = np.zeros((3, m.nv))
    out = np.zeros(6)
    for b in range(m.nbody):
        J, Jc = kin.body_jacobian(q, b), kin.body_jacobian(q, b, com=True)
        vel, velc = kin.body_velocity(q, v, b), kin.body_velocity(q, v, b, com=True)
        for i in range(len(q)):
            d = forwarded(m, q[i], v[i])
            mujoco.mj_jacBody(m, d, jp, None, b)
            np.testing.assert_allclose(J[i], jp, rtol=0, atol=1e-12)
            mujoco.mj_jacBodyCom(m, d, jp, None, b)
            np.testing.assert_allclose(Jc[i], jp, rtol=0, atol=1e-12)
            # mjOBJ_XBODY: the body frame's origin xpos; mjOBJ_BODY: its centre of mass xipos
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, b, out, 0)
            np.testing.assert_allclose(vel[i], out[3:], rtol=0, atol=1e-12)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, out, 0)
            np.testing.assert_allclose(velc[i], out[3:], rtol=0, atol=1e-12)
    for s in range(m.nsite):
        J = kin.site_jacobian(q, s)
        for i in range(len(q)):
            mujoco.mj_jacSite(m, forwarded(m, q[i]), jp, None, s)
            np.testing.assert_allclose(J[i], jp, rtol=0, atol=1e-12)


def test_kinematics_refuses_bad_input():
    kin = Kinematics(chain_model())
    with pytest.raises(ValueError, match=r"qpos must have shape \(B, 5\)"):
        kin.forward(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="body_id"):
        kin.body_jacobian(np.zeros((1, 5)), 99)
    with pytest.raises(TypeError, match="MjModel"):
        Kinematics("model.xml")


# -- norms ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("norm", NORMS)
def test_norm_value_gradient_hessian_against_finite_differences(norm):
    rng = np.random.default_rng(3)
    r = rng.normal(size=(5, 3))
    p = 0.3
    expected = {"quadratic": 0.5 * (r ** 2).sum(1),
                "smooth_abs": (np.sqrt(r ** 2 + p ** 2) - p).sum(1),
                "cosine": (1 - np.cos(r)).sum(1), "linear": r.sum(1)}[norm]
    np.testing.assert_allclose(norm_value(norm, r, p), expected, rtol=1e-14)
    _, g_fd, H_fd = fd_gradient_hessian(lambda z: norm_value(norm, z, p), r, eps=1e-4)
    g, h = norm_derivatives(norm, r, p)
    np.testing.assert_allclose(g, g_fd, rtol=0, atol=1e-7)
    np.testing.assert_allclose(np.einsum("bi,ij->bij", h, np.eye(3)), H_fd, rtol=0, atol=1e-5)


# -- TermCost: derivatives -----------------------------------------------------------------------
LINEAR_TERMS = [  # residuals linear in (x, u): FD of the cost is the reference for everything
    {"term": "qpos", "joint": ["slider", "twist"], "target": [0.5, -0.2], "weight": 2.0,
     "terminal_weight": 3.0},
    {"term": "qpos", "joint": "hinge_1", "norm": "cosine", "target": 0.3, "weight": 1.5},
    {"term": "qvel", "joint": ["lift", "elbow"], "norm": "smooth_abs", "param": 0.2, "weight": 0.7,
     "terminal_weight": 0.4},
    {"term": "qvel", "joint": "slider", "norm": "linear", "weight": -0.3},
    {"term": "ctrl", "actuator": ["push", "servo"], "weight": 0.1},
    {"term": "ctrl", "norm": "smooth_abs", "weight": 0.05},
]

NONLINEAR_TERMS = [
    {"term": "site_pos", "site": "hand", "axes": "xz", "target": [0.3, 1.5], "weight": 2.0,
     "terminal_weight": 1.0},
    {"term": "body_vel", "body": "arm", "axes": "xy", "norm": "smooth_abs", "weight": 0.5,
     "terminal_weight": 0.2},
    {"term": "body_vel", "body": "pole", "axes": "x", "norm": "linear", "weight": -1.0},
    {"term": "sensor", "sensor": "cart_vel", "index": [0, 2], "weight": 0.8, "terminal_weight": 0.5},
    {"term": "sensor", "sensor": "push_frc", "weight": 0.3},
    {"term": "sensor", "sensor": "tip_pos", "index": 2, "norm": "cosine", "weight": 0.2},
]


def random_points(cost, B, seed):
    rng = np.random.default_rng(seed)
    x = 0.5 * rng.normal(size=(B, cost.state_dim))
    u = rng.uniform(-0.5, 0.5, size=(B, cost.action_dim))  # inside ctrlrange: no clamping kink
    return x, u


def test_linear_residual_terms_derivatives_equal_finite_differences():
    m = chain_model()
    cost = TermCost(m, LINEAR_TERMS)
    x, u = random_points(cost, 4, 4)
    n = cost.state_dim
    d = cost.running_derivatives(x, u, np.zeros(4, dtype=int))
    l, g, H = fd_gradient_hessian(lambda z: cost.running(z[:, :n], z[:, n:], None),
                                  np.hstack([x, u]), eps=1e-4)
    np.testing.assert_allclose(d.l, l, rtol=1e-14)
    np.testing.assert_allclose(d.lx, g[:, :n], atol=1e-8)
    np.testing.assert_allclose(d.lu, g[:, n:], atol=1e-8)
    np.testing.assert_allclose(d.lxx, H[:, :n, :n], atol=1e-6)
    np.testing.assert_allclose(d.luu, H[:, n:, n:], atol=1e-6)
    np.testing.assert_allclose(d.lux, H[:, n:, :n], atol=1e-6)
    dt = cost.terminal_derivatives(x)
    lN, gN, HN = fd_gradient_hessian(cost.terminal, x, eps=1e-4)
    np.testing.assert_allclose(dt.l, lN, rtol=1e-14)
    np.testing.assert_allclose(dt.lx, gN, atol=1e-8)
    np.testing.assert_allclose(dt.lxx, HN, atol=1e-6)


def mujoco_residuals(m, terms, x, u):
    """Each term's residual at one point from MuJoCo itself (mj_forward on a fresh MjData):
    the independent reference of TermCost's values and Jacobians."""
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, x, PHYSICS)
    d.ctrl[:] = u
    mujoco.mj_forward(m, d)
    out = []
    for t in terms:
        if t["term"] == "site_pos":
            v = d.site(t["site"]).xpos[["xyz".index(a) for a in t["axes"]]]
        elif t["term"] == "body_vel":
            vel = np.zeros(6)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, d.body(t["body"]).id, vel, 0)
            v = vel[3:][["xyz".index(a) for a in t["axes"]]]
        else:
            v = np.atleast_1d(d.sensor(t["sensor"]).data[np.atleast_1d(t.get("index", 0))]) \
                if "index" in t else d.sensor(t["sensor"]).data.copy()
        out.append(v - np.asarray(t.get("target", 0.0)))
    return out


def test_nonlinear_residual_terms_gauss_newton_against_mujoco_jacobians():
    m = chain_model()
    cost = TermCost(m, NONLINEAR_TERMS)
    x, u = random_points(cost, 3, 5)
    n, N = cost.state_dim, cost.state_dim + cost.action_dim
    d = cost.running_derivatives(x, u, np.zeros(3, dtype=int))
    np.testing.assert_allclose(d.l, cost.running(x, u, None), rtol=1e-14)
    _, g, _ = fd_gradient_hessian(lambda z: cost.running(z[:, :n], z[:, n:], None),
                                  np.hstack([x, u]), eps=1e-5)
    np.testing.assert_allclose(d.lx, g[:, :n], atol=1e-6)
    np.testing.assert_allclose(d.lu, g[:, n:], atol=1e-6)
    eps = 1e-6
    for i in range(3):
        z = np.concatenate([x[i], u[i]])
        res = mujoco_residuals(m, NONLINEAR_TERMS, x[i], u[i])
        ref = np.zeros((N, N))
        for k, t in enumerate(NONLINEAR_TERMS):
            J = np.zeros((len(res[k]), N))
            for j in range(N):
                e = np.zeros(N)
                e[j] = eps
                rp = mujoco_residuals(m, [t], (z + e)[:n], (z + e)[n:])[0]
                rm = mujoco_residuals(m, [t], (z - e)[:n], (z - e)[n:])[0]
                J[:, j] = (rp - rm) / (2 * eps)
            _, h = norm_derivatives(t.get("norm", "quadratic"), res[k][None])
            ref += t["weight"] * J.T @ (h[0][:, None] * J)
        scale = np.abs(ref).max()
        np.testing.assert_allclose(d.lxx[i], ref[:n, :n], rtol=0, atol=1e-6 * scale)
        np.testing.assert_allclose(d.luu[i], ref[n:, n:], rtol=0, atol=1e-6 * scale)
        np.testing.assert_allclose(d.lux[i], ref[n:, :n], rtol=0, atol=1e-6 * scale)
    dt = cost.terminal_derivatives(x)
    _, gN, _ = fd_gradient_hessian(cost.terminal, x, eps=1e-5)
    np.testing.assert_allclose(dt.lx, gN, atol=1e-6)


# -- TermCost: values against MuJoCo --------------------------------------------------------------
def test_site_and_body_terms_equal_what_mujoco_reports():
    m = chain_model()
    terms = [{"term": "site_pos", "site": s, "axes": a, "norm": "linear", "name": f"{s}.{a}"}
             for s in ("tip", "hand") for a in "xyz"]
    terms.append({"term": "body_vel", "body": "arm", "axes": "y", "norm": "linear"})
    cost = TermCost(m, terms)
    x, u = random_points(cost, 4, 6)
    parts = cost.breakdown(x, u)
    assert list(parts) == cost.labels == [t["name"] for t in terms[:-1]] + ["body_vel:arm"]
    np.testing.assert_allclose(sum(parts.values()), cost.running(x, u, None), rtol=1e-14)
    vel = np.zeros(6)
    for i in range(4):
        d = mujoco.MjData(m)
        mujoco.mj_setState(m, d, x[i], PHYSICS)
        mujoco.mj_forward(m, d)
        for s in ("tip", "hand"):
            got = [parts[f"{s}.{a}"][i] for a in "xyz"]
            np.testing.assert_allclose(got, d.site(s).xpos, rtol=0, atol=1e-12)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, d.body("arm").id, vel, 0)
        assert abs(parts["body_vel:arm"][i] - vel[4]) < 1e-12


@pytest.mark.parametrize("integrator", ["Euler", "RK4", "implicitfast"])
def test_sensor_terms_equal_sensordata_after_mj_forward(integrator):
    """One rollout step records the sensors of its start state, under every integrator."""
    m = chain_model(integrator)
    names = ["tip_pos", "cart_vel", "push_frc", "hinge_pos"]
    cost = TermCost(m, [{"term": "sensor", "sensor": s, "index": [k], "norm": "linear",
                         "name": f"{s}[{k}]"} for s in names for k in range(m.sensor(s).dim[0])])
    x, u = random_points(cost, 5, 7)
    parts = cost.breakdown(x, u)
    for i in range(5):
        d = mujoco.MjData(m)
        mujoco.mj_setState(m, d, x[i], PHYSICS)
        d.ctrl[:] = u[i]
        mujoco.mj_forward(m, d)
        for s in names:
            got = [parts[f"{s}[{k}]"][i] for k in range(m.sensor(s).dim[0])]
            np.testing.assert_allclose(got, d.sensor(s).data, rtol=0, atol=1e-12)
    # a diverged state (NaN, or beyond MuJoCo's 1e10) reads NaN, not the sensors of a reset
    x[1, 0], x[2, 5] = np.nan, 1e11
    bad = cost.running(x, u, None)
    assert np.isnan(bad[1:3]).all() and np.isfinite(bad[[0, 3, 4]]).all()


def test_wrapped_hinge_residual_target_list_and_terminal_value():
    m = chain_model()
    cost = TermCost(m, [
        {"term": "qpos", "joint": "hinge_1", "target": 1.0, "weight": 2.0},        # unlimited
        {"term": "qpos", "joint": "twist", "target": 0.1, "weight": 0.0},          # limited
        {"term": "site_pos", "site": "tip", "axes": "zx", "target": [1.0, 0.0], "weight": 0.0,
         "terminal_weight": 4.0},
    ])
    x = np.zeros((1, cost.state_dim))
    x[0, 2] = 1.0 + 2 * np.pi + 0.1  # hinge_1: 0.1 from its target, one turn on
    x[0, 3] = 0.1 + 2 * np.pi       # twist (limited): not wrapped
    parts = cost.breakdown(x, np.zeros((1, 3)))
    assert parts["qpos:hinge_1"][0] == pytest.approx(2.0 * 0.5 * 0.1 ** 2, rel=1e-9)
    assert parts["qpos:twist"][0] == 0.0
    tip = Kinematics(m).site_pos(x[:, :m.nq], [m.site("tip").id])[0, 0]
    assert cost.terminal(x)[0] == pytest.approx(4.0 * 0.5 * ((tip[2] - 1) ** 2 + tip[0] ** 2))
    assert TermCost(m, [{"term": "qpos", "joint": "twist"}]).running(x, np.zeros((1, 3)))[0] == \
        pytest.approx(0.5 * (0.1 + 2 * np.pi) ** 2)


def test_free_and_ball_models_give_values_but_refuse_derivatives():
    m = mujoco.MjModel.from_xml_string(FREE_XML)
    cost = TermCost(m, [{"term": "site_pos", "site": "s3"}, {"term": "qvel", "joint": "free"},
                        {"term": "ctrl"}])
    rng = np.random.default_rng(8)
    x = np.hstack([random_qpos(m, 3, rng), rng.normal(size=(3, m.nv))])
    u = rng.normal(size=(3, 1))
    s3 = Kinematics(m).site_pos(x[:, :m.nq], [m.site("s3").id])[:, 0]
    dof = m.nq + m.joint("free").dofadr[0]
    expected = 0.5 * (s3 ** 2).sum(1) + 0.5 * (x[:, dof:dof + 6] ** 2).sum(1) + 0.5 * u[:, 0] ** 2
    np.testing.assert_allclose(cost.running(x, u, None), expected, rtol=1e-12)
    with pytest.raises(ValueError, match=r"\['site_pos:s3'\] depend on the qpos of free or ball "
                                         r"joints \['free'\]"):
        cost.running_derivatives(x, u, None)
    d = TermCost(m, [{"term": "qvel", "joint": ["free", "bb"]}, {"term": "site_pos", "site": "tip"}]
                 ).running_derivatives(x, u, None)  # no quaternion in these residuals' chains
    assert np.isfinite(d.lxx).all()


# -- configuration -------------------------------------------------------------------------------
@pytest.mark.parametrize("term, message", [
    ({"term": "qpos", "joint": "hinge_2"},
     "cost term 1 (qpos): no joint 'hinge_2' in the model; its joints: "
     "['slider', 'lift', 'hinge_1', 'twist', 'elbow']"),
    ({"term": "site_pos", "site": "tipp", "name": "height"},
     "cost term 1 (height): no site 'tipp' in the model; its sites: ['tip', 'hand']"),
    ({"term": "body_vel", "body": "torso"}, "no body 'torso' in the model; its bodies: ['world', 'cart'"),
    ({"term": "sensor", "sensor": "touch"},
     "no sensor 'touch' in the model; its sensors: ['tip_pos', 'cart_vel'"),
    ({"term": "ctrl", "actuator": ["push", "pull"]}, "no actuator 'pull' in the model; its actuators"),
    ({"term": "qpos", "joint": "slider", "wieght": 1.0}, "cost term 1 (qpos): unknown key(s) ['wieght']"),
    ({"term": "qacc", "joint": "slider"}, "unknown term kind 'qacc'; kinds: ['qpos', 'qvel'"),
    ({"term": "qpos", "joint": "slider", "norm": "cosh"}, "unknown norm 'cosh'; norms: ['quadratic'"),
    ({"term": "site_pos", "site": "tip", "axes": "xw"}, "axes must be a non-empty string"),
    ({"term": "qvel", "joint": ["slider", "lift"], "target": [1, 2, 3]},
     "target has 3 entries, the residual has 2"),
    ({"term": "qpos", "joint": "slider", "weight": -1.0}, "weight -1.0 < 0 on the quadratic norm"),
    ({"term": "qpos", "joint": "slider", "norm": "cosine", "terminal_weight": -2},
     "terminal_weight -2.0 < 0 on the cosine norm"),
    ({"term": "qpos", "joint": "slider", "weight": float("nan")}, "weight must be a finite number"),
    ({"term": "ctrl", "terminal_weight": 1.0}, "a ctrl term has no terminal_weight"),
    ({"term": "qpos", "joint": "slider", "param": 0.2}, "'param' applies to the smooth_abs norm only"),
    ({"term": "sensor", "sensor": "tip_pos", "index": [3]}, "index must list distinct components"),
])
def test_bad_terms_are_refused_naming_the_term(term, message):
    ok = {"term": "qvel", "joint": "slider"}
    with pytest.raises(ValueError) as err:
        TermCost(chain_model(), [ok, term])
    assert message in str(err.value)


def test_from_config_takes_omegaconf_yaml_and_plain_lists():
    omegaconf = pytest.importorskip("omegaconf")
    node = omegaconf.OmegaConf.create("""
    cost:
      terms:
        - {term: qpos, joint: hinge_1, norm: cosine, target: 0.0, weight: 1.0}
        - {term: qvel, joint: [slider, hinge_1], weight: 0.01}
        - {term: site_pos, site: tip, axes: z, target: 1.0, weight: 5.0, terminal_weight: 10.0}
        - {term: body_vel, body: pole, axes: x, norm: linear, weight: -1.0}
        - {term: sensor, sensor: cart_vel, index: [0], weight: 1.0}
        - {term: ctrl, weight: 0.001}
    """)
    m = chain_model()
    a = TermCost.from_config(m, node.cost)
    b = TermCost.from_config(m, omegaconf.OmegaConf.to_container(node.cost.terms))
    x, u = random_points(a, 6, 9)
    np.testing.assert_array_equal(a.running(x, u, None), b.running(x, u, None))
    np.testing.assert_array_equal(a.terminal(x), b.terminal(x))
    assert a.labels == ["qpos:hinge_1", "qvel:slider,hinge_1", "site_pos:tip", "body_vel:pole",
                        "sensor:cart_vel", "ctrl"]
    c = pickle.loads(pickle.dumps(a))  # the sensor pool is rebuilt after unpickling
    np.testing.assert_array_equal(c.running(x, u, None), a.running(x, u, None))
    with pytest.raises(ValueError, match=r"expected the single key 'terms', got \['weights'\]"):
        TermCost.from_config(m, {"terms": [], "weights": 1})
    with pytest.raises(TypeError, match="list of mappings"):
        TermCost(m, "qpos")


# -- speed: batched, no Python loop over points -----------------------------------------------------
def _python_calls(fn) -> int:
    """The number of Python and C function calls while fn() runs."""
    count = 0

    def prof(frame, event, arg):
        nonlocal count
        count += event in ("call", "c_call")

    sys.setprofile(prof)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return count


def test_halfcheetah_batch_has_no_python_loop_over_points(capsys):
    m = gym_model("HalfCheetah-v5")
    cost = TermCost(m, [
        {"term": "body_vel", "body": "torso", "axes": "x", "norm": "linear", "weight": -1.0},
        {"term": "qpos", "joint": "rooty", "norm": "cosine", "weight": 0.5},
        {"term": "qpos", "joint": "rootz", "target": 0.0, "weight": 1.0, "terminal_weight": 1.0},
        {"term": "qvel", "joint": ["bthigh", "fthigh"], "norm": "smooth_abs", "weight": 0.01},
        {"term": "ctrl", "weight": 0.1},
    ])
    rng = np.random.default_rng(10)
    small, big = (np.hstack([random_qpos(m, B, rng), rng.normal(size=(B, m.nv))]) for B in (10, 2000))
    us, ub = rng.uniform(-1, 1, (10, 6)), rng.uniform(-1, 1, (2000, 6))
    assert _python_calls(lambda: cost.running(small, us, None)) == \
        _python_calls(lambda: cost.running(big, ub, None))
    assert _python_calls(lambda: cost.running_derivatives(small, us, None)) == \
        _python_calls(lambda: cost.running_derivatives(big, ub, None))
    t0 = time.thread_time()  # CPU time of this thread: other processes on the machine do not count
    for _ in range(5):
        cost.running(big, ub, None)
    per_point = (time.thread_time() - t0) / 5 / 2000
    t0 = time.thread_time()
    cost.running_derivatives(big[:200], ub[:200], None)
    per_deriv = (time.thread_time() - t0) / 200
    with capsys.disabled():
        print(f"\nHalfCheetah-v5 TermCost (5 terms), thread CPU time: {per_point * 1e6:.2f} us per "
              f"point (batch 2000), derivatives {per_deriv * 1e6:.1f} us per point (batch 200)")
