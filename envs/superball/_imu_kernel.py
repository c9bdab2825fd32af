"""Compiled attitude-filter step of the rod IMUs: the fast path of
:meth:`gpslab.envs.superball.sensors.AttitudeFilter.update` (numba, ``@njit(cache=True)``),
tested equal to it (tests/test_superball_robot.py). The filter runs at the IMU rate, 25 times per
control period, where numpy's per-call overhead on (6, 3) arrays would cost more than the
physics."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["attitude_step"]


@njit(cache=True)
def attitude_step(R, bias, accel, gyro, mag, dt, gain, bias_gain, gate, g):  # pragma: no cover
    """In place: R (6, 3, 3) world-from-rod, bias (6, 3); readings (6, 3) in the rod frame."""
    for r in range(R.shape[0]):
        up = R[r, 2]
        north = R[r, 0]
        na = np.sqrt(accel[r, 0] ** 2 + accel[r, 1] ** 2 + accel[r, 2] ** 2)
        trust = 1.0 if abs(na - g) < gate * g else 0.0
        a = accel[r] / max(na, 1e-9)
        mu = mag[r, 0] * up[0] + mag[r, 1] * up[1] + mag[r, 2] * up[2]
        mh = mag[r] - mu * up
        mh = mh / max(np.sqrt(mh[0] ** 2 + mh[1] ** 2 + mh[2] ** 2), 1e-9)
        c = np.empty(3)
        c[0] = trust * (a[1] * up[2] - a[2] * up[1]) + (mh[1] * north[2] - mh[2] * north[1])
        c[1] = trust * (a[2] * up[0] - a[0] * up[2]) + (mh[2] * north[0] - mh[0] * north[2])
        c[2] = trust * (a[0] * up[1] - a[1] * up[0]) + (mh[0] * north[1] - mh[1] * north[0])
        w = np.empty(3)
        for i in range(3):
            bias[r, i] -= bias_gain * c[i] * dt
            w[i] = (gyro[r, i] - bias[r, i] + gain * c[i]) * dt
        th = np.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
        K = np.zeros((3, 3))
        K[0, 1], K[0, 2], K[1, 2] = -w[2], w[1], -w[0]
        K[1, 0], K[2, 0], K[2, 1] = w[2], -w[1], w[0]
        if th < 1e-8:
            sa, sb = 1.0, 0.5
        else:
            sa, sb = np.sin(th) / th, (1.0 - np.cos(th)) / (th * th)
        E = np.eye(3) + sa * K + sb * (K @ K)
        M = R[r] @ E
        # Gram-Schmidt on the columns (the rod axes in the world frame)
        c0 = M[:, 0] / np.sqrt(np.sum(M[:, 0] ** 2))
        c1 = M[:, 1] - np.sum(c0 * M[:, 1]) * c0
        c1 = c1 / np.sqrt(np.sum(c1 ** 2))
        R[r, :, 0] = c0
        R[r, :, 1] = c1
        R[r, 0, 2] = c0[1] * c1[2] - c0[2] * c1[1]
        R[r, 1, 2] = c0[2] * c1[0] - c0[0] * c1[2]
        R[r, 2, 2] = c0[0] * c1[1] - c0[1] * c1[0]
