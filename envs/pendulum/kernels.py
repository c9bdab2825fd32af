"""Compiled (numba) kernels of the pendulum: native step / state difference, the Jacobian of
the semi-implicit step, and the :class:`~gpslab.envs.pendulum.costs.TrackStateCost` running /
terminal values and derivatives.

Each kernel repeats the operations of its numpy counterpart in the same order (tests check
them equal), is compiled on first use (numba is imported lazily, so importing the env stays
cheap) and cached on disk. Angles are wrapped with :func:`gpslab.validation.wrap_angle` itself,
compiled, so there is one definition of the wrap.
"""

from __future__ import annotations

import numpy as np

from gpslab.validation import wrap_angle

_WRAP = None


def _wrap_kernel():
    """Set ``_WRAP`` to :func:`gpslab.validation.wrap_angle` compiled for scalars (once).

    The kernels call it as a module global, resolved when they compile, and numba inlines it, so
    each kernel's disk cache holds the code. numba keys that cache on this file only: after
    changing ``wrap_angle`` clear ``envs/pendulum/__pycache__`` (the compiled-equals-numpy
    tests catch a stale kernel).
    """
    global _WRAP
    if _WRAP is None:
        from numba import njit

        _WRAP = njit(inline="always")(wrap_angle)
    return _WRAP


_NATIVE = None


def _native_kernels():
    """numba cfuncs (step, difference) of :class:`PendulumPhysics`, made once per process.

    Same operations in the same order as :meth:`PendulumPhysics.step` and
    :meth:`PendulumEnv.state_difference`; params = (m, l, b, g, dt, max_speed, max_torque, rk4).
    """
    global _NATIVE
    if _NATIVE is not None:
        return _NATIVE
    from numba import carray, cfunc, types

    _wrap_kernel()  # the kernels below call the global _WRAP (a closure would defeat the cache)

    ptr = types.CPointer(types.float64)
    sig = types.void(ptr, ptr, ptr, ptr)

    @cfunc(sig, cache=True)
    def _pendulum_step(xp, up, pp, outp):
        x, u, p, out = carray(xp, 2), carray(up, 1), carray(pp, 8), carray(outp, 2)
        m, l, b, g, dt, max_speed, max_torque = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
        inertia = m * l**2
        th, thd = x[0], x[1]
        tau = min(max(u[0], -max_torque), max_torque)
        if p[7] == 0.0:
            thd_new = thd + dt * ((tau - b * thd - m * g * l * np.sin(th)) / inertia)
            thd_new = min(max(thd_new, -max_speed), max_speed)
            th_new = th + dt * thd_new
        else:
            k1t = thd
            k1v = (tau - b * thd - m * g * l * np.sin(th)) / inertia
            a2, v2 = th + 0.5 * dt * k1t, thd + 0.5 * dt * k1v
            k2t, k2v = v2, (tau - b * v2 - m * g * l * np.sin(a2)) / inertia
            a3, v3 = th + 0.5 * dt * k2t, thd + 0.5 * dt * k2v
            k3t, k3v = v3, (tau - b * v3 - m * g * l * np.sin(a3)) / inertia
            a4, v4 = th + dt * k3t, thd + dt * k3v
            k4t, k4v = v4, (tau - b * v4 - m * g * l * np.sin(a4)) / inertia
            th_new = th + dt / 6.0 * (k1t + 2 * k2t + 2 * k3t + k4t)
            thd_new = thd + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        out[1] = min(max(thd_new, -max_speed), max_speed)
        out[0] = _WRAP(th_new)

    @cfunc(sig, cache=True)
    def _pendulum_difference(ap, bp, pp, outp):
        a, b, out = carray(ap, 2), carray(bp, 2), carray(outp, 2)
        out[0] = _WRAP(a[0] - b[0])
        out[1] = a[1] - b[1]

    _NATIVE = (_pendulum_step, _pendulum_difference)
    return _NATIVE


_JACOBIAN_KERNEL = None


def _jacobian_kernel():
    """Compiled (numba) :meth:`PendulumPhysics.jacobians` of the semi-implicit step, made once.

    ``f(x (B, 2), u (B, 1), m, l, b, g, dt, inertia, max_speed, max_torque) -> A, B`` with the
    operations of the array formulas: d thd'/d(th, thd, u) zero where the velocity clip is
    active, d thd'/du zero where the torque clip is.
    """
    global _JACOBIAN_KERNEL
    if _JACOBIAN_KERNEL is not None:
        return _JACOBIAN_KERNEL
    from numba import njit

    @njit(cache=True)
    def _semi_implicit_jacobians(x, u, m, l, b, g, dt, inertia, max_speed, max_torque):
        n = x.shape[0]
        A = np.empty((n, 2, 2))
        B = np.empty((n, 2, 1))
        mgl = m * g * l
        kv = 1.0 - dt * b / inertia
        ku = dt / inertia
        for i in range(n):
            th, thd, tau = x[i, 0], x[i, 1], u[i, 0]
            active_u = 1.0 if abs(tau) <= max_torque else 0.0
            tc = tau
            if tc < -max_torque:
                tc = -max_torque
            if tc > max_torque:
                tc = max_torque
            thd_new = thd + dt * ((tc - b * thd - mgl * np.sin(th)) / inertia)
            free_v = 1.0 if abs(thd_new) <= max_speed else 0.0
            dv_dth = -dt * m * g * l * np.cos(th) / inertia * free_v
            dv_dthd = kv * free_v
            dv_du = ku * active_u * free_v
            A[i, 0, 0] = 1.0 + dt * dv_dth
            A[i, 0, 1] = dt * dv_dthd
            A[i, 1, 0] = dv_dth
            A[i, 1, 1] = dv_dthd
            B[i, 0, 0] = dt * dv_du
            B[i, 1, 0] = dv_du
        return A, B

    _JACOBIAN_KERNEL = _semi_implicit_jacobians
    return _JACOBIAN_KERNEL


