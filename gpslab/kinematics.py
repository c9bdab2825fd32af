"""Batched forward kinematics of a MuJoCo model in numpy: :class:`Kinematics`.

``Kinematics(model).forward(qpos)`` reproduces MuJoCo's ``mj_kinematics`` (body positions
``xpos`` and orientations ``xmat``) for a batch of configurations at once, looping over the
bodies only (each step vectorised over the batch): a cost evaluated on thousands of planner
samples needs no Python call per state. Point Jacobians and body velocities follow MuJoCo's dof
convention, so ``J @ qvel`` is the velocity MuJoCo reports.

The same recursion as MuJoCo, body by body in tree order (parents first): a body's frame is
its parent's frame times its fixed offset (``body_pos``, ``body_quat``), then each of its joints
in order: a slide translates along its axis by ``qpos - qpos0``, a hinge rotates about its axis
through its anchor (``jnt_pos``) by ``qpos - qpos0``, a ball rotates by its (normalised)
quaternion about its anchor; a free joint sets the frame to its (normalised) qpos directly, in
world coordinates. Quaternions are normalised once per body, as MuJoCo does. Mocap bodies sit at
their model pose (``body_pos``, ``body_quat``: where ``mj_resetData`` puts them); a simulation that
moves them is not followed.

Speed: inside, every quantity is stored with the batch last (a quaternion is 4 rows of B
numbers), so each operation runs over long contiguous rows; products with the model's constants
(offsets, axes, anchors, body quaternions) skip their zero entries, which most real models are
full of. :class:`Frames` holds that layout and shows it batch-first; the methods named
``*_rows`` take and return the batch-last layout (the boundary a cost uses to share one
kinematics pass between terms). Units: metres, radians, seconds; world frame unless said
otherwise. Shapes: B points, ``qpos`` (B, nq), ``qvel`` (B, nv).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

__all__ = ["Frames", "Kinematics"]

_FREE, _BALL = mujoco.mjtJoint.mjJNT_FREE.value, mujoco.mjtJoint.mjJNT_BALL.value
_SLIDE, _HINGE = mujoco.mjtJoint.mjJNT_SLIDE.value, mujoco.mjtJoint.mjJNT_HINGE.value
_MINVAL = 1e-15  # MuJoCo's mjMINVAL: a quaternion shorter than this becomes the identity


# -- quaternion algebra on rows (component first, batch last) ---------------------------------------
def _quat_mul(a, b) -> np.ndarray:
    """Hamilton product a * b of quaternions (4, ...) (w, x, y, z) (``mju_mulQuat``)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def _quat_to_mat(q) -> np.ndarray:
    """Rotation matrices, rows flattened (9, ...), of unit quaternions (4, ...), term by term as
    ``mju_quat2Mat`` forms them."""
    w, x, y, z = q
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    wx, wy, wz, xy, xz, yz = w * x, w * y, w * z, x * y, x * z, y * z
    return np.stack([ww + xx - yy - zz, 2 * (xy - wz), 2 * (xz + wy),
                     2 * (xy + wz), ww - xx + yy - zz, 2 * (yz - wx),
                     2 * (xz - wy), 2 * (yz + wx), ww - xx - yy + zz])


