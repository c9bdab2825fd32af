"""The Gaussian-mixture prior of MDGPS's linear-Gaussian fits (Levine & Abbeel 2014, sec. 3.2;
thesis 4.2).

A per-time-step regression from the S samples of one iteration (S of 5-15 for a state of up to
~100 dimensions) is badly under-determined. Levine & Abbeel regularise it with a
normal-inverse-Wishart (NIW) prior built from a Gaussian mixture over *all* the tuples seen in
the last few iterations (every time step pooled): the components the current time step's
tuples fall in give the prior's mean and covariance, and the per-step fit combines them with
the data (:func:`gpslab.algos.mdgps.dynamics.fit_linear_gaussian`).

The same class serves the dynamics prior (rows ``[x_t, u_t, x_{t+1}]``) and the policy prior
(rows ``[x_t, u_pol_t]``); it knows only rows of a matrix.

Cost: EM on N points of d dimensions with K full-covariance components is O(N K d^2) per
iteration (about 1.5 s at N = 9000, d = 180, K = 20 on one core here: docs FACTS), so :meth:`GMMPrior.update`
warm-starts EM from the previous fit whenever K is unchanged (a few iterations then suffice)
and caps the iterations at ``max_iter``.
"""

from __future__ import annotations

import collections
import warnings

import numpy as np

from gpslab.validation import as_array, check_positive

__all__ = ["GMMPrior"]

_POOLS = None


def _limit_threads(threads: int | None):
    """Context that holds the BLAS and OpenMP pools (numpy, scipy, scikit-learn) at ``threads``
    (None: as they are). The matrices here are small (d <= a few hundred, batches of them):
    on the 2-core reference machine, busy (load average 4-6), two OpenBLAS threads ran these
    fits 4-15x slower than one (see the ``threads`` option of :class:`GMMPrior`)."""
    global _POOLS
    if threads is None:
        import contextlib

        return contextlib.nullcontext()
    if _POOLS is None:
        import sklearn.mixture  # noqa: F401  (loads its OpenMP runtime before the pools are listed)
        from threadpoolctl import ThreadpoolController

        _POOLS = ThreadpoolController()
    return _POOLS.limit(limits=threads)


