"""The fast-path boundary: every shortcut the shared LQ pieces take for speed, in one place.

:mod:`gpslab.lq`, :mod:`gpslab.backward` and :mod:`gpslab.sampling` read as the reference: their
public constructors and functions check what they are given. On a small system (the
pendulum: two states, one control) an iLQR iteration is short enough that checks and
allocations of microseconds each show in ``scripts/bench_ilqr.py``. Where one of those modules
skips a check or reuses an array, it calls a function of this module; nothing else in the
project takes such a shortcut. Each entry says what it skips and why that is safe:

- :func:`unchecked` skips a dataclass's ``__init__`` / ``__post_init__``: the shape, dtype and
  covariance checks of :class:`gpslab.lq.LQApproximation` and
  :class:`gpslab.lq.LinearGaussianController`. Safe where the caller built the fields itself
  (float64, C order, consistent shapes) and checked the shapes of what it did not build
  (:func:`gpslab.lq.quadratize` checks what the simulator and the cost returned).
- :func:`time_indices` reuses one ``np.arange``. Safe: it is read-only, so no caller can
  alter the shared copy.
- :func:`no_second_order`, :func:`no_defect` reuse the zero-size placeholders the compiled
  backward pass takes for absent DDP terms and defect. Safe: there is nothing in them.
- :func:`is_line_search` and :func:`line_search_args` let :func:`gpslab.sampling.sample` skip
  its argument checks and bookkeeping for one controller's means, A step sizes and one start
  (iLQR's line search, an open-loop replay) on prepared compiled rollouts. Safe: the test
  admits only that case (types compared exactly), which the compiled path computes as the
  general path does.

``tests/test_sampling.py`` checks the line-search path against the general one, and
``tests/test_lq.py`` the records built here against the checked constructors.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

__all__ = ["is_line_search", "line_search_args", "no_defect", "no_second_order",
           "time_indices", "unchecked"]

_DEFAULTS: dict[type, tuple[dict[str, Any], int]] = {}


def unchecked(cls: type, fields: dict[str, Any]) -> Any:
    """An instance of the dataclass ``cls`` with ``fields`` (name -> value) set, without
    running its ``__init__`` / ``__post_init__`` (so without their checks); fields not given
    take their defaults. Frozen dataclasses work too: the fields go into the instance dict, as
    ``dataclasses`` itself sets them. ``TypeError`` when a field without a default is missing
    or a name is not a field (the one check kept: it costs a length comparison)."""
    entry = _DEFAULTS.get(cls)
    if entry is None:
        fs = dataclasses.fields(cls)
        entry = _DEFAULTS[cls] = (
            {f.name: f.default for f in fs if f.default is not dataclasses.MISSING}, len(fs))
    self = object.__new__(cls)
    d = self.__dict__
    d.update(entry[0])
    d.update(fields)
    if len(d) != entry[1]:
        names = {f.name for f in dataclasses.fields(cls)}
        raise TypeError(f"{cls.__name__}: missing fields {sorted(names - set(d))}, unknown "
                        f"fields {sorted(set(d) - names)}")
    return self


_ARANGE = np.arange(0)


def time_indices(T: int) -> np.ndarray:
    """``np.arange(T)`` (int64, read-only), one shared array grown as needed."""
    global _ARANGE
    if _ARANGE.shape[0] < T:
        _ARANGE = np.arange(max(T, 2 * _ARANGE.shape[0]))
        _ARANGE.setflags(write=False)
    return _ARANGE[:T]


_EMPTY: dict[tuple, Any] = {}


def no_second_order(n: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero-size ``fxx`` (0, n, n, n), ``fuu`` (0, n, m, m), ``fux`` (0, n, m, n): what the
    compiled backward pass takes when there are no DDP terms."""
    key = ("second_order", n, m)
    if key not in _EMPTY:
        _EMPTY[key] = (np.zeros((0, n, n, n)), np.zeros((0, n, m, m)), np.zeros((0, n, m, n)))
    return _EMPTY[key]


def no_defect(n: int) -> np.ndarray:
    """A zero-size defect ``fc`` (0, n): what the compiled backward pass takes without one."""
    key = ("defect", n)
    if key not in _EMPTY:
        _EMPTY[key] = np.zeros((0, n))
    return _EMPTY[key]


def is_line_search(rollouts_cls: type, controller_cls: type, native: Any, policy: Any, x0: Any,
                   alphas: Any, noise: Any, n_samples: int, cost: bool, step_costs: bool
                   ) -> bool:
    """Whether a :func:`gpslab.sampling.sample` call is the case that
    :meth:`gpslab.sampling.NativeRollouts.line_search` computes: prepared compiled rollouts
    (exactly ``rollouts_cls``), one ``controller_cls`` (exactly: a subclass might act
    otherwise), step sizes as an array, one start state, one sample, total costs
    only (``noise is False``: the controllers' means, whatever their covariance)."""
    return (type(native) is rollouts_cls and type(alphas) is np.ndarray and cost
            and noise is False and n_samples == 1 and not step_costs
            and type(policy) is controller_cls and np.ndim(x0) == 1)


_ZERO_INT = np.zeros(0, dtype=np.int64)
_NO_NOISE: dict[tuple[int, int], np.ndarray] = {}


def line_search_args(x0: np.ndarray, K: np.ndarray, k: np.ndarray, x_ref: np.ndarray,
                     u_ref: np.ndarray, alphas: np.ndarray) -> tuple:
    """The arguments of :meth:`gpslab.sampling.NativeRollouts.run` for one controller (K, k,
    x_ref, u_ref), one start x0 (n,) and A step sizes ``alphas`` (A,): one shared start, every
    row on controller 0, no noise (the zero-size noise array of the kernels)."""
    global _ZERO_INT
    A = alphas.shape[0]
    if _ZERO_INT.shape[0] < A:
        _ZERO_INT = np.zeros(max(A, 2 * _ZERO_INT.shape[0]), dtype=np.int64)
    no_noise = _NO_NOISE.get(u_ref.shape)
    if no_noise is None:
        no_noise = _NO_NOISE[u_ref.shape] = np.zeros((0,) + u_ref.shape)
    return (x0[None], _ZERO_INT[:A], x_ref[None], u_ref[None], k[None], alphas, K[None],
            no_noise)