def _normalize_quat(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (4, B); a (near) zero one becomes the identity (``mju_normalize4``)."""
    norm = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    small = norm < _MINVAL
    out = q / np.where(small, 1.0, norm)
    if small.any():
        out[:, small] = np.array([1.0, 0.0, 0.0, 0.0])[:, None]
    return out


def _cross(a, b) -> np.ndarray:
    """Cross products of 3-vectors stored as rows (3, ...), broadcast."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class _Const:
    """A constant matrix M (r, c) applied to rows X (c, B) as ``M @ X``, one row at a time, with
    its zero entries skipped and its +-1 entries not multiplied (a model's axes, offsets and
    quaternions are mostly zeros and ones; a dense product would spend most of its time there)."""

    def __init__(self, M: np.ndarray):
        self.rows = [[(j, float(c)) for j, c in enumerate(row) if c != 0.0] for row in np.atleast_2d(M)]

    def __call__(self, X) -> np.ndarray:
        out = np.zeros((len(self.rows), X.shape[-1]))
        for i, row in enumerate(self.rows):
            for j, c in row:
                if c == 1.0:
                    out[i] += X[j]
                elif c == -1.0:
                    out[i] -= X[j]
                else:
                    out[i] += c * X[j]
        return out


def _rotation(v: np.ndarray) -> _Const:
    """R v for a constant vector v (3,), as a linear map of R's flattened rows (9, B)."""
    M = np.zeros((3, 9))
    for i in range(3):
        M[i, 3 * i:3 * i + 3] = v
    return _Const(M)


def _right_product(b: np.ndarray) -> _Const:
    """q * b for a constant quaternion b (4,), as a linear map of q (4, B)."""
    return _Const(np.stack([_quat_mul(e, b) for e in np.eye(4)], axis=1))


class Frames:
    """The kinematic state of B configurations, as ``mj_kinematics`` leaves it in ``mjData``.

    Batch-first views: xpos (B, nbody, 3) body frame origins; xmat (B, nbody, 3, 3) body
    orientations (columns: the body's axes in world coordinates); xquat (B, nbody, 4) the same as
    unit quaternions (w, x, y, z); xanchor (B, njnt, 3) joint anchors and xaxis (B, njnt, 3)
    joint axes, world frame. Stored batch last: ``pos`` (nbody, 3, B), ``mat`` (nbody, 9, B, rows
    flattened), ``quat`` (nbody, 4, B), ``anchor`` and ``axis`` (njnt, 3, B).
    """

    __slots__ = ("pos", "mat", "quat", "anchor", "axis")

    def __init__(self, pos, mat, quat, anchor, axis):
        self.pos, self.mat, self.quat, self.anchor, self.axis = pos, mat, quat, anchor, axis

    xpos = property(lambda self: self.pos.transpose(2, 0, 1))
    xmat = property(lambda self: self.mat.reshape(self.mat.shape[0], 3, 3, -1).transpose(3, 0, 1, 2))
    xquat = property(lambda self: self.quat.transpose(2, 0, 1))
    xanchor = property(lambda self: self.anchor.transpose(2, 0, 1))
    xaxis = property(lambda self: self.axis.transpose(2, 0, 1))


class _Chain(NamedTuple):
    """The joints that move one body (its own and its ancestors'), grouped by type."""

    hinge: np.ndarray   # joint ids
    slide: np.ndarray
    ball: np.ndarray
    free: np.ndarray
    joints: np.ndarray  # all of them, ids in tree order


class Kinematics:
    """Batched forward kinematics, point Jacobians and velocities of a MuJoCo model (see the
    module docstring).

    Parameters
    ----------
    model : mujoco.MjModel
        Read once, at construction (the tree, offsets, joint axes and anchors, qpos0, sites);
        later edits of the model are not seen.

    Attributes
    ----------
    nq, nv, nbody, njnt, nsite : int
        The model's sizes.
    """

    def __init__(self, model: mujoco.MjModel):
        if not isinstance(model, mujoco.MjModel):
            raise TypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        m = model
        self.nq, self.nv, self.nbody = int(m.nq), int(m.nv), int(m.nbody)
        self.njnt, self.nsite = int(m.njnt), int(m.nsite)
        self._parent = np.array(m.body_parentid, dtype=int)
        self._body_ipos = np.array(m.body_ipos, dtype=float)
        self._jntadr = np.array(m.body_jntadr, dtype=int)
        self._jntnum = np.array(m.body_jntnum, dtype=int)
        self._jtype = np.array(m.jnt_type, dtype=int)
        self._jaxis = np.array(m.jnt_axis, dtype=float)
        self._jpos = np.array(m.jnt_pos, dtype=float)
        self._jbody = np.array(m.jnt_bodyid, dtype=int)
        self.jnt_qposadr = np.array(m.jnt_qposadr, dtype=int)
        self.jnt_dofadr = np.array(m.jnt_dofadr, dtype=int)
        self._qpos0 = np.array(m.qpos0, dtype=float)
        self._site_body = np.array(m.site_bodyid, dtype=int)
        self._site_pos = np.array(m.site_pos, dtype=float)
        self._chains = [self._chain(b) for b in range(self.nbody)]
        # the recursion's constant factors: a body's offset from its parent, each joint's axis,
        # anchor and axis quaternion (0, axis), applied without a dense product
        self._body_R = [_rotation(v) for v in m.body_pos]
        self._body_Q = [_right_product(np.asarray(qb, dtype=float)) for qb in m.body_quat]
        self._body_identity = [bool(np.array_equal(qb, [1, 0, 0, 0])) for qb in m.body_quat]
        self._jnt_R = [(_rotation(a), _rotation(p)) for a, p in zip(self._jaxis, self._jpos)]
        self._jnt_Q = [_right_product(np.concatenate([[0.0], a])) for a in self._jaxis]
        self._site_R = [_rotation(v) for v in self._site_pos]
        self._ipos_R = [_rotation(v) for v in self._body_ipos]

    def _chain(self, body: int) -> _Chain:
        ids: list[int] = []
        b = body
        while b > 0:
            ids[:0] = range(self._jntadr[b], self._jntadr[b] + self._jntnum[b])
            b = self._parent[b]
        ids_arr = np.array(ids, dtype=int)
        types = self._jtype[ids_arr] if ids else np.zeros(0, dtype=int)
        return _Chain(*(ids_arr[types == t] for t in (_HINGE, _SLIDE, _BALL, _FREE)), ids_arr)

    def chain_joints(self, body_id: int) -> np.ndarray:
        """Ids of the joints that move body ``body_id`` (its own and its ancestors'), in tree
        order: the joints whose dofs can have nonzero Jacobian columns for a point on it."""
        return self._chains[self._check_body(body_id)].joints

    # -- checks -------------------------------------------------------------------------------
    def _qpos(self, qpos) -> np.ndarray:
        q = np.asarray(qpos, dtype=float)
        if q.ndim != 2 or q.shape[1] != self.nq:
            raise ValueError(f"qpos must have shape (B, {self.nq}), got {q.shape}")
        return q

    def _check_body(self, body_id) -> int:
        if not isinstance(body_id, (int, np.integer)) or not 0 <= body_id < self.nbody:
            raise ValueError(f"body_id must be an integer in [0, {self.nbody}), got {body_id!r}")
        return int(body_id)

    def _check_site(self, site_id) -> int:
        if not isinstance(site_id, (int, np.integer)) or not 0 <= site_id < self.nsite:
            raise ValueError(f"site_id must be an integer in [0, {self.nsite}), got {site_id!r}")
        return int(site_id)

    # -- forward kinematics -------------------------------------------------------------------
    def frames(self, qpos) -> Frames:
        """The full kinematic state (:class:`Frames`) of configurations qpos (B, nq)."""
        q = np.ascontiguousarray(self._qpos(qpos).T)  # (nq, B): one row per coordinate
        B = q.shape[1]
        pos, quat = [np.zeros((3, B))], [np.zeros((4, B))]
        quat[0][0] = 1.0
        mat = [np.eye(3).reshape(9, 1).repeat(B, axis=1)]
        anchor, axis = np.zeros((self.njnt, 3, B)), np.zeros((self.njnt, 3, B))
        for i in range(1, self.nbody):
            j0, nj = self._jntadr[i], self._jntnum[i]
            if nj == 1 and self._jtype[j0] == _FREE:  # world coordinates, whatever the parent
                a = self.jnt_qposadr[j0]
                p, qt = q[a:a + 3].copy(), _normalize_quat(q[a + 3:a + 7])
                anchor[j0], axis[j0] = p, self._jaxis[j0][:, None]
                R = None
            else:
                pid = self._parent[i]
                p = self._body_R[i](mat[pid]) + pos[pid]
                if self._body_identity[i]:  # the parent's orientation: nothing to multiply
                    qt, R = quat[pid], mat[pid]
                else:
                    qt, R = self._body_Q[i](quat[pid]), None  # R: its matrix, once formed
                for j in range(j0, j0 + nj):
                    p, qt, R = self._apply_joint(j, q, p, qt, R, anchor, axis)
                qt = _normalize_quat(qt)
            pos.append(p)
            quat.append(qt)
            mat.append(_quat_to_mat(qt) if R is None else R)
        return Frames(np.stack(pos), np.stack(mat), np.stack(quat), anchor, axis)

    def _apply_joint(self, j, q, p, qt, R, anchor, axis):
        """One joint of a body's chain: the frame (p (3, B), qt (4, B), its matrix R or None
        when not yet formed) after it; records the joint's world axis and anchor (taken before
        its own motion, as MuJoCo does)."""
        if R is None:
            R = _quat_to_mat(qt)
        rot_axis, rot_pos = self._jnt_R[j]
        axis[j] = rot_axis(R)
        anchor[j] = rot_pos(R) + p
        a, t = self.jnt_qposadr[j], self._jtype[j]
        if t == _SLIDE:
            return p + axis[j] * (q[a] - self._qpos0[a]), qt, R
        if t == _HINGE:  # qt * (cos h, sin h axis), h = half the angle from qpos0
            half = 0.5 * (q[a] - self._qpos0[a])
            qt = np.cos(half) * qt + np.sin(half) * self._jnt_Q[j](qt)
        elif t == _BALL:
            qt = _quat_mul(qt, _normalize_quat(q[a:a + 4]))
        else:  # a free joint after other joints in one body: MuJoCo's compiler refuses it
            raise ValueError(f"joint {j}: a free joint must be its body's only joint")
        R = None
        if self._jpos[j].any():  # rotation about an off-origin anchor moves the origin
            R = _quat_to_mat(qt)
            p = anchor[j] - rot_pos(R)
        return p, qt, R

    def forward(self, qpos) -> tuple[np.ndarray, np.ndarray]:
        """Body positions xpos (B, nbody, 3) and orientations xmat (B, nbody, 3, 3) of
        configurations qpos (B, nq): MuJoCo's ``mj_kinematics``."""
        f = self.frames(qpos)
        return f.xpos, f.xmat

    # -- points, Jacobians and velocities, batch last -------------------------------------------
    def point_rows(self, frames: Frames, body_id: int, local=None) -> np.ndarray:
        """World positions (3, B) of the point at ``local`` (3,) in body ``body_id``'s frame
        (default its origin ``xpos``); ``"com"`` for its centre of mass ``xipos``."""
        b = self._check_body(body_id)
        if local is None:
            return frames.pos[b]
        rot = self._ipos_R[b] if isinstance(local, str) and local == "com" else \
            _rotation(np.asarray(local, dtype=float).reshape(3))
        return frames.pos[b] + rot(frames.mat[b])

    def site_rows(self, frames: Frames, site_id: int) -> np.ndarray:
        """World positions (3, B) of site ``site_id`` (MuJoCo's ``site_xpos``)."""
        s = self._check_site(site_id)
        b = self._site_body[s]
        return frames.pos[b] + self._site_R[s](frames.mat[b])

    def jacobian_rows(self, frames: Frames, body_id: int, point: np.ndarray) -> np.ndarray:
        """Translational Jacobian (3, nv, B) of world points ``point`` (3, B) fixed to body
        ``body_id``: d point / d qvel in MuJoCo's dof convention (``mj_jac``). A hinge dof
        contributes axis x (point - anchor), a slide its axis; a free joint's linear dofs are the
        world axes, and its and a ball's angular dofs the body's own axes (columns of its
        ``xmat``) about the joint's anchor."""
        c = self._chains[self._check_body(body_id)]
        J = np.zeros((3, self.nv, point.shape[-1]))
        if c.hinge.size:
            d = point[:, None, :] - frames.anchor[c.hinge].transpose(1, 0, 2)
            J[:, self.jnt_dofadr[c.hinge]] = _cross(frames.axis[c.hinge].transpose(1, 0, 2), d)
        if c.slide.size:
            J[:, self.jnt_dofadr[c.slide]] = frames.axis[c.slide].transpose(1, 0, 2)
        for j in c.free:
            for i in range(3):
                J[i, self.jnt_dofadr[j] + i] = 1.0
        for j in np.concatenate([c.ball, c.free]):
            dof = self.jnt_dofadr[j] + (3 if self._jtype[j] == _FREE else 0)
            R = frames.mat[self._jbody[j]].reshape(3, 3, -1)  # R[:, k]: the body's axis k
            d = point - frames.anchor[j]
            for k in range(3):
                J[:, dof + k] = _cross(R[:, k], d)
        return J

    def velocity_rows(self, frames: Frames, body_id: int, point: np.ndarray,
                      qvel: np.ndarray) -> np.ndarray:
        """World linear velocities (3, B), m/s, of points ``point`` (3, B) fixed to body
        ``body_id`` at joint velocities qvel (nv, B): J(q) qvel."""
        return (self.jacobian_rows(frames, body_id, point) * qvel[None]).sum(axis=1)

    # -- the same, batch first -----------------------------------------------------------------------
    def site_pos(self, qpos, site_ids) -> np.ndarray:
        """World positions (B, k, 3) of sites ``site_ids`` (k,) in configurations qpos (B, nq)
        (MuJoCo's ``site_xpos``)."""
        f = self.frames(qpos)
        ids = np.atleast_1d(np.asarray(site_ids, dtype=int))
        return np.stack([self.site_rows(f, s) for s in ids]).transpose(2, 0, 1)

    def site_jacobian(self, qpos, site_id: int) -> np.ndarray:
        """Translational Jacobian (B, 3, nv) of site ``site_id`` (``mj_jacSite``'s jacp)."""
        f = self.frames(qpos)
        body = int(self._site_body[self._check_site(site_id)])
        return self.jacobian_rows(f, body, self.site_rows(f, site_id)).transpose(2, 0, 1)

    def body_jacobian(self, qpos, body_id: int, *, com: bool = False) -> np.ndarray:
        """Translational Jacobian (B, 3, nv) of body ``body_id``'s frame origin (``mj_jacBody``),
        or of its centre of mass with ``com=True`` (``mj_jacBodyCom``)."""
        f = self.frames(qpos)
        point = self.point_rows(f, body_id, "com" if com else None)
        return self.jacobian_rows(f, body_id, point).transpose(2, 0, 1)

    def body_velocity(self, qpos, qvel, body_id: int, *, com: bool = False) -> np.ndarray:
        """World linear velocity (B, 3), m/s, of body ``body_id``'s frame origin ``xpos``
        (``mj_objectVelocity`` of ``mjOBJ_XBODY``, entries 3:6, world frame), or with
        ``com=True`` of its centre of mass ``xipos`` (``mjOBJ_BODY``: MuJoCo's "body" is its
        inertial frame), at qpos (B, nq) and qvel (B, nv)."""
        q = self._qpos(qpos)
        v = np.asarray(qvel, dtype=float)
        if v.shape != (q.shape[0], self.nv):
            raise ValueError(f"qvel must have shape ({q.shape[0]}, {self.nv}), got {v.shape}")
        f = self.frames(q)
        point = self.point_rows(f, body_id, "com" if com else None)
        return self.velocity_rows(f, body_id, point, np.ascontiguousarray(v.T)).T
