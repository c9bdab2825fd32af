"""SUPERball six-bar tensegrity: parameters, topology and the MuJoCo model built from them.

The model is built in code with :class:`mujoco.MjSpec` from one frozen dataclass,
:class:`SuperballParams`, and can be exported as MJCF (:meth:`SuperballModel.export_xml`) to open
in MuJoCo's viewer (``python -m mujoco.viewer --mjcf=superball.xml``).

Geometry (the standard six-bar / expanded octahedron): three pairs of parallel rods, one pair
along each world axis, the rods of a pair ``pair_spacing`` apart (default half a rod length).
Rod ``i`` has ends (nodes) ``2i`` and ``2i + 1``; rods 0, 1 lie along x (offset in z), 2, 3 along
y (offset in x) and 4, 5 along z (offset in y). Each node is joined by cables to its four nearest
nodes on non-parallel rods (ideal length ``sqrt(3/8) L``, 1.031 m for L = 1.684 m), which lie on
three other rods: both ends of one rod and one end of each rod of the remaining pair (node 0:
both ends of rod 3, one end of rods 4 and 5); its parallel partner's end is nearer
(``pair_spacing``) but is not a cable. The 24 cables partition into the 8
*closed* triangular faces; the other 12 faces of the icosahedron are *open* (two cables and the
gap between parallel rod ends).

Cables pull and never push. Every cable is a spatial tendon between two end-cap sites and a
``general`` tendon actuator with an affine bias and ``forcerange="-max_tension 0"``:
``force = k * r - k * l - c * ldot`` clamped to ``[-max_tension, 0]`` (negative = pulling), i.e.
tension ``= clip(k (l - r) + c ldot, 0, max_tension)``, where ``l`` is the cable length, ``r`` its
rest length. An actuated cable keeps ``r`` in its activation (``dyntype="integrator"``, control =
rest-length velocity in m/s limited to ``+-motor_speed``, ``actrange`` = the rest-length range):
the activation *is* the motor position. A passive cable has gain 0 and ``r`` fixed in its bias.
``passive_cable="tendon"`` instead models passive cables as tendons with a dead-band spring
(``springlength="0 r"``) and tendon damping; that damping also acts on a slack cable, which is
why the actuator form (damping only through the clamped tension) is the default.

Actuation follows SUPERball v1: two opposite closed faces are all-passive; the other six closed
faces form the *belt*, and the 12 cables between belt faces and the open faces of the belt are
actuated (each belt face has 2 actuated cables and 1 passive). ``all_actuated=True`` actuates all
24 cables (SUPERball v2).

Contacts (rod-ground, rod-rod) use ``contact_solref`` / ``contact_solimp`` on the rod and floor
geoms, much stiffer than MuJoCo's default (penetration about 2 mm while rolling instead of
1 cm). The cables attach on the rod axis, so nothing but friction acts on a rod's spin about its
own axis; six bias-only actuators after the cable actuators (``spin0``-``spin5``, gear on the
free joint's body-z rotation) damp that spin, and nothing else, with ``spin_damping``.
"""

from __future__ import annotations

import os
from functools import cached_property

import mujoco
import numpy as np

from gpslab.envs.superball.params import SuperballParams
from gpslab.envs.superball.rotations import (
    _quat_from_matrix,
    _quat_mul,
    _rotation_between,
    _yaw_qpos,
    quat_to_zaxis,
)
from gpslab.envs.superball.terrain import Ground, height
from gpslab.envs.superball.topology import Topology, ideal_nodes

# SuperballParams, Topology and ideal_nodes live in params.py / topology.py; they are re-exported
# here, where they were first
__all__ = ["MAGNETIC_FIELD", "SuperballParams", "Topology", "SuperballModel", "ideal_nodes"]

_REST_CACHE: dict[SuperballParams, tuple[np.ndarray, np.ndarray]] = {}


# world magnetic field (T): 50 uT, inclination 60 deg (dipping below the horizon), north = +x
MAGNETIC_FIELD = 50e-6 * np.array([np.cos(np.pi / 3), 0.0, -np.sin(np.pi / 3)])

