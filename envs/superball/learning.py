"""What learning algorithms need from ``gpslab/SUPERball-MJCF-v0`` beyond the simulator
interface: the env's observation as a function of the simulator state (batched), the task's
translation symmetry, the scripted gait as a state-feedback baseline, the maps between actions and
controls, and the goal (:meth:`set_heading`, :meth:`privileged_observation`,
:meth:`current_observation`).

:class:`SuperballLearningMixin` is mixed into :class:`~gpslab.envs.superball.SuperballEnv`:

- :meth:`observation` maps simulator states (B, n) to the observations ``step`` returns, so a
  network trained on sampled *states* (MDGPS's S-step) sees exactly what it gets at run time
  (tested equal to the env's own observations);
- :meth:`canonical_state` moves a state horizontally so that the rods' centroid is over the
  origin: the physics and the cost (velocity along the heading) do not change under a
  horizontal translation, so a condition that continues where an earlier rollout ended can
  start where the local controllers' references are;
- :meth:`baseline_policy` is :class:`~gpslab.envs.superball.ScriptedGait` as a batched
  function of states, ``policy(x (B, n), t) -> u (B, m)`` (the sampler's callable form), e.g.
  the mean of MDGPS's initial controllers (``init="baseline"``).
"""

from __future__ import annotations

import mujoco
import numpy as np

from gpslab.envs.superball.rotations import heading_frame, unit_heading

__all__ = ["SuperballLearningMixin", "rotvec_to_matrix"]


