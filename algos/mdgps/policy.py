"""The global policy of MDGPS and its S-step: a PyTorch MLP fitted to the local controllers.

The policy is ``pi_theta(u | o) = N(mu_theta(o), diag(var))``: an MLP ``mu_theta`` on normalised
observations ``z = (o - obs_mean) / obs_std``, in simulator control units, with a
state-independent diagonal variance ``var``. The network acts on the env's *observation* ``o``;
the local controllers act on the full simulator state ``x`` (the algorithm pairs them: at each
sampled state it hands this module the observation there and the controller's action mean and
precision).

=====================================================  ============================================
What                                                   Where
=====================================================  ============================================
S-step (thesis Algorithm 3 line 5; Montgomery &        :meth:`GaussianMLPPolicy.fit`
Levine 2016): ``min_theta sum_{i,t} E_{p_i}[KL(pi_theta
|| p_i)]``; for Gaussians its mean part is the
precision-weighted regression
``(1/N) sum_n w_n (mu(o_n) - u_n)' P_n (mu(o_n) - u_n)``
the weighted loss itself                               :func:`weighted_quadratic_loss`
its covariance part: the best *diagonal* covariance    :func:`policy_variance`
``var_j = 1 / (mean_n P_n)_jj``
linearisation input ``d mu / d o`` (for K, k of the    :meth:`GaussianMLPPolicy.jacobian`
policy about the samples)
=====================================================  ============================================

Choices (all documented where they act):

- **dtype**: float64 everywhere (parameters, normalisation, inputs, outputs). The networks are
  small, so the cost over float32 is small, and the jacobian agrees with finite differences and
  files round-trip exactly.
- **Regulariser**: ``(weight_decay / 2) sum_l ||W_l||_F^2`` on the weight matrices (not the
  biases) in normalised-observation coordinates: coupled L2, i.e. torch's
  ``Adam(weight_decay=...)`` (``grad += weight_decay * W``) on the weights' parameter group, not
  AdamW's decoupled decay. The fitted minimiser therefore is a ridge regression for
  ``hidden=()``, which the tests check against numpy.
- **Observation normalisation** (``obs_mean``, ``obs_std``, population std) is computed on the
  first fit and kept afterwards, so a warm-started network sees its inputs in the same
  coordinates. ``fit(..., renormalize=True)`` recomputes it and rewrites the first layer so that
  the network's function is unchanged by the switch. Dimensions that are constant in the data
  (std <= 1e-8 (1 + |mean|)) get std 1: they enter as an offset, never amplified.
- **Minibatches**: epochs of a random permutation (every point once per epoch; the last,
  incomplete batch of an epoch is dropped); a new Adam optimiser per fit; weights warm-start.
- **Randomness**: only through ``seed`` arguments (a local ``numpy.random.Generator`` feeding a
  ``torch.Generator``); the global numpy and torch RNG states are never read or written.
  ``fit(seed=None)`` draws its seed from the policy's own generator (seeded at construction), so
  a whole run is reproducible from the constructor's seed.
- **Threads**: torch's global thread count is never changed at import. Each call of a policy
  (fit, act, mean, sample, jacobian) runs with ``policy.threads`` intra-op threads (default 1)
  and restores torch's setting afterwards; ``threads=None`` leaves torch's setting alone. One
  thread, because a batch of 25 through a 64-wide MLP has nothing to parallelise, and on a busy
  2-core machine (e.g. ``pytest -n 2``) 2 threads measured 5-25x slower for a fit and 20x slower
  for ``act`` on 1350 observations.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from gpslab.algos.mdgps.policy_utils import (  # re-exported: ACTIVATIONS and the two functions
    ACTIVATIONS,
    NUMPY_ACTIVATIONS,
    _check_activation,
    _check_hidden,
    _check_int,
    _check_limits,
    _check_seed,
    _limits_from_json,
    _limits_to_json,
    adam_fit,
    mlp_mean,
    policy_variance,
    weighted_quadratic_loss,
)
from gpslab.validation import as_array, check_positive, check_psd

__all__ = ["ACTIVATIONS", "GaussianMLPPolicy", "policy_variance", "weighted_quadratic_loss"]


_DTYPE = torch.float64
_NP_DTYPE = np.dtype(np.float64)
_CONFIG_KEYS = {"obs_dim", "act_dim", "hidden", "activation", "action_low", "action_high", "dtype",
                "normalized"}




class _Net(nn.Module):
    """``mu(o) = body((o - obs_mean) / obs_std)``; float64."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], activation: str,
                 gen: torch.Generator):
        super().__init__()
        sizes = [obs_dim, *hidden, act_dim]
        layers: list[nn.Module] = []
        for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            # skip_init: nn.Linear's own initialisation would draw from torch's global RNG
            lin = nn.utils.skip_init(nn.Linear, fan_in, fan_out, dtype=_DTYPE)
            bound = 1.0 / math.sqrt(fan_in)  # torch's default range, drawn from our generator
            with torch.no_grad():
                lin.weight.uniform_(-bound, bound, generator=gen)
                lin.bias.uniform_(-bound, bound, generator=gen)
            layers.append(lin)
            if i < len(sizes) - 2:
                layers.append(ACTIVATIONS[activation]())
        self.body = nn.Sequential(*layers)
        self.register_buffer("obs_mean", torch.zeros(obs_dim, dtype=_DTYPE))
        self.register_buffer("obs_std", torch.ones(obs_dim, dtype=_DTYPE))

    def linears(self) -> list[nn.Linear]:
        return [m for m in self.body if isinstance(m, nn.Linear)]

    def forward(self, o: torch.Tensor) -> torch.Tensor:
        return self.body((o - self.obs_mean) / self.obs_std)