_AXIS_QUAT = {  # body frame z -> rod direction (world axis k)
    0: np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]),
    1: np.array([np.cos(np.pi / 4), -np.sin(np.pi / 4), 0.0, 0.0]),
    2: np.array([1.0, 0.0, 0.0, 0.0]),
}


class SuperballModel:
    """The SUPERball MuJoCo model: spec, compiled ``MjModel``, topology and index maps.

    Parameters
    ----------
    params : SuperballParams, optional
    ground : Ground or mapping of its fields, optional (keyword)
        The terrain (:mod:`~gpslab.envs.superball.terrain`); ``None`` or a flat ground keeps the
        plane ``floor`` at z = 0, anything else makes ``floor`` a height field following
        :func:`~gpslab.envs.superball.terrain.height` (its flat start disc at z = 0).

    Attributes
    ----------
    params, ground, topology, nodes (12, 3) ideal node positions (m, centred at the origin)
    spec : mujoco.MjSpec, model : mujoco.MjModel
    cable_actuated : (24,) bool, which cables are motor-driven in this model
    active_cables : (m,) cable indices of the actuated cables, in actuator order 0..m-1
    cable_actuator : (24,) actuator id of each cable (``passive_cable="actuator"``) or -1
    spin_actuator : (6,) actuator ids of the rods' spin dampers (empty if ``spin_damping=0``)
    cable_tendon : (24,) tendon id of each cable
    nominal_rest : (24,) m, nominal rest lengths of all cables
    """

    def __init__(self, params: SuperballParams | None = None, *, ground=None):
        self.params = SuperballParams() if params is None else params
        self.ground = Ground.from_value(ground)
        p = self.params
        self.nodes = ideal_nodes(p.rod_length, p.spacing)
        self.topology = Topology.build(self.nodes)
        self.cable_actuated = (np.ones(24, dtype=bool) if p.all_actuated
                               else self.topology.actuated.copy())
        self.active_cables = np.flatnonzero(self.cable_actuated)
        self.nominal_rest = np.where(self.cable_actuated, p.active_rest_length,
                                     p.passive_rest_length)
        self.spec = self._build_spec()
        self.model = self.spec.compile()
        m = self.model
        self.cable_tendon = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"cable{k}") for k in range(24)])
        self.cable_actuator = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"cable{k}") for k in range(24)])
        if not np.array_equal(self.cable_actuator[self.active_cables],
                              np.arange(len(self.active_cables))):
            raise RuntimeError("actuated cables must be actuators 0..m-1")
        self.end_site = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"end{n}") for n in range(12)])
        self.rod_body = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"rod{i}") for i in range(6)])
        self.rod_geom = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"rod{i}") for i in range(6)])
        self.spin_actuator = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"spin{i}") for i in range(6)]
            if p.spin_damping > 0 else [], dtype=int)

    # -- sizes ---------------------------------------------------------------------------------
    @property
    def n_active(self) -> int:
        """Number of actuated cables m (12 for v1, 24 for v2)."""
        return int(self.cable_actuated.sum())

    @property
    def total_mass(self) -> float:
        """kg, sum of body masses."""
        return float(self.model.body_mass.sum())

    # -- building ------------------------------------------------------------------------------
    def _build_spec(self) -> mujoco.MjSpec:
        p = self.params
        topo = self.topology
        spec = mujoco.MjSpec()
        spec.modelname = "superball"
        spec.compiler.degree = False
        opt = spec.option
        opt.timestep = p.timestep
        opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
        opt.iterations = 50
        # the Earth's field (T) the rod magnetometers read: 50 uT, 60 deg inclination, magnetic
        # north along world +x (it acts on nothing: only the magnetometer sensors read it)
        opt.magnetic = MAGNETIC_FIELD.tolist()
        opt.ls_iterations = 20
        spec.visual.global_.offwidth = 1280
        spec.visual.global_.offheight = 960
        spec.visual.quality.shadowsize = 1024  # software EGL renders 4096 shadows slowly
        spec.stat.extent = 2.0
        spec.stat.center = [0.0, 0.0, 0.8]

        # physics parameters live in these named default classes
        main = spec.add_default("superball", spec.default)
        rod = spec.add_default("rod", main)
        rod.geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        rod.geom.size = [p.rod_radius, p.rod_length / 2 - p.rod_radius, 0.0]
        rod.geom.mass = p.rod_mass
        rod.geom.friction = [p.friction, 0.005, 0.0001]
        rod.geom.condim = 3
        rod.geom.solref = list(p.contact_solref)
        rod.geom.solimp = list(p.contact_solimp)
        rod.geom.contype = 1
        rod.geom.conaffinity = 1 if p.rod_collisions else 0  # the floor collides either way
        rod.geom.rgba = [0.82, 0.62, 0.25, 1.0]
        endcap = spec.add_default("endcap", main)
        endcap.site.size = [1.3 * p.rod_radius, 0, 0]
        endcap.site.rgba = [0.15, 0.15, 0.15, 1.0]
        imu = spec.add_default("imu", main)
        imu.site.size = [0.01, 0, 0]
        imu.site.rgba = [0.1, 0.7, 0.1, 0.0]
        cable = spec.add_default("cable", main)
        cable.tendon.width = 0.006
        act_cls = spec.add_default("active", cable)
        act_cls.tendon.rgba = [0.85, 0.1, 0.1, 1.0]
        ac = act_cls.actuator
        ac.trntype = mujoco.mjtTrn.mjTRN_TENDON
        ac.dyntype = mujoco.mjtDyn.mjDYN_INTEGRATOR
        ac.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        ac.gainprm[0] = p.active_stiffness
        ac.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        ac.biasprm[:3] = [0.0, -p.active_stiffness, -p.cable_damping]
        ac.ctrllimited = 1
        ac.ctrlrange = [-p.motor_speed, p.motor_speed]
        ac.actlimited = 1
        ac.actrange = list(p.rest_length_range)
        ac.forcelimited = 1
        ac.forcerange = [-p.max_tension, 0.0]
        pas_cls = spec.add_default("passive", cable)
        pas_cls.tendon.rgba = [0.3, 0.3, 0.75, 1.0]
        pa = pas_cls.actuator
        pa.trntype = mujoco.mjtTrn.mjTRN_TENDON
        pa.dyntype = mujoco.mjtDyn.mjDYN_NONE
        pa.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        pa.gainprm[0] = 0.0
        pa.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        pa.biasprm[:3] = [p.passive_stiffness * p.passive_rest_length, -p.passive_stiffness,
                          -p.cable_damping]
        pa.ctrllimited = 0
        pa.forcelimited = 1
        pa.forcerange = [-p.max_tension, 0.0]
        if p.passive_cable == "tendon":
            pas_cls.tendon.stiffness = [p.passive_stiffness, 0.0, 0.0]
            pas_cls.tendon.damping = [p.cable_damping, 0.0, 0.0]
            pas_cls.tendon.springlength = [0.0, p.passive_rest_length]

        # spin damper: a bias-only actuator on the free joint whose 6-d gear picks the body-z
        # (rod axis) angular velocity, so its force is -spin_damping * spin and it acts on
        # nothing else (pure MJCF: mujoco.rollout needs no callback)
        spin = spec.add_default("spin", main)
        sa = spin.actuator
        sa.trntype = mujoco.mjtTrn.mjTRN_JOINT
        sa.gear = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
        sa.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        sa.gainprm[0] = 0.0
        sa.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        sa.biasprm[:3] = [0.0, 0.0, -p.spin_damping]
        sa.ctrllimited = 0  # gain 0: its control does nothing

        # assets and scene
        spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=512, height=512,
                         rgb1=[0.22, 0.27, 0.32], rgb2=[0.3, 0.35, 0.4])
        mat = spec.add_material(name="grid", texrepeat=[1, 1], texuniform=True)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
        spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=256, height=256,
                         rgb1=[0.55, 0.7, 0.85], rgb2=[0.1, 0.15, 0.2])
        wb = spec.worldbody
        floor = wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                            material="grid", friction=[p.friction, 0.005, 0.0001], condim=3,
                            contype=1, conaffinity=1, solref=list(p.contact_solref),
                            solimp=list(p.contact_solimp))
        if not self.ground.flat:
            self._make_hfield(spec, floor)
        wb.add_light(name="sun", pos=[0, 0, 6], dir=[0, 0, -1],
                     type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                     castshadow=True)
        wb.add_camera(name="track", mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
                      pos=[0.0, -5.0, 2.6], xyaxes=[1, 0, 0, 0, 0.45, 0.89])

        # rods: body origin at the rod centre, body z along the rod (node 2i at -L/2)
        lift = p.rod_length / 2 + p.rod_radius + 0.05
        for i in range(6):
            k = i // 2
            a, b = self.nodes[2 * i], self.nodes[2 * i + 1]
            body = wb.add_body(name=f"rod{i}", pos=(0.5 * (a + b) + [0, 0, lift]).tolist(),
                               quat=_AXIS_QUAT[k].tolist())
            body.add_freejoint(name=f"rod{i}")
            body.add_geom(default=rod, name=f"rod{i}")
            body.add_site(default=endcap, name=f"end{2 * i}", pos=[0, 0, -p.rod_length / 2])
            body.add_site(default=endcap, name=f"end{2 * i + 1}", pos=[0, 0, p.rod_length / 2])
            if p.imu:
                body.add_site(default=imu, name=f"imu{i}")

        # cables: actuated ones first so their actuators are 0..m-1
        order = list(self.active_cables) + [k for k in range(24) if not self.cable_actuated[k]]
        for k in range(24):
            n0, n1 = topo.cables[k]
            t = spec.add_tendon(default=act_cls if self.cable_actuated[k] else pas_cls,
                                name=f"cable{k}")
            t.wrap_site(f"end{n0}")
            t.wrap_site(f"end{n1}")
        for k in order:
            if self.cable_actuated[k]:
                spec.add_actuator(default=act_cls, name=f"cable{k}", target=f"cable{k}")
            elif p.passive_cable == "actuator":
                spec.add_actuator(default=pas_cls, name=f"cable{k}", target=f"cable{k}")
        if p.spin_damping > 0:  # after the cables: torque -c w_z about the rod axis, nothing else
            for i in range(6):
                spec.add_actuator(default=spin, name=f"spin{i}", target=f"rod{i}")

        # sensors (motor positions are the actuator activations, data.act: no sensor reads them)
        for n in range(12):
            spec.add_sensor(name=f"end{n}_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"end{n}")
        for n in range(12):
            spec.add_sensor(name=f"end{n}_vel", type=mujoco.mjtSensor.mjSENS_FRAMELINVEL,
                            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"end{n}")
        if p.imu:
            for i in range(6):
                spec.add_sensor(name=f"imu{i}_acc", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                                objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"imu{i}")
            for i in range(6):  # after every accelerometer: "imu" stays the 18 accelerations
                spec.add_sensor(name=f"imu{i}_gyro", type=mujoco.mjtSensor.mjSENS_GYRO,
                                objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"imu{i}")
            for i in range(6):
                spec.add_sensor(name=f"imu{i}_mag", type=mujoco.mjtSensor.mjSENS_MAGNETOMETER,
                                objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"imu{i}")
        for k in range(24):
            spec.add_sensor(name=f"cable{k}_length", type=mujoco.mjtSensor.mjSENS_TENDONPOS,
                            objtype=mujoco.mjtObj.mjOBJ_TENDON, objname=f"cable{k}")
        for k in range(24):
            if self.cable_actuated[k] or p.passive_cable == "actuator":
                spec.add_sensor(name=f"cable{k}_force", type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
                                objtype=mujoco.mjtObj.mjOBJ_ACTUATOR, objname=f"cable{k}")
        return spec

    def _make_hfield(self, spec: mujoco.MjSpec, floor) -> None:
        """Turn the ``floor`` geom into a height field sampling :func:`height` on the ground's
        grid (same contact and visual properties as the plane).

        MuJoCo's elevation is ``pos_z + data * size[2]`` with ``data`` normalised to [0, 1], so
        the geom sits at the lowest height and ``size[2]`` is the height range: world heights
        equal :func:`height` at the samples (the flat start disc at z = 0), with MuJoCo's
        triangles between them. ``size[3]`` is the solid base below the lowest point.
        """
        g = self.ground
        x, y = g.grid()
        X, Y = np.meshgrid(x, y)  # row r = y[r] (rows along y, first row at -size), col = x
        z = height(g, np.stack([X, Y], axis=-1))
        lo, span = float(z.min()), float(z.max() - z.min())
        spec.add_hfield(name="ground", size=[g.size, g.size, span, 0.5], nrow=z.shape[0],
                        ncol=z.shape[1], userdata=((z - lo) / span).ravel().tolist())
        floor.type = mujoco.mjtGeom.mjGEOM_HFIELD
        floor.hfieldname = "ground"
        floor.pos = [0.0, 0.0, lo]

    # -- sensor layout -------------------------------------------------------------------------
    @cached_property
    def sensor_slices(self) -> dict[str, slice]:
        """Slices of ``data.sensordata`` by group: end_pos (36), end_vel (36), imu (18: the
        accelerometers, if any), gyro (18) and magnetometer (18) of the same IMU sites (rod
        frame), cable_length (24), actuator_force (one per cable actuator)."""
        m = self.model
        groups: dict[str, list[int]] = {}
        for s in range(m.nsensor):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, s)
            key = ("end_pos" if name.endswith("_pos") else "end_vel" if name.endswith("_vel")
                   else "imu" if name.endswith("_acc") else "gyro" if name.endswith("_gyro")
                   else "magnetometer" if name.endswith("_mag") else "cable_length"
                   if name.endswith("_length") else "actuator_force")
            adr, dim = int(m.sensor_adr[s]), int(m.sensor_dim[s])
            groups.setdefault(key, []).extend(range(adr, adr + dim))
        return {k: slice(v[0], v[-1] + 1) for k, v in groups.items()}

    # -- cable tensions ------------------------------------------------------------------------
    def cable_tensions(self, data: mujoco.MjData) -> np.ndarray:
        """Tension of every cable, (24,) in N (>= 0 pulls), from the current ``data``.

        The actuator force (and, for ``passive_cable="tendon"``, the tendon's spring and damping
        force) along the cable, sign flipped so that pulling is positive.
        """
        m = self.model
        out = np.zeros(24)
        has = self.cable_actuator >= 0
        out[has] = -data.actuator_force[self.cable_actuator[has]]
        if self.params.passive_cable == "tendon":
            tid = self.cable_tendon[~has]
            length, vel = data.ten_length[tid], data.ten_velocity[tid]
            lo = m.tendon_lengthspring[tid, 1]
            out[~has] = (m.tendon_stiffness[tid] * np.maximum(length - lo, 0.0)
                         + m.tendon_damping[tid] * vel)
        return out

    # -- resting poses -------------------------------------------------------------------------
    def ideal_qpos_on_face(self, face: int) -> np.ndarray:
        """``qpos`` (42,) of the ideal geometry resting on closed face ``face`` (0-7), the face's
        nodes a hair above the floor."""
        P = self.nodes
        c = P[self.topology.triangles[face]].mean(axis=0)
        R = _rotation_between(c / np.linalg.norm(c), np.array([0.0, 0.0, -1.0]))
        Q = P @ R.T
        Q[:, 2] -= Q[:, 2].min() - self.params.rod_radius - 0.002
        qpos = np.zeros(42)
        qR = _quat_from_matrix(R)
        for i in range(6):
            qpos[7 * i:7 * i + 3] = 0.5 * (Q[2 * i] + Q[2 * i + 1])
            qpos[7 * i + 3:7 * i + 7] = _quat_mul(qR, _AXIS_QUAT[i // 2])
        return qpos

    def node_positions(self, qpos: np.ndarray) -> np.ndarray:
        """Node positions (..., 12, 3) in m from ``qpos`` (..., 42)."""
        q = np.asarray(qpos, dtype=float).reshape(qpos.shape[:-1] + (6, 7))
        c = q[..., :3]
        z = quat_to_zaxis(q[..., 3:])
        half = 0.5 * self.params.rod_length
        return np.stack([c - half * z, c + half * z], axis=-2).reshape(
            qpos.shape[:-1] + (12, 3))

    def rolling_direction(self, qpos: np.ndarray, face: int) -> np.ndarray:
        """Unit horizontal direction (2,) the belt gait rolls in from closed face ``face``.

        For a belt face: perpendicular to the horizontal projection of the belt axis (rolling
        along the belt is rolling about it), on the side of the next belt face (the next closed
        face of :attr:`Topology.belt_cycle`). A passive face is off the belt (the belt axis is
        vertical there): the direction of its first corner from its centroid, a fixed choice.
        """
        topo = self.topology
        P = self.node_positions(qpos)
        if face in topo.passive_faces:  # belt axis is vertical here: pick a face corner
            tri = P[topo.triangles[face]]
            d = (tri[0] - tri.mean(0))[:2]
        else:
            cyc = list(topo.belt_cycle)
            i = cyc.index(face)
            nxt = cyc[(i + 2) % 12]
            step = (P[topo.triangles[nxt]].mean(0) - P[topo.triangles[face]].mean(0))[:2]
            ax = (P[topo.triangles[topo.passive_faces[0]]].mean(0)
                  - P[topo.triangles[topo.passive_faces[1]]].mean(0))
            d = np.array([ax[1], -ax[0]])  # rolling about the belt axis: perpendicular to it
            d *= np.sign(d @ step)
        return d / np.linalg.norm(d)

    def rest_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Resting poses on the 8 closed faces: ``qpos`` (8, 42), ``act`` (8, na).

        Found once per parameter set (cached for the process; always on the flat plane, also
        for a model with a rough :attr:`ground`, whose start disc is flat) by letting the ideal
        geometry, placed on each face with nominal rest lengths, settle under pretension and
        gravity (5 s with extra velocity damping on every rod, which speeds settling without changing
        the equilibrium; the pose is returned at rest, velocities zero). Each pose is turned
        about the vertical so that its rolling direction (:meth:`rolling_direction`) is +x, and
        its centroid is at x = y = 0.
        """
        key = self.params
        if not self.ground.flat:  # settled on flat ground: the terrain's start disc is flat
            return SuperballModel(self.params).rest_poses()
        if key in _REST_CACHE:
            q, a = _REST_CACHE[key]
            return q.copy(), a.copy()
        m = self.spec.compile()
        m.dof_damping[:] = 20.0
        d = mujoco.MjData(m)
        qs, acts = np.zeros((8, m.nq)), np.zeros((8, m.na))
        for f in range(8):
            mujoco.mj_resetData(m, d)
            d.qpos[:] = self.ideal_qpos_on_face(f)
            d.act[:] = self.nominal_rest[self.active_cables]
            mujoco.mj_step(m, d, int(round(5.0 / m.opt.timestep)))
            q = d.qpos.copy()
            u = self.rolling_direction(q, f)
            qs[f] = _yaw_qpos(q, -np.arctan2(u[1], u[0]))
            acts[f] = d.act
        _REST_CACHE[key] = (qs, acts)
        return qs.copy(), acts.copy()

    # -- export --------------------------------------------------------------------------------
    def to_xml(self, keyframes: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> str:
        """The model as an MJCF string; ``keyframes`` maps names to (qpos (nq,), act (na,))."""
        spec = self.spec.copy() if keyframes else self.spec
        for name, (qpos, act) in (keyframes or {}).items():
            spec.add_key(name=name, qpos=np.asarray(qpos, float).tolist(),
                         act=np.asarray(act, float).tolist())
        if keyframes:
            spec.compile()
        return spec.to_xml()

    def export_xml(self, path: str | os.PathLike, keyframes=None) -> str:
        """Write the MJCF to ``path``: a ``.xml`` file, or a directory (created if needed) to
        hold ``superball.xml``.

        Returns the file path written. The file loads in plain ``mujoco.MjModel.from_xml_path``
        and in ``python -m mujoco.viewer --mjcf=PATH``.
        """
        path = os.fspath(path)
        if not path.lower().endswith(".xml"):
            path = os.path.join(path, "superball.xml")
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w") as fh:
            fh.write(self.to_xml(keyframes))
        return path
