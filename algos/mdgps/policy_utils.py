"""Pieces of the S-step policy that are plain functions: the precision-weighted loss, the
policy variance of MDGPS, and the argument checks and JSON forms of the policy's settings
(used by :mod:`gpslab.algos.mdgps.policy`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

#: name -> torch module class of the hidden-layer nonlinearity
ACTIVATIONS: dict[str, type[nn.Module]] = {
    "relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "softplus": nn.Softplus, "silu": nn.SiLU,
    "gelu": nn.GELU,
}

# -- math kernels --------------------------------------------------------------------------------
def weighted_quadratic_loss(mu: torch.Tensor, u: torch.Tensor, wP: torch.Tensor) -> torch.Tensor:
    """``mean_n (mu_n - u_n)' wP_n (mu_n - u_n)``: the S-step's data term.

    mu, u: (B, m) policy means and targets (control units); wP: (B, m, m) the targets'
    precisions already multiplied by the sample weights (1 / control units^2). Returns a scalar.
    """
    d = mu - u
    return (torch.matmul(wP, d.unsqueeze(-1)).squeeze(-1) * d).sum(-1).mean()


def policy_variance(precision: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """The policy variance MDGPS uses: ``var = 1 / diag(mean_n P_n)``, shape (m,).

    It minimises ``mean_n KL(N(mu, diag(var)) || N(mu_n, P_n^-1))`` over diagonal covariances
    (the term ``tr(Pbar S) - log det S`` with ``Pbar = mean_n P_n``). ``precision`` (N, m, m) in
    1 / control units^2, trusted (checked by the caller); ``weights`` (N,) >= 0 make it the
    weighted mean ``sum w_n P_n / sum w_n`` (None: the plain mean, computed as ``np.mean``).
    Raises ``ValueError`` naming ``precision`` when an action dimension has zero mean precision.
    """
    Pbar = np.mean(precision, axis=0) if weights is None else np.average(precision, axis=0,
                                                                          weights=weights)
    diag = np.diagonal(Pbar).copy()
    if np.any(diag <= 0.0):
        raise ValueError(f"precision has zero mean precision on action dimension(s) "
                         f"{np.flatnonzero(diag <= 0.0).tolist()}: the policy variance would be "
                         "infinite")
    return 1.0 / diag


def mlp_mean(layers: Sequence[tuple[np.ndarray, np.ndarray]], activation: str,
             obs_mean: np.ndarray, obs_std: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """The policy network's forward pass in numpy: ``body((obs - obs_mean) / obs_std)`` with
    ``layers`` [(W (out, in), b (out,)), ...] and ``activation`` between them (a key of
    :data:`NUMPY_ACTIVATIONS`); obs (B, obs_dim) -> (B, m). The same operations as the torch
    module, without its per-call overhead (tens of microseconds against a few for one row)."""
    z = (obs - obs_mean) / obs_std
    act = NUMPY_ACTIVATIONS[activation]
    for i, (W, b) in enumerate(layers):
        z = z @ W.T + b
        if i < len(layers) - 1:
            z = act(z)
    return z


#: the activations :func:`mlp_mean` has (the others run through torch)
NUMPY_ACTIVATIONS = {"relu": lambda z: np.maximum(z, 0.0), "tanh": np.tanh}


def _adam(net, lr: float, weight_decay: float) -> torch.optim.Adam:
    """Adam with coupled L2 (grad += weight_decay W) on the weight matrices only."""
    groups = [{"params": [lin.weight for lin in net.linears()], "weight_decay": weight_decay},
              {"params": [lin.bias for lin in net.linears()], "weight_decay": 0.0}]
    try:  # the fused CPU kernel (torch >= 2.4) halves the optimiser's share of a step
        return torch.optim.Adam(groups, lr=lr, fused=True)
    except (RuntimeError, ValueError, TypeError):
        return torch.optim.Adam(groups, lr=lr)


def adam_fit(net, Z: torch.Tensor, u_target: np.ndarray, wP: np.ndarray, iterations: int,
             B: int, lr: float, weight_decay: float, gen: torch.Generator, stop=None
             ) -> dict[str, Any]:
    """The S-step's minibatch Adam on ``net.body`` (normalised inputs Z (N, d), targets
    (N, m), weighted precisions wP (N, m, m)): epochs of a permutation drawn from ``gen``,
    about 20 full-data loss evaluations in the history. ``stop``: (held-out indices,
    patience, check_every) for early stopping (:meth:`GaussianMLPPolicy.fit`), or None."""
    U = torch.from_numpy(np.ascontiguousarray(u_target))
    wP = torch.from_numpy(np.ascontiguousarray(wP))
    checkpoints = sorted(set(np.linspace(0, iterations, _HISTORY_POINTS + 1).round()
                             .astype(int).tolist()))
    history: list[float] = []
    Zall, Uall, wPall = Z, U, wP  # the full-data loss of the history is over every point
    extra: dict[str, Any] = {}
    if stop is not None:
        out, patience, every = stop
        inside = np.setdiff1d(np.arange(Z.shape[0]), out)
        Zo, Uo, wPo = Z[out], U[out], wP[out]
        Z, U, wP = Z[inside], U[inside], wP[inside]
        best, since, best_state = math.inf, 0, None
        # no check in the first quarter: a fresh Adam's first steps move every weight by
        # about lr whatever its gradient, so a warm-started network's loss rises before it
        # falls, and stopping there would undo the fit
        warmup = iterations // 4
    N = Z.shape[0]

    def full_loss() -> float:
        with torch.no_grad():
            return float(weighted_quadratic_loss(net.body(Zall), Uall, wPall))

    with torch.enable_grad():
        opt = _adam(net, lr, weight_decay)
        pos = N  # forces a permutation on the first step
        for it in range(iterations + 1):
            if stop is not None and it >= warmup and (it % every == 0 or it == iterations):
                with torch.no_grad():
                    held = float(weighted_quadratic_loss(net.body(Zo), Uo, wPo))
                if not math.isfinite(held):
                    raise FloatingPointError(f"the S-step diverged: the held-out loss is {held} "
                                             f"at iteration {it} (lr={lr}); lower lr")
                if held < best * (1.0 - 1e-3):
                    best, since = held, 0
                    best_state = {k: v.clone() for k, v in net.state_dict().items()}
                else:
                    since += 1
                if since >= patience or it == iterations:
                    net.load_state_dict(best_state)
                    history.append(full_loss())
                    checkpoints = [c for c in checkpoints if c < it] + [it]
                    extra = {"steps": it, "holdout_loss": best}
                    break
            if it == checkpoints[len(history)]:
                history.append(full_loss())
                if not math.isfinite(history[-1]):
                    raise FloatingPointError(
                        f"the S-step diverged: the loss is {history[-1]} at iteration {it} "
                        f"(lr={lr}); lower lr")
            if it == iterations:
                break
            if pos + B > N:
                perm = torch.randperm(N, generator=gen)
                Zb, Ub, wPb = Z[perm], U[perm], wP[perm]
                pos = 0
            sl = slice(pos, pos + B)
            pos += B
            loss = weighted_quadratic_loss(net.body(Zb[sl]), Ub[sl], wPb[sl])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    return {"loss": history[-1], "loss_initial": history[0], "loss_history": history,
            "history_iterations": checkpoints, **extra}


#: full-data loss evaluations per fit (plus the initial one)
_HISTORY_POINTS = 20


# -- argument checks -----------------------------------------------------------------------------
def _check_int(name: str, value, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_seed(name: str, value) -> int | None:
    return None if value is None else _check_int(name, value, minimum=0)


def _check_hidden(hidden) -> tuple[int, ...]:
    if isinstance(hidden, (str, bytes)) or not isinstance(hidden, Sequence):
        raise ValueError(f"hidden must be a sequence of layer widths, got {hidden!r}")
    return tuple(_check_int(f"hidden[{i}]", h, minimum=1) for i, h in enumerate(hidden))


def _check_activation(activation) -> str:
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
    return activation


def _check_limits(low, high, m: int) -> tuple[np.ndarray, np.ndarray]:
    out = []
    for name, value, default in (("action_low", low, -np.inf), ("action_high", high, np.inf)):
        if value is None:
            out.append(np.full(m, default))
            continue
        a = np.asarray(value, dtype=float)
        if a.ndim == 0:
            a = np.full(m, float(a))
        if a.shape != (m,):
            raise ValueError(f"{name} must have shape ({m},), got {a.shape}")
        if np.any(np.isnan(a)):
            raise ValueError(f"{name} contains NaN")
        out.append(a.copy())
    if np.any(out[0] > out[1]):
        raise ValueError(f"action_low must be <= action_high, got {out[0]} and {out[1]}")
    return out[0], out[1]


def _limits_to_json(a: np.ndarray) -> list[float | None] | None:
    """Limits as JSON: None when unbounded everywhere, else a list with None for +-inf."""
    if not np.any(np.isfinite(a)):
        return None
    return [float(v) if np.isfinite(v) else None for v in a]


def _limits_from_json(name: str, value, m: int, default: float):
    if value is None:
        return None
    if not isinstance(value, list) or len(value) != m or not all(
            v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in value):
        raise ValueError(f"config[{name!r}] must be None or a list of {m} numbers/None, got "
                         f"{value!r}")
    return [default if v is None else float(v) for v in value]


# -- the network ---------------------------------------------------------------------------------