@contextlib.contextmanager
def _torch_threads(n: int | None):
    """Run the block with ``n`` torch intra-op threads (None: as set), then restore."""
    previous = torch.get_num_threads()
    if n is None or n == previous:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _torch_generator(rng: np.random.Generator) -> torch.Generator:
    return torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))


class GaussianMLPPolicy:
    """``pi(u | o) = N(mu_theta(o), diag(var))``: an MLP on normalised observations; u in
    simulator control units.

    Parameters
    ----------
    obs_dim, act_dim:
        Observation size (the env's observation) and control size m.
    hidden:
        Hidden-layer widths; ``()`` gives a linear (affine) policy.
    activation:
        Hidden nonlinearity, a key of :data:`ACTIVATIONS`.
    seed:
        Seeds the initial weights and the minibatch order of fits called without a seed.
    action_low, action_high:
        Optional (act_dim,) control limits (or scalars); used only to clip what :meth:`act` and
        :meth:`sample` return. The fit, :meth:`mean` and :meth:`jacobian` are unclipped.
    threads:
        torch intra-op threads for this policy's calls (set per call, then restored); None
        leaves torch's global setting. A runtime setting: not part of :meth:`config`.

    Attributes
    ----------
    var: (m,) policy variance, control units^2; ones until the first fit.
    normalized: whether the observation normalisation has been computed (by a fit).
    threads: as the parameter; may be reassigned.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> o = rng.normal(size=(200, 3)); u = o @ np.array([[1.0], [-2.0], [0.5]])
    >>> pi = GaussianMLPPolicy(3, 1, hidden=(), seed=0)
    >>> info = pi.fit(o, u, np.ones((200, 1, 1)), iterations=3000, batch_size=200, lr=1e-2,
    ...               weight_decay=0.0, seed=0)
    >>> bool(np.allclose(pi.act(o[:3]), u[:3], atol=1e-3)), pi.var
    (True, array([1.]))
    """

    def __init__(self, obs_dim: int, act_dim: int, *, hidden: Sequence[int] = (64, 64),
                 activation: str = "relu", seed: int | None = None, action_low=None,
                 action_high=None, threads: int | None = 1):
        self.obs_dim = _check_int("obs_dim", obs_dim, minimum=1)
        self.act_dim = _check_int("act_dim", act_dim, minimum=1)
        self.hidden = _check_hidden(hidden)
        self.activation = _check_activation(activation)
        self.action_low, self.action_high = _check_limits(action_low, action_high, self.act_dim)
        self.threads = None if threads is None else _check_int("threads", threads, minimum=1)
        self._rng = np.random.default_rng(_check_seed("seed", seed))
        self._net = _Net(self.obs_dim, self.act_dim, self.hidden, self.activation,
                         _torch_generator(self._rng))
        self.var = np.ones(self.act_dim)
        self.normalized = False

    def __repr__(self) -> str:
        return (f"GaussianMLPPolicy(obs_dim={self.obs_dim}, act_dim={self.act_dim}, "
                f"hidden={self.hidden}, activation={self.activation!r})")

    @property
    def obs_mean(self) -> np.ndarray:
        """(obs_dim,) observation offset of the normalisation (observation units); a copy."""
        return self._net.obs_mean.numpy().copy()

    @property
    def obs_std(self) -> np.ndarray:
        """(obs_dim,) observation scale of the normalisation (observation units); a copy."""
        return self._net.obs_std.numpy().copy()

    # -- S-step ----------------------------------------------------------------------------------
    def fit(self, obs: np.ndarray, u_target: np.ndarray, precision: np.ndarray, *,
            iterations: int = 2000, batch_size: int = 25, lr: float = 1e-3,
            weight_decay: float = 5e-3, seed: int | None = None,
            weights: np.ndarray | None = None, renormalize: bool = False,
            threads: int | None = None, holdout: float = 0.0, patience: int = 3,
            check_every: int = 50) -> dict[str, Any]:
        """Precision-weighted regression of the mean onto the controllers (the S-step).

        Minimises, by minibatch Adam from the current weights,
        ``(1/N) sum_n w_n (mu(o_n) - u_n)' P_n (mu(o_n) - u_n) + (weight_decay/2) sum_l ||W_l||^2``
        (weights W_l of every layer, biases not decayed, in normalised-observation coordinates),
        then sets ``var = 1 / diag(mean_n P_n)`` (:func:`policy_variance`; weighted mean when
        ``weights`` is given).

        Parameters
        ----------
        obs: (N, obs_dim) observations at the sampled states.
        u_target: (N, m) the local controllers' action means there (control units).
        precision: (N, m, m) the controllers' inverse covariances (1 / control units^2),
            symmetric positive semi-definite.
        iterations: Adam steps (>= 0; 0 only updates normalisation and ``var``).
        batch_size: points per step (>= 1; capped at N).
        lr: Adam step size (> 0). weight_decay: L2 factor (>= 0), as torch's Adam defines it.
        seed: minibatch order; None draws one from the policy's own generator.
        weights: (N,) sample weights >= 0, not all zero (None: ones).
        renormalize: recompute the observation normalisation from ``obs`` even when it exists
            (the first layer is rewritten so that the network's function is unchanged).
        threads: torch intra-op threads for this fit (restored afterwards); None: the
            policy's ``threads``.
        holdout: fraction in [0, 0.5) of the points (drawn from the fit's seed) kept out of
            the minibatches to stop early: from ``iterations // 4`` steps on, every
            ``check_every`` steps their loss is measured, and the fit stops once it has not
            improved on its best by 0.1 % for ``patience`` checks in a row, returning to the
            weights of that best check. 0 (the default): exactly ``iterations`` steps on all
            points. ``iterations`` stays the cap.

        Returns
        -------
        dict with ``loss`` (final full-data weighted loss, the data term without the weight
        penalty), ``loss_initial``, ``loss_history`` (full-data loss at ``history_iterations``,
        about 20 points from 0 to ``iterations``), ``iterations``, ``batch_size`` (effective),
        ``n_samples``, ``wall_s``; with ``holdout``: ``steps`` (those taken),
        ``holdout_loss`` (the best check's).

        Raises ``ValueError`` naming the argument on bad input (before anything changes) and
        ``FloatingPointError`` when the loss becomes non-finite (the policy is then restored).
        """
        obs = as_array("obs", obs, ndim=2)
        N = obs.shape[0]
        if N < 1:
            raise ValueError("obs must hold at least one observation, got shape (0, ...)")
        if obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (N, {self.obs_dim}), got {obs.shape}")
        m = self.act_dim
        u_target = as_array("u_target", u_target, shape=(N, m))
        precision = as_array("precision", precision, shape=(N, m, m))
        precision = check_psd("precision", precision)
        precision = 0.5 * (precision + np.swapaxes(precision, -1, -2))
        if weights is not None:
            weights = as_array("weights", weights, shape=(N,))
            if np.any(weights < 0) or not np.sum(weights) > 0:
                raise ValueError("weights must be >= 0 and not all zero")
        iterations = _check_int("iterations", iterations, minimum=0)
        batch_size = _check_int("batch_size", batch_size, minimum=1)
        lr = check_positive("lr", lr)
        weight_decay = check_positive("weight_decay", weight_decay, allow_zero=True)
        seed = _check_seed("seed", seed)
        threads = self.threads if threads is None else _check_int("threads", threads, minimum=1)
        if not isinstance(renormalize, (bool, np.bool_)):
            raise ValueError(f"renormalize must be a bool, got {renormalize!r}")
        if isinstance(holdout, (bool, np.bool_)) or \
                not isinstance(holdout, (int, float, np.integer, np.floating)) or \
                not 0.0 <= holdout < 0.5:
            raise ValueError(f"holdout must be in [0, 0.5), got {holdout!r}")
        patience = _check_int("patience", patience, minimum=1)
        check_every = _check_int("check_every", check_every, minimum=1)
        var = policy_variance(precision, weights)  # before any change: raises on zero precision

        start = time.perf_counter()
        rng = self._rng if seed is None else np.random.default_rng(seed)
        gen = _torch_generator(rng)
        saved = ({k: v.clone() for k, v in self._net.state_dict().items()}, self.normalized)
        try:
            with _torch_threads(threads):
                if not self.normalized or renormalize:
                    self._set_normalisation(obs, preserve=self.normalized)
                stop = None
                n_out = int(holdout * N)
                if n_out > 0:
                    order = torch.randperm(N, generator=gen).numpy()
                    stop = (order[:n_out], patience, check_every)
                Z = (torch.from_numpy(np.ascontiguousarray(obs)) - self._net.obs_mean) \
                    / self._net.obs_std  # normalised once, as _Net.forward does
                wP = precision if weights is None else weights[:, None, None] * precision
                info = adam_fit(self._net, Z, u_target, wP, iterations,
                                min(batch_size, N - n_out), lr, weight_decay, gen, stop)
        except FloatingPointError:
            self._net.load_state_dict(saved[0])  # a diverged fit leaves the policy as it was
            self.normalized = saved[1]
            raise
        self.var = var
        info.update(iterations=iterations, batch_size=min(batch_size, N - n_out), n_samples=N,
                    wall_s=time.perf_counter() - start)
        return info

    def _set_normalisation(self, obs: np.ndarray, *, preserve: bool) -> None:
        mean = obs.mean(axis=0)
        std = obs.std(axis=0)
        std = np.where(std > 1e-8 * (1.0 + np.abs(mean)), std, 1.0)
        net = self._net
        new_mean, new_std = torch.from_numpy(mean), torch.from_numpy(std)
        with torch.no_grad():
            if preserve:
                # W z_old + b with z_old = (s1 z_new + m1 - m0) / s0
                first = net.linears()[0]
                b_shift = first.weight @ ((new_mean - net.obs_mean) / net.obs_std)
                first.weight.mul_((new_std / net.obs_std).unsqueeze(0))
                first.bias.add_(b_shift)
            net.obs_mean.copy_(new_mean)
            net.obs_std.copy_(new_std)
        self.normalized = True

    # -- acting ----------------------------------------------------------------------------------
    def _rows(self, name: str, obs) -> tuple[torch.Tensor, bool]:
        a = as_array(name, obs)
        single = a.ndim == 1
        if a.ndim not in (1, 2) or a.shape[-1] != self.obs_dim:
            raise ValueError(f"{name} must have shape ({self.obs_dim},) or (B, {self.obs_dim}), "
                             f"got {a.shape}")
        return torch.from_numpy(np.ascontiguousarray(a.reshape(-1, self.obs_dim))), single

    def mean(self, obs: np.ndarray) -> np.ndarray:
        """Unclipped mean ``mu(o)``: (B, m) for obs (B, obs_dim), (m,) for (obs_dim,); float64,
        control units (the quantity the fit and :meth:`jacobian` refer to)."""
        o, single = self._rows("obs", obs)
        with torch.no_grad(), _torch_threads(self.threads):
            mu = self._net(o).numpy()
        return mu[0] if single else mu

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Mean actions, clipped to the limits if any: (B, m) for obs (B, obs_dim), (m,) for
        (obs_dim,); numpy float64, control units."""
        return np.clip(self.mean(obs), self.action_low, self.action_high)

    def inference(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`act` for acting (``predict``): numpy views of the same weights
        (:func:`~gpslab.algos.mdgps.policy_utils.mlp_mean`; equal to :meth:`act` to rounding,
        tested), torch's path for activations numpy lacks here. Shapes as :meth:`act`."""
        if self.activation not in NUMPY_ACTIVATIONS:
            return self.act(obs)
        a = as_array("obs", obs)
        if a.ndim not in (1, 2) or a.shape[-1] != self.obs_dim:
            raise ValueError(f"obs must have shape ({self.obs_dim},) or (B, {self.obs_dim}), "
                             f"got {a.shape}")
        if getattr(self, "_views", None) is None:
            # .numpy() views share the tensors' memory, which fits and loads update in place
            net = self._net
            self._views = ([(lin.weight.detach().numpy(), lin.bias.detach().numpy())
                            for lin in net.linears()], net.obs_mean.numpy(), net.obs_std.numpy())
        layers, mean, std = self._views
        mu = mlp_mean(layers, self.activation, mean, std, a.reshape(-1, self.obs_dim))
        mu = np.clip(mu, self.action_low, self.action_high)
        return mu[0] if a.ndim == 1 else mu

    def sample(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Draw ``u = mu(o) + sqrt(var) * eps``, ``eps ~ N(0, I)`` from ``rng``, clipped to the
        limits if any (the control a bounded actuator applies). Shapes as :meth:`act`."""
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        mu = self.mean(obs)
        u = mu + np.sqrt(self.var) * rng.standard_normal(mu.shape)
        return np.clip(u, self.action_low, self.action_high)

    def jacobian(self, obs: np.ndarray) -> np.ndarray:
        """``d mu / d o`` of the unclipped mean, by torch autograd (batched with ``torch.func``):
        (B, m, obs_dim) for obs (B, obs_dim), (m, obs_dim) for (obs_dim,); control units per
        observation unit (the normalisation is included)."""
        o, single = self._rows("obs", obs)
        with _torch_threads(self.threads):
            J = torch.func.vmap(torch.func.jacrev(self._net))(o).detach().numpy()
        return J[0] if single else J

    # -- files -----------------------------------------------------------------------------------
    def _expected_shapes(self, prefix: str) -> dict[str, tuple[int, ...]]:
        shapes: dict[str, tuple[int, ...]] = {}
        sizes = [self.obs_dim, *self.hidden, self.act_dim]
        for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            shapes[f"{prefix}layers.{i}.weight"] = (fan_out, fan_in)
            shapes[f"{prefix}layers.{i}.bias"] = (fan_out,)
        shapes[f"{prefix}obs_mean"] = (self.obs_dim,)
        shapes[f"{prefix}obs_std"] = (self.obs_dim,)
        shapes[f"{prefix}var"] = (self.act_dim,)
        return shapes

    def to_arrays(self, prefix: str = "policy.") -> dict[str, np.ndarray]:
        """The numeric state as float64 arrays (copies): ``{prefix}layers.{i}.weight``
        (out, in), ``{prefix}layers.{i}.bias`` (out,), ``{prefix}obs_mean`` / ``obs_std``
        (obs_dim,), ``{prefix}var`` (m,). With :meth:`config`, all :meth:`from_arrays` needs."""
        out: dict[str, np.ndarray] = {}
        for i, lin in enumerate(self._net.linears()):
            out[f"{prefix}layers.{i}.weight"] = lin.weight.detach().numpy().copy()
            out[f"{prefix}layers.{i}.bias"] = lin.bias.detach().numpy().copy()
        out[f"{prefix}obs_mean"] = self.obs_mean
        out[f"{prefix}obs_std"] = self.obs_std
        out[f"{prefix}var"] = np.array(self.var, dtype=_NP_DTYPE)
        return out

    def config(self) -> dict[str, Any]:
        """JSON-serialisable structure: obs_dim, act_dim, hidden, activation, action_low /
        action_high (None, or lists with None for an unbounded entry), dtype, normalized."""
        return {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "hidden": list(self.hidden),
                "activation": self.activation,
                "action_low": _limits_to_json(self.action_low),
                "action_high": _limits_to_json(self.action_high),
                "dtype": _NP_DTYPE.name, "normalized": bool(self.normalized)}

    @classmethod
    def from_arrays(cls, config: dict[str, Any], arrays: dict[str, np.ndarray],
                    prefix: str = "policy.") -> GaussianMLPPolicy:
        """Inverse of :meth:`config` + :meth:`to_arrays`.

        Checks the config (keys, types, dtype ``float64``) and every tensor under ``prefix``:
        present, dtype float64, shape implied by the config, finite, ``obs_std`` and ``var``
        > 0, and no unexpected tensor under ``prefix`` (tensors with other prefixes are
        ignored: a file may hold other objects). Raises ``ValueError`` naming the config key or
        the tensor otherwise, so a tampered file does not load.
        """
        if not isinstance(config, dict):
            raise ValueError(f"config must be a dict, got {type(config).__name__}")
        missing = sorted({"obs_dim", "act_dim", "hidden", "activation"} - set(config))
        if missing:
            raise ValueError(f"config lacks {missing}")
        unknown = sorted(set(config) - _CONFIG_KEYS)
        if unknown:
            raise ValueError(f"config has unknown keys {unknown}")
        if config.get("dtype", _NP_DTYPE.name) != _NP_DTYPE.name:
            raise ValueError(f"config['dtype'] must be {_NP_DTYPE.name!r}, got {config['dtype']!r}")
        normalized = config.get("normalized", True)
        if not isinstance(normalized, bool):
            raise ValueError(f"config['normalized'] must be a bool, got {normalized!r}")
        _check_int("config['obs_dim']", config["obs_dim"], minimum=1)
        act_dim = _check_int("config['act_dim']", config["act_dim"], minimum=1)
        hidden = config["hidden"]
        if not isinstance(hidden, list):
            raise ValueError(f"config['hidden'] must be a list of widths, got {hidden!r}")
        policy = cls(config["obs_dim"], act_dim, hidden=hidden,
                     activation=config["activation"], seed=0,
                     action_low=_limits_from_json("action_low", config.get("action_low"),
                                                  act_dim, -np.inf),
                     action_high=_limits_from_json("action_high", config.get("action_high"),
                                                   act_dim, np.inf))
        shapes = policy._expected_shapes(prefix)
        extra = sorted(k for k in arrays if k.startswith(prefix) and k not in shapes)
        if extra:
            raise ValueError(f"unexpected tensor(s) {extra} for a policy of config {config}")
        checked: dict[str, np.ndarray] = {}
        for name, shape in shapes.items():
            if name not in arrays:
                raise ValueError(f"missing tensor {name!r}")
            a = arrays[name]
            if not isinstance(a, np.ndarray):
                raise ValueError(f"tensor {name!r} must be a numpy array, got {type(a).__name__}")
            if a.dtype != _NP_DTYPE:
                raise ValueError(f"tensor {name!r} has dtype {a.dtype}, expected {_NP_DTYPE}")
            if a.shape != shape:
                raise ValueError(f"tensor {name!r} has shape {a.shape}, expected {shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"tensor {name!r} contains non-finite entries")
            checked[name] = np.array(a, dtype=_NP_DTYPE)  # a private, writable copy
        for key in ("obs_std", "var"):
            if np.any(checked[prefix + key] <= 0):
                raise ValueError(f"tensor {prefix + key!r} must be > 0")
        with torch.no_grad():
            for i, lin in enumerate(policy._net.linears()):
                lin.weight.copy_(torch.from_numpy(checked[f"{prefix}layers.{i}.weight"]))
                lin.bias.copy_(torch.from_numpy(checked[f"{prefix}layers.{i}.bias"]))
            policy._net.obs_mean.copy_(torch.from_numpy(checked[prefix + "obs_mean"]))
            policy._net.obs_std.copy_(torch.from_numpy(checked[prefix + "obs_std"]))
        policy.var = checked[prefix + "var"]
        policy.normalized = normalized
        return policy
