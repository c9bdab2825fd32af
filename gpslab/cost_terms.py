"""Task costs written as data, in the style of MJPC's residual terms: :class:`TermCost`.

A cost is a list of terms, each a residual ``r = value - target``, a norm and weights::

    cost:
      terms:
        - {term: qpos, joint: hinge_1, norm: cosine, target: 0.0, weight: 1.0}
        - {term: qvel, joint: [slider, hinge_1], weight: 0.01}
        - {term: site_pos, site: tip, axes: z, target: 1.0, weight: 5.0, terminal_weight: 10.0}
        - {term: body_vel, body: torso, axes: x, norm: linear, weight: -1.0}
        - {term: sensor, sensor: torso_subtreelinvel, index: [0], weight: 1.0}
        - {term: ctrl, weight: 0.001}          # actuator: null = all actuators

``l(x, u) = sum weight * norm(r(x, u))``, ``l_N(x) = sum terminal_weight * norm(r(x))`` on
MuJoCo's physics state ``x = (qpos, qvel, act, ...)`` (``mjSTATE_PHYSICS``, the layout of
:class:`gpslab.adapters.MujocoAdapter`) and controls ``u`` (nu,). Kinds (element key): ``qpos``,
``qvel`` (``joint``: a name or a list; all their qpos / qvel entries), ``site_pos`` (``site``,
m), ``body_vel`` (``body``: the world linear velocity of its frame origin ``xpos``, m/s),
both with ``axes`` (a subset of "xyz", default "xyz"); ``sensor`` (``sensor``; ``index``, its
components, default all); ``ctrl`` (``actuator``: names, or all when absent or null). Other keys:
``name`` (the label; default e.g. ``qpos:hinge_1``), ``norm``, ``param``, ``target`` (a scalar or
one entry per component, default 0), ``weight`` (1), ``terminal_weight`` (0; not for ctrl).

Norms: ``quadratic`` 0.5 |r|^2 (default), ``smooth_abs`` sum sqrt(r_i^2 + p^2) - p (``param``
p > 0, default 0.1), ``cosine`` sum 1 - cos r_i (angles), ``linear`` sum r_i (reward-like: the
only norm that takes a negative weight; on the others one would reward error or make the cost
unbounded below). A qpos residual of an unlimited hinge under quadratic or smooth_abs is wrapped
to [-pi, pi).

The terms are read and checked against the model by :mod:`gpslab.cost_spec`.

Batched (loops over terms and bodies, none over points): positions and velocities by
:class:`gpslab.kinematics.Kinematics`; sensors by one ``mujoco.rollout`` call of one step on a
private ``MjData`` pool (``mj_step`` computes sensors in its ``mj_forward`` before integrating, so
the recorded ``sensordata`` are the start state's: the tests check it against ``mj_forward``),
from time 0 with a zero solver warm start, mocap bodies at their model pose, the terminal cost's
sensors with zero controls.

Derivatives: the norms' analytic; residual Jacobians analytic for qpos, qvel, ctrl (selections),
site_pos (the geometric Jacobian: for hinge and slide joints d qpos = d qvel coordinates) and
body_vel wrt qvel (the velocity is J(q) qvel); batched central finite differences of the residual
for body_vel wrt qpos and for sensor terms. Hessians are Gauss-Newton, ``lxx = sum w J' H_norm J``:
exact for the selections, the residual's curvature neglected for the others, as MJPC does.
Derivatives wrt the qpos of free or ball joints (quaternions) are not defined in qpos
coordinates: a cost whose terms depend on them still gives values (a sampling planner needs only
those) and its derivative methods raise a ValueError naming the joints.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from gpslab.cost_spec import KINDS, NORMS, Term, TermResolver
from gpslab.costs import Cost, RunningDerivatives, TerminalDerivatives
from gpslab.kinematics import Kinematics
from gpslab.validation import wrap_angle

__all__ = ["KINDS", "NORMS", "TermCost", "norm_derivatives", "norm_value"]

_PHYSICS = mujoco.mjtState.mjSTATE_PHYSICS.value
_POS, _VEL = mujoco.mjtStage.mjSTAGE_POS.value, mujoco.mjtStage.mjSTAGE_VEL.value


# -- norms ------------------------------------------------------------------------------------------
def _check_norm(norm: str) -> None:
    if norm not in NORMS:
        raise ValueError(f"unknown norm {norm!r}; norms: {list(NORMS)}")


def norm_value(norm: str, r, param: float = 0.1) -> np.ndarray:
    """The norm ``norm`` (one of :data:`NORMS`) of residuals r (B, k): (B,). ``param`` is the
    smooth_abs norm's p > 0 (in r's units)."""
    _check_norm(norm)
    r = np.asarray(r, dtype=float)
    if norm == "quadratic":
        return 0.5 * np.einsum("...i,...i->...", r, r)
    if norm == "smooth_abs":
        return (np.sqrt(r * r + param * param) - param).sum(axis=-1)
    if norm == "cosine":
        return (1.0 - np.cos(r)).sum(axis=-1)
    return r.sum(axis=-1)


def norm_derivatives(norm: str, r, param: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Gradient g (B, k) and Hessian diagonal h (B, k) of :func:`norm_value` wrt r (B, k)
    (every norm here is a sum over components, so its Hessian is diagonal; cosine's may be
    negative, cos r_i)."""
    _check_norm(norm)
    r = np.asarray(r, dtype=float)
    if norm == "quadratic":
        return r.copy(), np.ones_like(r)
    if norm == "smooth_abs":
        s = np.sqrt(r * r + param * param)
        return r / s, param * param / s ** 3
    if norm == "cosine":
        return np.sin(r), np.cos(r)
    return np.ones_like(r), np.zeros_like(r)