def rotvec_to_matrix(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (Rodrigues' formula)."""
    r = np.asarray(r, dtype=float)
    theta = np.linalg.norm(r, axis=-1)[..., None, None]
    K = np.zeros(r.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -r[..., 2], r[..., 1]
    K[..., 1, 0], K[..., 1, 2] = r[..., 2], -r[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -r[..., 1], r[..., 0]
    small = theta < 1e-8
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / (t * t))
    return np.eye(3) + a * K + b * (K @ K)


class SuperballLearningMixin:
    """Learning-side maps of :class:`~gpslab.envs.superball.SuperballEnv` (mixed into it)."""

    def end_kinematics(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rod-end positions (B, 12, 3) m, velocities (B, 12, 3) m/s and rod axes (B, 6, 3) of
        simulator states x (B, n) (or (n,): then without the batch axis)."""
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        X = np.atleast_2d(x)
        if X.shape[-1] != self.state_dim:
            raise ValueError(f"x must have shape (..., {self.state_dim}), got {x.shape}")
        B = X.shape[0]
        pr = X[:, :36].reshape(B, 6, 6)
        R = rotvec_to_matrix(pr[..., 3:])                         # (B, 6, 3, 3)
        local = self.model.site_pos[self.sb.end_site].reshape(6, 2, 3)
        arm = np.einsum("brij,rej->brei", R, local)               # (B, 6, 2, 3) world frame
        P = pr[:, :, None, :3] + arm
        v = X[:, 36:72].reshape(B, 6, 6)
        w_world = np.einsum("brij,brj->bri", R, v[..., 3:])      # qvel's angular part is local
        V = v[:, :, None, :3] + np.cross(w_world[:, :, None, :], arm)
        P, V, zax = P.reshape(B, 12, 3), V.reshape(B, 12, 3), R[..., :, 2]
        return (P[0], V[0], zax[0]) if single else (P, V, zax)

    def observation(self, x: np.ndarray) -> np.ndarray:
        """The observation ``step`` returns in state x: (B, obs_dim) from (B, n), or (obs_dim,)
        from (n,). ``"sensors"`` runs ``mj_forward`` per state (the accelerometers)."""
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        X = np.atleast_2d(x)
        if X.ndim != 2 or X.shape[1] != self.state_dim:
            raise ValueError(f"x must have shape (..., {self.state_dim}), got {x.shape}")
        m = self.action_dim
        if self.obs_mode == "robot":
            raise ValueError("obs='robot' observations are not a function of the state (sensor "
                             "noise and biases, the attitude filter's history); learn from the "
                             "env's own steps, e.g. algo=distill")
        if self.obs_mode == "full_state":
            out = X.copy()
        elif self.obs_mode == "state":
            P, V, _ = self.end_kinematics(X)
            P, V = P @ self._heading_frame.T, V @ self._heading_frame.T
            rel = P - P.mean(axis=1, keepdims=True)
            out = np.concatenate([rel.reshape(-1, 36), V.reshape(-1, 36),
                                  X[:, 36 + self._nv:36 + self._nv + m]], axis=1)
        else:
            _, _, zax = self.end_kinematics(X)
            angles = np.arccos(np.clip(zax[..., 2], -1.0, 1.0))
            axial = np.empty((X.shape[0], 6))
            d = self._scratch_data()
            qpos, qvel, act = self._split(X)
            for b in range(X.shape[0]):
                mujoco.mj_resetData(self.model, d)
                d.qpos[:], d.qvel[:], d.act[:] = qpos[b], qvel[b], act[b]
                mujoco.mj_forward(self.model, d)
                axial[b] = d.sensordata[self._imu].reshape(6, 3)[:, 2]
            out = np.concatenate([angles, axial, X[:, 36 + self._nv:36 + self._nv + m]], axis=1)
        return out[0] if single else out

    def _scratch_data(self):
        if getattr(self, "_obs_data", None) is None:
            self._obs_data = mujoco.MjData(self.model)
        return self._obs_data

    def canonical_state(self, x: np.ndarray) -> np.ndarray:
        """x (..., n) moved horizontally so that the rods' centroid is over the origin (equal
        rod masses: the mean of the rod centres). Velocities, orientations and motors are
        unchanged; the physics and the cost are invariant under this move."""
        out = np.array(x, dtype=float)
        lead = out.shape[:-1]
        pos = out[..., :36].reshape(lead + (6, 6))
        pos[..., :2] -= pos[..., :2].mean(axis=-2, keepdims=True)
        out[..., :36] = pos.reshape(lead + (36,))
        return out

    def ground_triangles(self, x: np.ndarray) -> np.ndarray:
        """Index (0-19) of the face nearest the ground per state x (B, n): (B,) ints."""
        P, _, _ = self.end_kinematics(np.atleast_2d(x))
        tri = self.sb.topology.triangles
        return np.argmin(P[:, tri, 2].max(axis=2), axis=1)

    def baseline_policy(self, contraction: float | None = None):
        """The scripted gait as a batched state-feedback policy ``f(x (B, n), t) -> u (B, m)``
        in control units, for :func:`gpslab.sampling.sample`. It keeps each row's last command
        (the gait's memory on open faces) and forgets it at ``t == 0``."""
        from gpslab.envs.superball.gait import ScriptedGait

        gait = ScriptedGait(self, contraction=contraction)
        memory: dict[str, np.ndarray | None] = {"last": None}

        def policy(x: np.ndarray, t: int) -> np.ndarray:
            X = np.atleast_2d(x)
            last = None if t == 0 else memory["last"]
            tris = self.ground_triangles(X)
            tgt = np.stack([gait.target_rest_lengths(int(tri), None if last is None else last[b])
                            for b, tri in enumerate(tris)])
            memory["last"] = tgt
            if self.action_mode == "rest_length":
                return tgt
            vmax = self.params.motor_speed
            act = X[:, 36 + self._nv:36 + self._nv + self.action_dim]
            return np.clip((tgt - act) / self.dt, -vmax, vmax)

        return policy

    # -- actions and goals ----------------------------------------------------------------
    def action_to_control(self, action: np.ndarray) -> np.ndarray:
        """Normalised action (..., m) in [-1, 1] -> control in physical units (m or m/s).

        Affine onto ``[action_low, action_high]``, not clipped (:meth:`step` clips the action,
        the simulator methods the control)."""
        a = np.asarray(action, dtype=float)
        if a.ndim == 0 or a.shape[-1] != self.action_dim:
            raise ValueError(f"action must have shape (..., {self.action_dim}), got {a.shape}")
        return self.action_low + 0.5 * (a + 1.0) * (self.action_high - self.action_low)

    def control_to_action(self, u: np.ndarray) -> np.ndarray:
        """Control in physical units (..., m) -> normalised action in [-1, 1] (clipped)."""
        u = np.asarray(u, dtype=float)
        if u.ndim == 0 or u.shape[-1] != self.action_dim:
            raise ValueError(f"u must have shape (..., {self.action_dim}), got {u.shape}")
        a = 2.0 * (u - self.action_low) / (self.action_high - self.action_low) - 1.0
        return np.clip(a, -1.0, 1.0)

    def current_observation(self) -> np.ndarray:
        """The observation of the current state in the current goal frame, without a new
        sensor reading (``obs="robot"`` reuses the last one): what :meth:`step` would have
        returned had :meth:`set_heading` been called before it."""
        return self._observation(read=False)

    def privileged_observation(self) -> np.ndarray:
        """The ``"state"`` observation of the current state (rod ends about the centroid and
        their velocities in the goal frame, the motors), whatever ``obs`` is: what a teacher
        that knows the simulator's state sees (:class:`gpslab.algos.Distill`)."""
        P, V = self._P @ self._heading_frame.T, self._V @ self._heading_frame.T
        return np.concatenate([(P - P.sum(axis=0) / 12.0).ravel(), V.ravel(),
                               self.data.act[: self.action_dim]])

    def set_heading(self, heading) -> None:
        """Change the goal: roll along ``heading`` (an angle in rad from +x, or a (2,) direction)
        from the next step on. The reward, the ``"state"`` and ``"robot"`` observations' frame and
        the cost the optimisers see all follow it. Every reset turns the robot to the heading
        given at construction and restores that goal (so a policy can be asked for any heading
        relative to its pose, and a seed gives the same episode whatever came before)."""
        self.heading = unit_heading(heading)
        self._heading_frame = heading_frame(self.heading)
        self.cost.set_heading(self.heading)