def _check_int(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


class GMMPrior:
    """Normal-inverse-Wishart prior from a Gaussian mixture over data points (rows of a matrix),
    for linear-Gaussian regressions. Keeps the points of the last ``max_samples`` trajectories.

    Parameters
    ----------
    max_clusters : int >= 1
        Most mixture components K.
    min_samples_per_cluster : int >= 1
        Fewest kept points per component: K = max(1, min(max_clusters,
        floor(N_kept / min_samples_per_cluster))).
    max_samples : int >= 1
        Trajectories kept (the newest); older ones are dropped at :meth:`update`.
    strength : float > 0
        The prior's weight in pseudo-observations (Levine & Abbeel's m = n0 = 1 is strength 1):
        see :meth:`eval`.
    max_iter : int >= 1
        Cap on EM iterations of a fit from k-means (the first, or after K changed).
    warm_max_iter : int >= 1 or None
        Cap on EM iterations of a fit warm-started from the previous one (None: ``max_iter``).
        In high dimensions EM meets ``tol`` in 2-3 iterations; on small, dense data sets (the
        pendulum's 5-d tuples) it creeps on for 20-50 at ~6 ms each, which a prior does not
        need: the data change by a third to a half every iteration anyway.
    seed : int or None
        Seeds a ``numpy.random.Generator`` that draws the ``random_state`` of every
        scikit-learn fit (its k-means initialisation): the same seed and the same sequence of
        updates give the same prior. None: fresh OS entropy (not reproducible).
    reg_covar : float > 0
        Added to the diagonal of every component's covariance, relative to the kept points'
        variance per dimension (EM runs on standardised points, so the prior does not depend
        on the units of the state, and degenerate components, fewer points than dimensions,
        stay positive definite).
    tol : float > 0
        EM's convergence threshold on the change of the mean log-likelihood per point.
    threads : int >= 1 or None
        BLAS/OpenMP threads while fitting and evaluating (None: leave the pools as they are).
        Default 1: with K components of d <= a few hundred dimensions, one thread was 4-15x
        faster than two on the busy 2-core reference machine.

    Attributes (after the first :meth:`update`)
    ----------
    n_components : int, K of the current fit.
    n_iter : int, EM iterations of the last fit; converged : bool, whether it met ``tol``.
    warm_started : bool, whether the last fit started from the previous one.
    weights (K,), means (K, d), covariances (K, d, d) : the mixture, in the points' units.
    """

    def __init__(self, *, max_clusters: int = 20, min_samples_per_cluster: int = 20,
                 max_samples: int = 20, strength: float = 1.0, max_iter: int = 100,
                 seed: int | None = None, warm_max_iter: int | None = 10,
                 reg_covar: float = 1e-6, tol: float = 1e-3, threads: int | None = 1):
        self.max_clusters = _check_int("max_clusters", max_clusters, 1)
        self.min_samples_per_cluster = _check_int("min_samples_per_cluster",
                                                  min_samples_per_cluster, 1)
        self.max_samples = _check_int("max_samples", max_samples, 1)
        self.strength = check_positive("strength", strength)
        self.max_iter = _check_int("max_iter", max_iter, 1)
        self.warm_max_iter = (self.max_iter if warm_max_iter is None
                              else _check_int("warm_max_iter", warm_max_iter, 1))
        if seed is not None:
            seed = _check_int("seed", seed, 0)
        self.seed = seed
        self.reg_covar = check_positive("reg_covar", reg_covar)
        self.tol = check_positive("tol", tol)
        self.threads = None if threads is None else _check_int("threads", threads, 1)
        self._rng = np.random.default_rng(seed)
        self._trajectories: collections.deque[np.ndarray] = collections.deque(
            maxlen=self.max_samples)
        self._dim: int | None = None
        self._gmm = None          # sklearn GaussianMixture fitted on standardised points
        self._center = None       # (d,) standardisation: z = (p - center) / scale
        self._scale = None        # (d,)
        self.n_components = 0
        self.n_iter = 0
        self.converged = False
        self.warm_started = False
        self.weights = self.means = self.covariances = None

    # -- data ------------------------------------------------------------------------------------
    @property
    def dim(self) -> int | None:
        """d, the length of a point (None before the first update)."""
        return self._dim

    @property
    def n_trajectories(self) -> int:
        """Trajectories kept (at most ``max_samples``)."""
        return len(self._trajectories)

    @property
    def points(self) -> np.ndarray:
        """The kept points (N_kept, d), oldest trajectory first (a copy)."""
        if not self._trajectories:
            return np.zeros((0, self._dim or 0))
        return np.concatenate(list(self._trajectories), axis=0)

    @property
    def fitted(self) -> bool:
        """Whether a mixture has been fitted (:meth:`eval` works)."""
        return self._gmm is not None

    def update(self, points: np.ndarray, n_trajectories: int, *, replace: bool = False) -> None:
        """Add points and refit the mixture.

        Parameters
        ----------
        points : (N, d)
            Rows from ``n_trajectories`` trajectories of equal length T = N / n_trajectories,
            trajectory-major (rows ``[i T, (i + 1) T)`` are trajectory i), e.g.
            :func:`gpslab.algos.mdgps.dynamics.transition_tuples`. Finite.
        n_trajectories : int >= 1
        replace : bool
            Drop every kept point first (for a policy prior whose kept actions were
            re-evaluated under the current policy). Default False: append, then drop the
            oldest trajectories beyond ``max_samples``.

        The mixture has K = max(1, min(max_clusters, floor(N_kept / min_samples_per_cluster)))
        full-covariance components, fitted by scikit-learn's ``GaussianMixture`` (EM) on the kept
        points standardised per dimension; it starts from the previous fit when K and d are
        unchanged (at most ``warm_max_iter`` iterations), else from k-means with a
        ``random_state`` drawn from ``seed`` (at most ``max_iter``).
        """
        n_traj = _check_int("n_trajectories", n_trajectories, 1)
        pts = as_array("points", points, ndim=2, finite=False)
        N, d = pts.shape
        if N == 0 or N % n_traj:
            raise ValueError(f"points must hold n_trajectories = {n_traj} trajectories of equal "
                             f"length (N divisible by n_trajectories), got shape {pts.shape}")
        bad = ~np.isfinite(pts).all(axis=1)
        if bad.any():
            rows = np.flatnonzero(bad)
            raise ValueError(f"points has non-finite rows (NaN or inf), e.g. rows {rows[:5].tolist()} "
                             f"of trajectories {sorted(set((rows // (N // n_traj)).tolist()))[:5]}; "
                             f"drop the rollouts that diverged before updating the prior")
        if self._dim is not None and d != self._dim and not replace:
            raise ValueError(f"points must have d = {self._dim} columns like the kept points, got "
                             f"shape {pts.shape}")
        if replace:
            self._trajectories.clear()
        self._dim = d
        for traj in pts.reshape(n_traj, N // n_traj, d)[-self.max_samples:]:
            self._trajectories.append(traj.copy())
        self._fit()

    def _fit(self) -> None:
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.mixture import GaussianMixture

        data = self.points
        N, d = data.shape
        K = max(1, min(self.max_clusters, N // self.min_samples_per_cluster))
        center = data.mean(axis=0)
        scale = data.std(axis=0)
        # constant columns (e.g. every sample starts at the same x0) stay in their units
        scale[scale <= 1e-12 * np.maximum(1.0, np.abs(center))] = 1.0
        z = (data - center) / scale
        init = {}
        warm = self._gmm is not None and K == self.n_components and d == self.means.shape[1]
        if warm:
            # the previous mixture, moved into the new standardisation
            init = dict(weights_init=self.weights / self.weights.sum(),
                        means_init=(self.means - center) / scale,
                        precisions_init=self._precisions * np.outer(scale, scale))
        gmm = GaussianMixture(n_components=K, covariance_type="full", reg_covar=self.reg_covar,
                              tol=self.tol, max_iter=self.warm_max_iter if warm else self.max_iter,
                              random_state=int(self._rng.integers(2**31 - 1)), **init)
        with warnings.catch_warnings(), _limit_threads(self.threads):
            warnings.simplefilter("ignore", ConvergenceWarning)
            gmm.fit(z)
        s2 = np.outer(scale, scale)
        self._gmm, self._center, self._scale = gmm, center, scale
        self.n_components, self.n_iter = K, int(gmm.n_iter_)
        self.converged, self.warm_started = bool(gmm.converged_), warm
        self.weights = gmm.weights_.copy()
        self.means = center + scale * gmm.means_
        self.covariances = gmm.covariances_ * s2
        self._precisions = gmm.precisions_ / s2

    # -- the prior -------------------------------------------------------------------------------
    def eval(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        """NIW prior ``(mu0, Phi, m, n0)`` for a regression on these points.

        Parameters
        ----------
        points : (N, d), or (B, N, d) for B regressions at once (one per time step)
            The rows the regression will be fitted on, in the kept points' units. Finite.

        Returns
        -------
        mu0 : (d,) or (B, d)
            Mixture mean weighted by the points' mean responsibilities
            ``w_k = mean_i p(k | point_i)``: ``mu0 = sum_k w_k mu_k``.
        Phi : (d, d) or (B, d, d), symmetric positive definite
            ``n0 * Sigma0`` with ``Sigma0 = sum_k w_k (Sigma_k + (mu_k - mu0)(mu_k - mu0)^T)``,
            the covariance of that weighted mixture.
        m : float
            Pseudo-count of the prior mean: the NIW's mean is known as well as from m points.
        n0 : float
            Pseudo-count of the prior covariance: Phi counts as n0 points with covariance
            Sigma0. Levine & Abbeel set m = n0 = 1; here m = n0 = ``strength``.

        The fit then uses ``Sigma = (N S_hat + Phi + N m / (N + m) (mu_hat - mu0)(mu_hat -
        mu0)^T) / (N + n0)`` (see :func:`gpslab.algos.mdgps.dynamics.fit_linear_gaussian`).
        """
        if self._gmm is None:
            raise RuntimeError("GMMPrior.eval called before any update: no mixture to evaluate")
        pts = as_array("points", points, finite=False)
        if pts.ndim not in (2, 3) or pts.shape[-1] != self._dim or pts.shape[-2] == 0:
            raise ValueError(f"points must have shape (N, {self._dim}) or (B, N, {self._dim}) "
                             f"with N >= 1, got {pts.shape}")
        if not np.isfinite(pts).all():
            raise ValueError("points contains non-finite entries (NaN or inf)")
        single = pts.ndim == 2
        batch = pts[None] if single else pts
        B, N, d = batch.shape
        z = (batch.reshape(B * N, d) - self._center) / self._scale
        with _limit_threads(self.threads):
            w = self._gmm.predict_proba(z).reshape(B, N, -1).mean(axis=1)  # (B, K)
            K = w.shape[1]
            # in standardised units (means O(1): no cancellation), as matrix products
            mu = self._gmm.means_                                           # (K, d)
            mu0 = w @ mu                                                    # (B, d)
            diff = mu[None] - mu0[:, None]                                  # (B, K, d)
            sig0 = (w @ self._gmm.covariances_.reshape(K, d * d)).reshape(B, d, d)
            sig0 += np.swapaxes(diff * w[:, :, None], 1, 2) @ diff
        sig0 = 0.5 * (sig0 + np.swapaxes(sig0, 1, 2)) * np.outer(self._scale, self._scale)
        mu0 = self._center + self._scale * mu0
        n0 = m = self.strength
        phi = n0 * sig0
        if single:
            return mu0[0], phi[0], float(m), float(n0)
        return mu0, phi, float(m), float(n0)

    # -- checkpoints -----------------------------------------------------------------------------
    def state(self, prefix: str) -> tuple[dict[str, np.ndarray], dict]:
        """Everything a later :meth:`update` depends on, as arrays and JSON: the kept
        trajectories, the fitted mixture (its warm start) and the random stream."""
        arrays: dict[str, np.ndarray] = {}
        meta = {"rng": self._rng.bit_generator.state, "dim": self._dim,
                "n_components": self.n_components, "n_iter": self.n_iter,
                "converged": self.converged, "warm_started": self.warm_started,
                "fitted": self._gmm is not None}
        if self._trajectories:
            arrays[prefix + "trajectories"] = np.stack(list(self._trajectories))
        if self._gmm is not None:
            # the precisions are not stored: restore recomputes them from the covariances
            # exactly as scikit-learn's M-step does (same function, same input, same bits)
            g = self._gmm
            arrays.update({prefix + "gmm.weights": g.weights_, prefix + "gmm.means": g.means_,
                           prefix + "gmm.covariances": g.covariances_,
                           prefix + "center": self._center, prefix + "scale": self._scale})
        return arrays, meta

    def restore(self, arrays: dict[str, np.ndarray], meta: dict, prefix: str) -> None:
        """Inverse of :meth:`state` (on a prior made with the same settings)."""
        from sklearn.mixture import GaussianMixture

        self._rng.bit_generator.state = meta["rng"]
        self._dim = meta["dim"]
        self._trajectories.clear()
        for traj in arrays.get(prefix + "trajectories", np.zeros((0, 1, 1))):
            self._trajectories.append(np.array(traj, dtype=float))
        self.n_components, self.n_iter = int(meta["n_components"]), int(meta["n_iter"])
        self.converged, self.warm_started = bool(meta["converged"]), bool(meta["warm_started"])
        if not meta["fitted"]:
            return
        g = GaussianMixture(n_components=self.n_components, covariance_type="full",
                            reg_covar=self.reg_covar, tol=self.tol)
        from sklearn.mixture._gaussian_mixture import _compute_precision_cholesky

        covariances = np.array(arrays[prefix + "gmm.covariances"], dtype=float)
        g._set_parameters((np.array(arrays[prefix + "gmm.weights"], dtype=float),
                           np.array(arrays[prefix + "gmm.means"], dtype=float), covariances,
                           _compute_precision_cholesky(covariances, "full")))
        g.n_iter_, g.converged_ = self.n_iter, self.converged
        g.n_features_in_ = g.means_.shape[1]
        center = np.array(arrays[prefix + "center"], dtype=float)
        scale = np.array(arrays[prefix + "scale"], dtype=float)
        s2 = np.outer(scale, scale)
        self._gmm, self._center, self._scale = g, center, scale
        self.weights = g.weights_.copy()
        self.means = center + scale * g.means_
        self.covariances = g.covariances_ * s2
        self._precisions = g.precisions_ / s2

    def __repr__(self) -> str:
        return (f"GMMPrior(K={self.n_components}, trajectories={self.n_trajectories}/"
                f"{self.max_samples}, d={self._dim}, strength={self.strength:g}, "
                f"iterations={self.n_iter})")

