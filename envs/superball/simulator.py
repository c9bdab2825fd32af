"""The gpslab simulator interface of :class:`~gpslab.envs.superball.SuperballEnv`.

:class:`SuperballSimulatorMixin` holds what optimisers use: the state chart (MuJoCo state <->
simulator state ``x``, see the env module docstring for the layout), ``get_state`` /
``set_state``, batched ``step_state`` and ``rollout`` on ``mujoco.rollout``'s thread pool,
``state_difference`` / ``tangent_difference`` and ``dynamics_jacobians`` from MuJoCo's
``mjd_transitionFD``. It is the env's simulator half, not a class of its own: it reads the
attributes :class:`~gpslab.envs.superball.SuperballEnv` sets up.
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from gpslab.envs.superball.rotations import (
    quat_to_rotvec,
    right_jacobian,
    rotvec_to_quat,
    wrap_rotvec_near,
)
from gpslab.validation import as_array

__all__ = ["SuperballSimulatorMixin"]

_ROLLOUT_BUDGET = 1 << 15  # physics steps per mujoco.rollout call (bounds its output buffer)


class SuperballSimulatorMixin:
    """Simulator methods of :class:`~gpslab.envs.superball.SuperballEnv` (mixed into it).

    Uses the env's ``model``, ``data``, ``params``, ``state_dim``, ``action_dim``, ``dt``,
    ``frame_skip``, ``action_mode``, ``action_low`` / ``action_high``, ``nthread`` and its
    private ``_nv``, ``_nu``, ``_nstate``, ``_x``, ``_roller``, ``_roll_data``, ``_jac_data``
    and ``_set_raw``. Controls ``u`` are in physical units: rest lengths (m) or rest-length
    velocities (m/s).
    """

    def _motor_velocity(self, u: np.ndarray, act: np.ndarray) -> np.ndarray:
        """Motor velocities (B, m) in m/s held over a control period, from controls u (B, m)
        (clipped to the limits) and motor positions act (B, m)."""
        u = np.clip(u, self.action_low, self.action_high)
        if self.action_mode == "velocity":
            return u
        vmax = self.params.motor_speed
        return np.clip((u - act[:, : self.action_dim]) / self.dt, -vmax, vmax)

    def _chart_now(self) -> np.ndarray:
        """The simulator state (n,) of ``self.data`` (per-rod MuJoCo calls: faster than numpy
        on six quaternions)."""
        d = self.data
        x = np.empty(self.state_dim)
        qpos = d.qpos
        for i in range(6):
            x[6 * i:6 * i + 3] = qpos[7 * i:7 * i + 3]
            mujoco.mju_quat2Vel(x[6 * i + 3:6 * i + 6], qpos[7 * i + 3:7 * i + 7], 1.0)
        x[36:36 + self._nv] = d.qvel
        x[36 + self._nv:] = d.act
        return x

    def _chart(self, qpos, qvel, act) -> np.ndarray:
        B = qpos.shape[0]
        q = qpos.reshape(B, 6, 7)
        pr = np.concatenate([q[..., :3], quat_to_rotvec(q[..., 3:])], axis=-1).reshape(B, 36)
        return np.concatenate([pr, qvel, act], axis=1)

    def _split(self, x):
        B = x.shape[0]
        pr = x[:, :36].reshape(B, 6, 6)
        qpos = np.concatenate([pr[..., :3], rotvec_to_quat(pr[..., 3:])], axis=-1).reshape(B, 42)
        return qpos, x[:, 36:36 + self._nv], x[:, 36 + self._nv:]

    def mujoco_state(self, x: np.ndarray) -> np.ndarray:
        """Simulator states (B, n) -> MuJoCo ``mjSTATE_FULLPHYSICS`` vectors (B, 1+nq+nv+na),
        time 0."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        qpos, qvel, act = self._split(x)
        return np.concatenate([np.zeros((x.shape[0], 1)), qpos, qvel, act], axis=1)

    def state_from_mujoco(self, s: np.ndarray) -> np.ndarray:
        """MuJoCo ``mjSTATE_FULLPHYSICS`` vectors (B, nstate) -> simulator states (B, n)."""
        s = np.atleast_2d(s)
        nq = self.model.nq
        return self._chart(s[:, 1:1 + nq], s[:, 1 + nq:1 + nq + self._nv],
                           s[:, 1 + nq + self._nv:])

    def get_state(self) -> np.ndarray:
        """Copy of the full simulator state (n,) (see the module docstring for the layout)."""
        return self._x.copy()

    def set_state(self, state: np.ndarray) -> None:
        """Set the full simulator state from (n,)."""
        x = as_array("state", state, shape=(self.state_dim,))
        qpos, qvel, act = self._split(x[None])
        self._set_raw(qpos[0], qvel[0], act[0])

    def state_difference(self, x1: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """``x1 - x0`` in the state chart (..., n), rotation vectors of x1 re-wrapped to the
        representative nearest x0's (so a rod turning through pi does not jump)."""
        x1 = np.asarray(x1, dtype=float)
        x0 = np.asarray(x0, dtype=float)
        x0b = np.broadcast_to(x0, np.broadcast_shapes(x0.shape, x1.shape))
        out = (x1 - x0b).copy()
        lead = out.shape[:-1]
        r1 = x1[..., :36].reshape(x1.shape[:-1] + (6, 6))[..., 3:]
        r0 = x0b[..., :36].reshape(lead + (6, 6))[..., 3:]
        dr = wrap_rotvec_near(r1, r0) - r0
        o = out[..., :36].reshape(lead + (6, 6))
        o[..., 3:] = dr
        out[..., :36] = o.reshape(lead + (36,))
        return out

    def tangent_difference(self, x1: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """MuJoCo's tangent-space difference (B, 2nv+na): ``mj_differentiatePos`` of the
        positions (body-frame rotation vectors), then velocity and act differences."""
        x1 = np.atleast_2d(x1)
        x0 = np.broadcast_to(np.atleast_2d(x0), x1.shape)
        q1, _, _ = self._split(x1)
        q0, _, _ = self._split(x0)
        out = np.asarray(x1 - x0, dtype=float).copy()
        dq = np.zeros(self._nv)
        for b in range(x1.shape[0]):
            mujoco.mj_differentiatePos(self.model, dq, 1.0, q0[b], q1[b])
            out[b, :36] = dq
        return out

    def _pool(self):
        if self._roller is None:
            nt = self.nthread
            self._roller = mj_rollout.Rollout(nthread=0 if nt == 1 else nt)
            self._roll_data = [mujoco.MjData(self.model) for _ in range(nt)]
        return self._roller

    def _simulate(self, s0: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Roll MuJoCo states s0 (B, nstate) through motor velocities vel (B, T, m), each held
        for ``frame_skip`` steps; return the states at the control instants (B, T, nstate)."""
        roller = self._pool()
        B, T, _ = vel.shape
        fs = self.frame_skip
        out = np.empty((B, T, self._nstate))
        tseg = max(1, min(T, _ROLLOUT_BUDGET // fs))
        bseg = max(1, min(B, _ROLLOUT_BUDGET // (fs * tseg)))
        models = [self.model] * bseg
        h = float(self.model.opt.timestep)
        for b0 in range(0, B, bseg):
            b1 = min(B, b0 + bseg)
            init = np.array(s0[b0:b1])
            # The time slot carries a clock: MuJoCo silently resets a diverging state to the
            # default pose (and its time to 0) inside mujoco.rollout, which shows up as a break
            # in the clock. Such rows become NaN from the reset on (never a plausible-looking
            # teleported state).
            init[:, 0] = 1.0
            dead = np.zeros(b1 - b0, dtype=bool)
            for t0 in range(0, T, tseg):
                t1 = min(T, t0 + tseg)
                n = (t1 - t0) * fs
                ctrl = np.zeros((b1 - b0, n, self._nu))
                ctrl[:, :, : self.action_dim] = np.repeat(vel[b0:b1, t0:t1], fs, axis=1)
                buf = np.empty((b1 - b0, n, self._nstate))
                roller.rollout(models[: b1 - b0], self._roll_data, init, ctrl, skip_checks=True,
                               nstep=n, initial_warmstart=None, state=buf, sensordata=None)
                clock = init[:, :1] + h * np.arange(1, n + 1)[None]
                broke = np.abs(buf[:, :, 0] - clock) > 1e-6
                broke |= ~np.all(np.isfinite(buf), axis=2)
                broke = np.logical_or.accumulate(broke | dead[:, None], axis=1)
                buf[broke] = np.nan
                dead = broke[:, -1]
                out[b0:b1, t0:t1] = buf[:, fs - 1::fs]
                init = np.ascontiguousarray(buf[:, -1])
                init[dead] = s0[b0:b1][dead]  # keep the pool's inputs valid; outputs stay NaN
                init[dead, 0] = 1.0
        out[:, :, 0] = 0.0  # time is not part of the simulator state
        return out

    def step_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Batched transition over one control period: x (B, n), u (B, m) -> x' (B, n).

        ``u`` in physical units (clipped to ``action_low/high`` as the env clips); runs on
        ``mujoco.rollout`` (multi-threaded); the env's own state is untouched. A row whose
        integration fails (MuJoCo's bad position/velocity/acceleration reset) comes back NaN,
        so optimisers reject it instead of accepting a teleported state.
        """
        x = as_array("x", x, ndim=2, shape=(None, self.state_dim))
        u = as_array("u", u, ndim=2, shape=(x.shape[0], self.action_dim))
        return self.rollout(x, u[:, None, :])[:, 1]

    def rollout(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Open-loop rollouts: x0 (B, n), controls u (B, T, m) -> states (B, T+1, n).

        One ``mujoco.rollout`` call per memory-bounded chunk, on a thread pool kept for the
        env's lifetime. In ``rest_length`` mode the bounded-speed motor positions depend only on
        the controls, so the motor velocities for the whole horizon are computed up front.
        """
        x0 = as_array("x0", x0, ndim=2, shape=(None, self.state_dim))
        u = as_array("u", u, ndim=3, shape=(x0.shape[0], None, self.action_dim))
        B, T, m = u.shape
        act = x0[:, 36 + self._nv: 36 + self._nv + m].copy()
        vel = np.empty((B, T, m))
        lo, hi = self.params.rest_length_range
        for t in range(T):
            vel[:, t] = self._motor_velocity(u[:, t], act)
            act = np.clip(act + self.dt * vel[:, t], lo, hi)
        s = self._simulate(self.mujoco_state(x0), vel)
        out = np.empty((B, T + 1, self.state_dim))
        out[:, 0] = x0
        nq = self.model.nq
        flat = s.reshape(B * T, -1)
        out[:, 1:] = self._chart(flat[:, 1:1 + nq], flat[:, 1 + nq:1 + nq + self._nv],
                                 flat[:, 1 + nq + self._nv:]).reshape(B, T, -1)
        return out

    def _chart_jacobian(self, x: np.ndarray) -> np.ndarray:
        """(n, n) map from chart perturbations to MuJoCo tangent perturbations at x (n,)."""
        M = np.eye(self.state_dim)
        J = right_jacobian(x[:36].reshape(6, 6)[:, 3:])
        for i in range(6):
            M[6 * i + 3:6 * i + 6, 6 * i + 3:6 * i + 6] = J[i]
        return M

    def dynamics_jacobians(self, x: np.ndarray, u: np.ndarray, *, eps: float = 1e-6,
                           centered: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians of :meth:`step_state` at B points: A (B, n, n), B (B, n, m).

        MuJoCo's ``mjd_transitionFD`` at every physics step of the control period, chained
        (``A = A_K ... A_1``, ``B = sum_k A_K ... A_{k+1} B_k``), composed with the motor map
        (``rest_length`` mode: d vel / d u = 1 / control_period where the motor is not
        saturated) and mapped from MuJoCo's tangent space into the state chart. Simulates
        ``jacobian_transitions`` control periods per point (``frame_skip * (2 nv + na + nu + 2)``
        physics steps with forward differences; see the env's class docstring), on one thread.
        """
        x = as_array("x", x, ndim=2, shape=(None, self.state_dim))
        u = as_array("u", u, ndim=2, shape=(x.shape[0], self.action_dim))
        n, m, nu = self.state_dim, self.action_dim, self._nu
        if self._jac_data is None:
            self._jac_data = mujoco.MjData(self.model)
        d = self._jac_data
        Ak = np.zeros((n, n))
        Bk = np.zeros((n, nu))
        A_out = np.empty((x.shape[0], n, n))
        B_out = np.empty((x.shape[0], n, m))
        vmax = self.params.motor_speed
        act_cols = 2 * self._nv + np.arange(m)
        for b in range(x.shape[0]):
            qpos, qvel, act = self._split(x[b:b + 1])
            mujoco.mj_resetData(self.model, d)
            d.qpos[:], d.qvel[:], d.act[:] = qpos[0], qvel[0], act[0]
            vel = self._motor_velocity(u[b:b + 1], act)[0]
            d.ctrl[:m] = vel
            A = np.eye(n)
            Bt = np.zeros((n, nu))
            for _ in range(self.frame_skip):
                mujoco.mjd_transitionFD(self.model, d, eps, centered, Ak, Bk, None, None)
                A = Ak @ A
                Bt = Ak @ Bt + Bk
                mujoco.mj_step(self.model, d)
            Bc = Bt[:, :m]
            uc = np.clip(u[b], self.action_low, self.action_high)
            inside = (u[b] >= self.action_low) & (u[b] <= self.action_high)
            if self.action_mode == "rest_length":
                raw = (uc - act[0, :m]) / self.dt
                g = ((np.abs(raw) < vmax) & inside) / self.dt
                Bu = Bc * g
                A[:, act_cols] -= Bc * ((np.abs(raw) < vmax) / self.dt)
            else:
                Bu = Bc * inside
            x_out = self._chart(d.qpos[None], d.qvel[None], d.act[None])[0]
            M_in = self._chart_jacobian(x[b])
            M_out = self._chart_jacobian(x_out)
            A_out[b] = np.linalg.solve(M_out, A @ M_in)
            B_out[b] = np.linalg.solve(M_out, Bu)
        return A_out, B_out
