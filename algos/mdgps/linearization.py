"""The global policy's linear-Gaussian approximation about a condition's samples: MDGPS's
reference ``p_bar`` for the C-step (Montgomery & Levine 2016 sec. 4).

The network enters as two callables, so that this stays a function of data: ``act`` (its mean
controls of a batch of inputs) and ``inputs`` (the network's inputs of states at time steps:
the env's observation, plus time when the network takes it).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gpslab.algos.mdgps.dynamics import fit_policy_linearization
from gpslab.algos.mdgps.prior import GMMPrior
from gpslab.lq import LinearGaussianController

__all__ = ["linearize_network"]

#: central-difference step of the Jacobian, relative to the state's size (at least 1)
_FD_STEP = 1e-4


def linearize_network(act: Callable[[np.ndarray], np.ndarray],
                      inputs: Callable[[np.ndarray, np.ndarray], np.ndarray], X: np.ndarray,
                      x_ref: np.ndarray, var: np.ndarray, *, method: str = "jacobian",
                      prior: GMMPrior | None = None) -> LinearGaussianController:
    """The network as ``u_t ~ N(u_ref_t + k_t + K_t (x - x_ref_t), cov_t)`` with ``u_ref = 0``.

    Parameters
    ----------
    act : ``obs (N, d_in) -> u (N, m)``, the network's mean controls (control units).
    inputs : ``(x (..., n), t) -> obs (..., d_in)``, t broadcast against x's leading shape.
    X : (S, T+1, n) the condition's usable samples, in the continuous chart.
    x_ref : (T+1, n) the reference the controller is about (the samples' mean).
    var : (m,) the network's own action variance (control units^2).
    method : ``"jacobian"``: the first-order expansion of the network's mean about ``x_ref_t``
        (central differences through the observation map; the network is ours, so this costs
        no simulator transition), with covariance ``var`` plus the residual of that linear
        model at the sampled states (the network's curvature over the samples' spread).
        ``"regression"``: cbfinn/gps's per-step linear regression of the network's outputs on
        the sampled states with the GMM policy ``prior`` (few samples per step make it noisy;
        kept for comparison).
    """
    T, m = x_ref.shape[0] - 1, var.shape[0]
    obs = inputs(X[:, :T], np.arange(T))
    U_pol = act(obs.reshape(-1, obs.shape[-1])).reshape(X.shape[0], T, m)
    if method == "jacobian":
        K, k, cov = _jacobian(act, inputs, X[:, :T], U_pol, x_ref[:T], var)
    else:
        # u ~ K x + k_abs in the continuous chart, i.e. u = K (x - x_ref) + (K x_ref + k_abs)
        K, k_abs, cov = fit_policy_linearization(X[:, :T], U_pol, var, prior=prior)
        k = k_abs + np.einsum("tmn,tn->tm", K, x_ref[:T])
    return LinearGaussianController(K, k, x_ref, np.zeros((T, m)), cov)


def _jacobian(act, inputs, X: np.ndarray, U_pol: np.ndarray, x: np.ndarray, var: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K (T, m, n), k (T, m), cov (T, m, m) of the expansion about x (T, n), from the samples
    X (S, T, n) and the network's controls there U_pol (S, T, m)."""
    T, n = x.shape
    m = U_pol.shape[-1]
    h = _FD_STEP * np.maximum(1.0, np.abs(x))  # (T, n)
    pts = np.concatenate([x[:, None] + np.eye(n)[None] * h[:, :, None],
                          x[:, None] - np.eye(n)[None] * h[:, :, None], x[:, None]], axis=1)
    obs = inputs(pts, np.arange(T)[:, None])
    out = act(obs.reshape(-1, obs.shape[-1])).reshape(T, 2 * n + 1, m)
    K = np.swapaxes((out[:, :n] - out[:, n:2 * n]) / (2 * h[:, :, None]), 1, 2)
    k = out[:, 2 * n]
    res = U_pol - (k[None] + np.einsum("tmn,stn->stm", K, X - x[None]))
    cov = np.einsum("sti,stj->tij", res, res) / X.shape[0] + np.diag(var)
    return K, k, cov
