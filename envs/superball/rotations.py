"""Rotation helpers of the SUPERball (quaternions are MuJoCo's w, x, y, z).

Batched helpers for the state chart: the simulator state stores each rod's orientation as a
rotation vector ``r`` (axis * angle, rad, ``|r| <= pi``). MuJoCo perturbs a free joint's
orientation in the body frame, ``R(q) -> R(q) exp([w]x)``; the two are related by the right
Jacobian of SO(3): ``R(r + dr) = R(r) exp([J_r(r) dr]x)`` to first order.

Single-pose helpers (the private ``_quat_*``, ``_rotation_between``, ``_yaw_qpos`` at the end)
place the model on a face and turn resting poses about the vertical.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["quat_to_rotvec", "rotvec_to_quat", "quat_to_zaxis", "right_jacobian",
           "wrap_rotvec_near", "unit_heading", "heading_frame"]

_SMALL = 1e-8


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) -> rotation vectors (..., 3) with angle in [0, pi]."""
    q = np.asarray(q, dtype=float)
    w = q[..., :1]
    v = q[..., 1:]
    aw = np.abs(w)  # q and -q are the same rotation: use w >= 0
    n = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    big = n > _SMALL
    # theta / n, with its limit 2 / w (1 - n^2 / (3 w^2)) for tiny n
    factor = np.where(big, 2.0 * np.arctan2(n, aw) / np.where(big, n, 1.0),
                      (2.0 - 2.0 * n * n / (3.0 * aw * aw + _SMALL)) / np.maximum(aw, _SMALL))
    return np.where(w < 0, -factor, factor) * v


def rotvec_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) -> unit quaternions (..., 4), w first."""
    r = np.asarray(r, dtype=float)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    half_sinc = 0.5 * np.sinc(theta / (2.0 * np.pi))  # sin(theta/2) / theta
    return np.concatenate([np.cos(0.5 * theta), half_sinc * r], axis=-1)


def quat_to_zaxis(q: np.ndarray) -> np.ndarray:
    """World direction of the body z axis, (..., 3), from quaternions (..., 4)."""
    w, x, y, z = (q[..., i] for i in range(4))
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def _skew(r: np.ndarray) -> np.ndarray:
    K = np.zeros(r.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -r[..., 2], r[..., 1]
    K[..., 1, 0], K[..., 1, 2] = r[..., 2], -r[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -r[..., 1], r[..., 0]
    return K


def right_jacobian(r: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3) at rotation vectors (..., 3): (..., 3, 3)."""
    r = np.asarray(r, dtype=float)
    th = np.linalg.norm(r, axis=-1)[..., None, None]
    K = _skew(r)
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    b = np.where(small, 1.0 / 6.0 - th**2 / 120.0, (ths - np.sin(ths)) / ths**3)
    return np.eye(3) - a * K + b * (K @ K)


def wrap_rotvec_near(r1: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """The representative of rotation ``r1`` (..., 3) nearest ``r0`` (same rotation, angle
    shifted by a multiple of 2 pi about the same axis), so ``r1 - r0`` is a small difference."""
    r1 = np.asarray(r1, dtype=float)
    r0 = np.asarray(r0, dtype=float)
    th = np.linalg.norm(r1, axis=-1, keepdims=True)
    axis = np.where(th > _SMALL, r1 / np.where(th > _SMALL, th, 1.0), 0.0)
    best = r1
    best_d = np.linalg.norm(r1 - r0, axis=-1, keepdims=True)
    for k in (-1.0, 1.0):
        cand = r1 + 2.0 * np.pi * k * axis
        dk = np.linalg.norm(cand - r0, axis=-1, keepdims=True)
        better = dk < best_d
        best = np.where(better, cand, best)
        best_d = np.where(better, dk, best_d)
    return best


# -- small quaternion helpers (w, x, y, z) --------------------------------------------------------
def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


def _rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotation matrix taking unit vector u to unit vector v (shortest arc)."""
    q = _shortest_arc(u, v)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


def _shortest_arc(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    c = float(np.dot(u, v))
    if c < -1.0 + 1e-12:  # opposite: any perpendicular axis
        ax = np.cross(u, [1.0, 0.0, 0.0])
        if np.linalg.norm(ax) < 1e-6:
            ax = np.cross(u, [0.0, 1.0, 0.0])
        ax /= np.linalg.norm(ax)
        return np.array([0.0, *ax])
    q = np.array([1.0 + c, *np.cross(u, v)])
    return q / np.linalg.norm(q)


def _yaw_qpos(qpos: np.ndarray, angle: float) -> np.ndarray:
    """Turn a pose (42,) by ``angle`` rad about the vertical through its centroid, centroid
    moved to x = y = 0."""
    q = np.asarray(qpos, dtype=float).reshape(6, 7).copy()
    c, s = np.cos(angle), np.sin(angle)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    qz = np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])
    cen = q[:, :3].mean(axis=0)
    cen[2] = 0.0
    q[:, :3] = (q[:, :3] - cen) @ Rz.T
    for i in range(6):
        q[i, 3:] = _quat_mul(qz, q[i, 3:])
    return q.ravel()


def unit_heading(heading) -> np.ndarray:
    """A heading (an angle in rad from +x, or a non-zero (2,) direction) as a unit (2,) vector;
    ValueError naming the value otherwise."""
    try:
        h = np.asarray(heading, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"heading must be an angle (rad) or a non-zero (2,) vector, "
                         f"got {heading!r}") from None
    if h.ndim == 0:
        if not np.isfinite(h):
            raise ValueError(f"heading must be finite, got {heading!r}")
        h = np.array([np.cos(h), np.sin(h)])
    elif h.shape != (2,) or not np.all(np.isfinite(h)) or np.linalg.norm(h) < 1e-12:
        raise ValueError(f"heading must be an angle (rad) or a non-zero (2,) vector, "
                         f"got {heading!r}")
    return h / np.linalg.norm(h)


def heading_frame(heading: np.ndarray) -> np.ndarray:
    """World -> heading frame rotation (3, 3): x along the unit (2,) ``heading``, y to its left,
    z up."""
    return np.array([[heading[0], heading[1], 0.0],
                     [-heading[1], heading[0], 0.0],
                     [0.0, 0.0, 1.0]])