class TermCost(Cost):
    """A task cost as a list of residual terms on a MuJoCo model (see the module docstring).

    Parameters
    ----------
    model : mujoco.MjModel
        The env's model (read at construction; sensors are evaluated on a private ``MjData``).
    terms : sequence of mappings (dicts or OmegaConf nodes)
        The terms, each checked against the model's names here: a misspelled name, an unknown
        key, kind or norm, a bad ``axes``, a target of the wrong length, a non-finite weight or
        a negative weight on a norm other than ``linear`` raises ValueError naming the term
        ("cost term <i> (<name or kind>)", i counted from 0) and, for names, listing the
        model's names of that kind.
    nthread : int >= 0
        Threads of the sensor rollouts (0: the calling thread).
    fd_eps : float
        Step of the residuals' central finite differences (body_vel wrt qpos, sensors).

    Attributes
    ----------
    state_dim : int (``mj_stateSize(model, mjSTATE_PHYSICS)``); action_dim : int (nu);
    horizon : None (time-invariant); labels : list of str (one per term, in order).
    """

    def __init__(self, model: mujoco.MjModel, terms, *, nthread: int = 0, fd_eps: float = 1e-6):
        if not isinstance(model, mujoco.MjModel):
            raise TypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        if isinstance(nthread, bool) or not isinstance(nthread, (int, np.integer)) or nthread < 0:
            raise ValueError(f"nthread must be an integer >= 0, got {nthread!r}")
        if not (isinstance(fd_eps, (int, float)) and np.isfinite(fd_eps) and fd_eps > 0):
            raise ValueError(f"fd_eps must be a finite number > 0, got {fd_eps!r}")
        self.model, self.nthread, self.residual_fd_eps = model, int(nthread), float(fd_eps)
        self.kin = Kinematics(model)
        self.nq, self.nv = int(model.nq), int(model.nv)
        self.state_dim = int(mujoco.mj_stateSize(model, _PHYSICS))
        self.action_dim = int(model.nu)
        self.horizon = None
        self.terms = TermResolver(model, self.kin, self.state_dim, self.action_dim).resolve(terms)
        if not self.terms:
            raise ValueError("cost terms: the list is empty")
        labels = [t.label for t in self.terms]
        for t in self.terms:  # labels that repeat get the term's index (breakdown's keys differ)
            if labels.count(t.label) > 1:
                t.label = f"{t.label}#{t.index}"
        self.labels = [t.label for t in self.terms]
        if model.npluginstate and any(t.kind == "sensor" for t in self.terms):
            raise ValueError("cost terms: sensor terms on a model with plugin state are not "
                             "supported (the state x does not carry it)")
        self._runner = None  # the sensor rollout pool, made on first use

    @classmethod
    def from_config(cls, model: mujoco.MjModel, node, **kwargs) -> TermCost:
        """Build from a config node, ``{terms: [...]}`` or the list itself; keyword arguments go
        to the constructor."""
        if hasattr(node, "items"):
            keys = [str(k) for k in node.keys()]
            if keys != ["terms"]:
                extra = sorted(set(keys) - {"terms"})
                raise ValueError(f"cost config: expected the single key 'terms', got "
                                 f"{extra if extra else 'no terms key'}")
            node = node["terms"]
        return cls(model, node, **kwargs)

    def __getstate__(self):  # the rollout pool is rebuilt where the cost is unpickled
        state = self.__dict__.copy()
        state["_runner"] = None
        return state

    def __repr__(self) -> str:
        return f"TermCost({self.labels})"

    # -- residuals --------------------------------------------------------------------------------
    def _inputs(self, x, u=None) -> _Batch:
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if x.ndim != 2 or x.shape[1] != self.state_dim:
            raise ValueError(f"x must have shape (B, {self.state_dim}), got {x.shape}")
        if u is None:
            u = np.zeros((x.shape[0], self.action_dim))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        if u.shape != (x.shape[0], self.action_dim):
            raise ValueError(f"u must have shape ({x.shape[0]}, {self.action_dim}), got {u.shape}")
        return _Batch(self, x, u)

    def _residual(self, t: Term, b: _Batch) -> np.ndarray:
        """r = value - target of term t on a batch: (B, k)."""
        if t.cols is not None:
            v = b.z[:, t.cols]
        elif t.kind == "site_pos":
            v = self.kin.site_rows(b.frames, t.obj)[t.axes].T
        elif t.kind == "body_vel":
            v = self.kin.velocity_rows(b.frames, t.obj, b.frames.pos[t.obj], b.qvel_rows)[t.axes].T
        else:
            v = b.sensordata[:, t.sens]
        r = v - t.target
        if t.wrap is not None:
            r[:, t.wrap] = wrap_angle(r[:, t.wrap])
        return r

    def _chain_cols(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """(dof ids, qpos columns) of the hinge and slide joints that move ``body``: for them a
        qvel coordinate is the derivative of its qpos coordinate."""
        j = self.kin.chain_joints(body)
        return self.kin.jnt_dofadr[j], self.kin.jnt_qposadr[j]

    def _jacobian(self, t: Term, b: _Batch) -> np.ndarray:
        """d r / d z of a kinematic or sensor term, z = (x, u): (B, k, n + m)."""
        if t.kind == "sensor":
            return b.sensor_jacobian[:, t.sens]
        B, k = b.z.shape[0], len(t.target)
        J = np.zeros((B, k, b.z.shape[1]))
        kin = self.kin
        if t.kind == "site_pos":
            body = int(self.model.site_bodyid[t.obj])
            Jv = kin.jacobian_rows(b.frames, body, kin.site_rows(b.frames, t.obj))  # (3, nv, B)
            dofs, qcols = self._chain_cols(body)
            J[:, :, qcols] = Jv[t.axes][:, dofs].transpose(2, 0, 1)
            return J
        nq, nv = self.nq, self.nv
        Jv = kin.jacobian_rows(b.frames, t.obj, b.frames.pos[t.obj])
        J[:, :, nq:nq + nv] = Jv[t.axes].transpose(2, 0, 1)

        def vel(zz):  # zz (K, nq + nv) = (qpos, qvel)
            f = kin.frames(zz[:, :nq])
            return kin.velocity_rows(f, t.obj, f.pos[t.obj], zz[:, nq:].T)[t.axes].T

        qcols = self._chain_cols(t.obj)[1]
        J[:, :, qcols] = _central_differences(vel, b.z[:, :nq + nv], qcols, self.residual_fd_eps)
        return J

    # -- sensors ------------------------------------------------------------------------------------
    def _sensors(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """sensordata (K, nsensordata) at states x (K, n) and controls u (K, m): one rollout step
        each from time 0 (see the module docstring)."""
        if self._runner is None:
            self._runner = (mj_rollout.Rollout(nthread=self.nthread),
                            [mujoco.MjData(self.model) for _ in range(max(1, self.nthread))])
        ro, pool = self._runner
        K, n = x.shape
        full = np.zeros((K, 1 + n))  # column 0, the time, stays 0
        full[:, 1:] = x
        # MuJoCo would reset (and warn about) a state that is NaN or beyond mjMAXVAL and report
        # the reset state's sensors: such rows read NaN instead
        bad = ~(np.abs(full) <= 1e10).all(axis=1) | ~np.isfinite(u).all(axis=1)
        full[bad] = 0.0
        sd = np.empty((K, 1, self.model.nsensordata))
        ro.rollout([self.model] * K, pool, full, np.where(bad[:, None], 0.0, u)[:, None, :],
                   skip_checks=True, nstep=1, initial_warmstart=np.zeros((K, self.nv)),
                   state=np.empty((K, 1, 1 + n)), sensordata=sd)
        sd[bad] = np.nan
        return sd[:, 0]

    def _sensor_jacobian(self, b: _Batch) -> np.ndarray:
        """d sensordata / d z (B, nsensordata, n + m) by central differences, perturbing only
        the entries the sensors' stage reads (position: qpos; velocity: qpos, qvel; acceleration:
        the whole state and, for running costs, the controls)."""
        stage = max(int(self.model.sensor_needstage[t.obj]) for t in self.terms if t.kind == "sensor")
        n = self.state_dim
        ncol = self.nq if stage == _POS else self.nq + self.nv if stage == _VEL else \
            (n if b.terminal else n + self.action_dim)
        cols = np.arange(ncol)
        J = np.zeros((b.z.shape[0], self.model.nsensordata, b.z.shape[1]))
        J[:, :, cols] = _central_differences(lambda zz: self._sensors(zz[:, :n], zz[:, n:]),
                                             b.z, cols, self.residual_fd_eps)
        return J

    # -- the Cost interface -------------------------------------------------------------------------
    def running(self, x, u, t=None) -> np.ndarray:
        """Running cost l(x, u) (B,) at x (B, n), u (B, m); t (B,) is not used."""
        b = self._inputs(x, u)
        out = np.zeros(b.z.shape[0])
        for term in self.terms:
            if term.weight:
                out += term.weight * norm_value(term.norm, self._residual(term, b), term.param)
        return out

    def terminal(self, x) -> np.ndarray:
        """Terminal cost l_N(x) (B,) at x (B, n) (sensors read with zero controls)."""
        b = self._inputs(x)
        out = np.zeros(b.z.shape[0])
        for term in self.terms:
            if term.terminal_weight:
                out += term.terminal_weight * norm_value(term.norm, self._residual(term, b), term.param)
        return out

    def breakdown(self, x, u) -> dict[str, np.ndarray]:
        """Each term's weighted running value, label -> (B,), at x (B, n), u (B, m): what a log
        shows (the values sum to :meth:`running`)."""
        b = self._inputs(x, u)
        return {t.label: t.weight * norm_value(t.norm, self._residual(t, b), t.param)
                for t in self.terms}

    def _derivatives(self, b: _Batch, weight: Callable[[Term], float]):
        """l (B,), l_z (B, N), l_zz (B, N, N) over z = (x, u), Gauss-Newton (module docstring)."""
        terms = [t for t in self.terms if weight(t)]
        bad = {t.label: t.quat_joints for t in terms if t.quat_joints}
        if bad:
            joints = sorted({j for js in bad.values() for j in js})
            raise ValueError(f"cost terms {list(bad)} depend on the qpos of free or ball joints "
                             f"{joints} (quaternions): derivatives in qpos coordinates are not "
                             "defined; the cost's values are (a sampling planner needs only those)")
        B, N = b.z.shape
        l, lz, lzz = np.zeros(B), np.zeros((B, N)), np.zeros((B, N, N))
        for t in terms:
            w = weight(t)
            r = self._residual(t, b)
            l += w * norm_value(t.norm, r, t.param)
            g, h = norm_derivatives(t.norm, r, t.param)
            if t.cols is not None:  # a selection of distinct columns: J' g and J' H J by index
                lz[:, t.cols] += w * g
                lzz[:, t.cols, t.cols] += w * h
                continue
            J = self._jacobian(t, b)
            lz += w * (g[:, None, :] @ J)[:, 0]
            if t.norm != "linear":
                lzz += w * ((np.swapaxes(J, 1, 2) * h[:, None, :]) @ J)
        return l, lz, 0.5 * (lzz + np.swapaxes(lzz, 1, 2))

    def running_derivatives(self, x, u, t=None) -> RunningDerivatives:
        """Value and derivatives of :meth:`running` at B points (see the module docstring)."""
        b = self._inputs(x, u)
        l, lz, lzz = self._derivatives(b, lambda term: term.weight)
        n = self.state_dim
        return RunningDerivatives(l, lz[:, :n], lz[:, n:], lzz[:, :n, :n], lzz[:, n:, n:],
                                  lzz[:, n:, :n])

    def terminal_derivatives(self, x) -> TerminalDerivatives:
        """Value and derivatives of :meth:`terminal` at B points (see the module docstring)."""
        b = self._inputs(x)
        b.terminal = True
        l, lz, lzz = self._derivatives(b, lambda term: term.terminal_weight)
        n = self.state_dim
        return TerminalDerivatives(l, lz[:, :n], lzz[:, :n, :n])


class _Batch:
    """One batch of points z = (x, u) and what its terms share, computed on first use: the
    kinematic frames, the sensor readings and their finite-difference Jacobian."""

    def __init__(self, cost: TermCost, x: np.ndarray, u: np.ndarray):
        self.cost, self.x, self.u = cost, x, u
        self.z = np.concatenate([x, u], axis=1)
        self.terminal = False  # a terminal batch: its controls are not variables

    @cached_property
    def frames(self):
        return self.cost.kin.frames(self.x[:, :self.cost.nq])

    @cached_property
    def qvel_rows(self) -> np.ndarray:  # (nv, B), the kinematics' layout
        return np.ascontiguousarray(self.x[:, self.cost.nq:self.cost.nq + self.cost.nv].T)

    @cached_property
    def sensordata(self) -> np.ndarray:
        return self.cost._sensors(self.x, self.u)

    @cached_property
    def sensor_jacobian(self) -> np.ndarray:
        return self.cost._sensor_jacobian(self)


def _central_differences(f, z: np.ndarray, cols: np.ndarray, eps: float) -> np.ndarray:
    """d f / d z[:, cols] (B, k, c) of a batched f: (K, d) -> (K, k) at z (B, d) by central
    differences, f called once on all B * 2c perturbed points."""
    B, d = z.shape
    c = len(cols)
    zz = np.repeat(z[:, None, :], 2 * c, axis=1)
    ar = np.arange(c)
    zz[:, ar, cols] += eps
    zz[:, c + ar, cols] -= eps
    fz = np.asarray(f(zz.reshape(B * 2 * c, d))).reshape(B, 2 * c, -1)
    return np.swapaxes((fz[:, :c] - fz[:, c:]) / (2 * eps), 1, 2)