_TRACK_DERIVATIVES = None


def _track_derivative_kernels():
    """Compiled (numba) running / terminal derivatives of :class:`TrackStateCost`, made once.

    Same operations as :meth:`TrackStateCost.running` / :meth:`TrackStateCost.terminal` and
    their derivative formulas, ``l = dt [wc/2 u^2 + s(t)/2 (wp_run e^2 + wv_run ed^2)]``:
    ``lx = dt s(t) (wp_run e, wv_run ed)``, ``lu = dt wc u``, diagonal Hessians, ``lux = 0``
    (params as :meth:`TrackStateCost._native_params`).
    """
    global _TRACK_DERIVATIVES
    if _TRACK_DERIVATIVES is not None:
        return _TRACK_DERIVATIVES
    from numba import njit

    _wrap_kernel()  # the kernels below call the global _WRAP (a closure would defeat the cache)

    @njit(cache=True)
    def _running(x, u, t, p):
        dt, wc, wp_run, wv_run, g0, g1, mode, horizon = p[0], p[1], p[2], p[3], p[6], p[7], \
            p[8], p[9]
        n = x.shape[0]
        l = np.empty(n)
        lx = np.empty((n, 2))
        lu = np.empty((n, 1))
        lxx = np.zeros((n, 2, 2))
        luu = np.empty((n, 1, 1))
        lux = np.zeros((n, 1, 2))
        dw = dt * wc
        for i in range(n):
            e = _WRAP(x[i, 0] - g0)
            ed = x[i, 1] - g1
            if mode == 0.0:  # intermediate
                sched = 1.0
            elif mode == 1.0:  # final_only
                sched = 0.0
            else:  # time_varying
                r = t[i] / horizon
                sched = r * r
            s = sched * dt
            lx[i, 0] = s * wp_run * e
            lx[i, 1] = s * wv_run * ed
            lxx[i, 0, 0] = s * wp_run
            lxx[i, 1, 1] = s * wv_run
            ui = u[i, 0]
            l[i] = dt * (0.5 * wc * (ui * ui) + 0.5 * sched * (wp_run * (e * e) + wv_run * (ed * ed)))
            lu[i, 0] = dw * ui
            luu[i, 0, 0] = dw
        return l, lx, lu, lxx, luu, lux

    @njit(cache=True)
    def _terminal(x, p):
        wp, wv, g0, g1 = p[4], p[5], p[6], p[7]
        n = x.shape[0]
        l = np.empty(n)
        lx = np.empty((n, 2))
        lxx = np.zeros((n, 2, 2))
        for i in range(n):
            e = _WRAP(x[i, 0] - g0)
            ed = x[i, 1] - g1
            lx[i, 0] = wp * e
            lx[i, 1] = wv * ed
            lxx[i, 0, 0] = wp
            lxx[i, 1, 1] = wv
            l[i] = 0.5 * (wp * (e * e) + wv * (ed * ed))
        return l, lx, lxx

    _TRACK_DERIVATIVES = (_running, _terminal)
    return _TRACK_DERIVATIVES


_NATIVE_TRACK_COST = None


def _native_track_cost_kernels():
    """numba cfuncs (running, terminal) of :class:`TrackStateCost`, made once per process.

    Same operations as :meth:`TrackStateCost.running` / :meth:`TrackStateCost.terminal`;
    params = (dt, wc, wp_run, wv_run, wp, wv, goal_th, goal_thd, mode index, horizon).
    """
    global _NATIVE_TRACK_COST
    if _NATIVE_TRACK_COST is not None:
        return _NATIVE_TRACK_COST
    from numba import carray, cfunc, types

    _wrap_kernel()  # the kernels below call the global _WRAP (a closure would defeat the cache)

    ptr = types.CPointer(types.float64)

    @cfunc(types.float64(ptr, ptr, types.int64, ptr), cache=True)
    def _track_running(xp, up, t, pp):
        x, u, p = carray(xp, 2), carray(up, 1), carray(pp, 10)
        dt, wc, wp_run, wv_run = p[0], p[1], p[2], p[3]
        e = _WRAP(x[0] - p[6])
        ed = x[1] - p[7]
        if p[8] == 0.0:  # intermediate
            s = 1.0
        elif p[8] == 1.0:  # final_only
            s = 0.0
        else:  # time_varying
            r = t / p[9]
            s = r * r
        return dt * (0.5 * wc * (u[0] * u[0]) + 0.5 * s * (wp_run * (e * e) + wv_run * (ed * ed)))

    @cfunc(types.float64(ptr, ptr), cache=True)
    def _track_terminal(xp, pp):
        x, p = carray(xp, 2), carray(pp, 10)
        e = _WRAP(x[0] - p[6])
        ed = x[1] - p[7]
        return 0.5 * (p[4] * (e * e) + p[5] * (ed * ed))

    _NATIVE_TRACK_COST = (_track_running, _track_terminal)
    return _NATIVE_TRACK_COST

