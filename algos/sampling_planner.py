"""The derivative-free sampling planner of MPC: predictive sampling (MJPC), CEM and MPPI.

``MPC(env, planner="sampling", sampling={...})`` plans each control step with it (the
interface: :mod:`gpslab.algos.mpc_planners`). The plan is a control spline: ``K`` knots over
the window of H steps (knot k at step ``k (H - 1) / (K - 1)``), one control per step by
zero-order, linear or cubic Hermite interpolation (:func:`spline_matrix`). One round:

1. candidates: the nominal knots and ``samples - 1`` copies with Gaussian noise on every
   knot (standard deviation ``noise`` times each control's range where it is finite, in control
   units otherwise), clipped to the control limits;
2. all candidates rolled out from the current state in ONE batched
   :func:`gpslab.sampling.open_loop` call (the simulator's one-call ``rollout`` where it has one:
   ``mujoco.rollout`` for MuJoCo adapters; one batched ``step_state`` per step otherwise), each
   scored with the window cost (the same :class:`gpslab.algos.mpc_planners.WindowCost` as the
   iLQR planner's: time offset, terminal mode);
3. the nominal updated by ``method``: ``predictive`` keeps the best candidate (MJPC's
   predictive sampling); ``cem`` takes the mean and standard deviation of the ``elites`` best
   (the deviation floored at ``min_noise``); ``mppi`` the average weighted by
   ``exp(-(J - J_min) / (temperature (J_max - J_min)))``.

``iterations_per_step`` rounds per control step (``first_iterations`` at an episode's first
step; no further round after the time budget). The warm start is MPC's shifted plan re-expressed
at the knots (:func:`resample_matrix`). ``cem`` and ``mppi`` end on an average no round has
rolled out: with ``check_average`` (the default) it is rolled out once more (one row), and
the best candidate of the last round is planned instead where that is cheaper (an average of
two good plans can be a bad one: a swing to the left and one to the right average to no
swing). ``predictive`` needs no such rollout: its plan is a candidate.

Nothing here differences states or takes a derivative, so contact, free joints (no state
difference) and non-smooth costs are fine. Randomness comes only from the generator given
(MPC's, seeded by its ``seed``); with one sample and zero noise the plan is the nominal, bit
for bit. Transitions are counted by the counted simulator: ``samples * H`` per round (plus H for
the checked final average of ``cem`` / ``mppi``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from gpslab.algos.mpc_planners import Planner, WindowCost
from gpslab.sampling import open_loop

__all__ = ["SamplingPlanner", "knot_steps", "resample_matrix", "spline_matrix"]


def knot_steps(window: int, knots: int) -> np.ndarray:
    """The knots' positions (K,) in control steps over a window of H steps: evenly spaced
    from step 0 to step H - 1 (one knot: step 0). ``knots`` is capped at ``window``."""
    H, K = int(window), min(int(knots), int(window))
    if K == 1:
        return np.zeros(1)
    return np.arange(K) * (H - 1) / (K - 1)


def _segments(tau: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each step, the knot interval [tau_j, tau_j+1] it lies in and its position s in
    [0, 1] there (the last step: the last interval at s = 1)."""
    j = np.clip(np.searchsorted(tau, steps, side="right") - 1, 0, tau.shape[0] - 2)
    s = (steps - tau[j]) / (tau[j + 1] - tau[j])
    return j, s


def spline_matrix(window: int, knots: int, interpolation: str) -> np.ndarray:
    """W (H, K): the controls of a spline at steps 0..H-1 are ``W @ q`` for knot values q
    (K, m). ``zero``: each step holds the last knot at or before it (MJPC's zero spline);
    ``linear``: linear between neighbouring knots; ``cubic``: cubic Hermite with
    finite-difference slopes (one-sided at the ends, the mean of the two sides inside, as
    MJPC's). At a knot's own step the row is that knot's unit vector exactly."""
    H = int(window)
    tau = knot_steps(H, knots)
    K = tau.shape[0]
    steps = np.arange(H, dtype=float)
    W = np.zeros((H, K))
    if K == 1:
        W[:, 0] = 1.0
        return W
    rows = np.arange(H)
    if interpolation == "zero":
        W[rows, np.searchsorted(tau, steps, side="right") - 1] = 1.0
        return W
    j, s = _segments(tau, steps)
    if interpolation == "linear":
        W[rows, j] += 1.0 - s
        W[rows, j + 1] += s
        return W
    if interpolation != "cubic":
        raise ValueError(f"interpolation must be one of ['zero', 'linear', 'cubic'], got "
                         f"{interpolation!r}")
    d = np.diff(tau)  # knot spacing, steps
    E = np.eye(K)
    S = np.empty((K, K))  # slopes per step as a linear map of the knot values
    S[0] = (E[1] - E[0]) / d[0]
    S[-1] = (E[-1] - E[-2]) / d[-1]
    for k in range(1, K - 1):
        S[k] = 0.5 * ((E[k + 1] - E[k]) / d[k] + (E[k] - E[k - 1]) / d[k - 1])
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    h = d[j][:, None]
    return (h00[:, None] * E[j] + h10[:, None] * h * S[j] + h01[:, None] * E[j + 1]
            + h11[:, None] * h * S[j + 1])


def resample_matrix(window: int, knots: int) -> np.ndarray:
    """V (K, H): knot values ``V @ u`` of per-step controls u (H, m), read at the knots' steps
    (linearly between steps; exactly ``u`` at a knot on a step)."""
    H = int(window)
    tau = knot_steps(H, knots)
    lo = np.minimum(np.floor(tau).astype(int), H - 1)
    frac = tau - lo
    V = np.zeros((tau.shape[0], H))
    rows = np.arange(tau.shape[0])
    V[rows, lo] = 1.0 - frac
    hi = frac > 0
    V[rows[hi], lo[hi] + 1] += frac[hi]
    return V


class SamplingPlanner(Planner):
    """Predictive sampling, CEM or MPPI over a control spline (see the module docstring).

    Parameters
    ----------
    sim, cost : see :class:`gpslab.algos.mpc_planners.Planner`.
    settings : :class:`gpslab.algos.mpc_settings.MPCSettings` (window, iterations, ``sampling``).
    rng : numpy.random.Generator, the only source of the noise.

    Attributes
    ----------
    W (H, K), V (K, H) : :func:`spline_matrix` and :func:`resample_matrix` of the window.
    scale (m,) : what ``noise`` and ``min_noise`` multiply: each control's range, 1 where a
        limit is infinite.
    knots (K, m) : the last plan's knot values (None before any).
    """

    name = "sampling"

    def __init__(self, sim: Any, cost: WindowCost, settings: Any, rng: np.random.Generator):
        super().__init__(sim, cost)
        self.settings = s = settings.sampling_settings()
        self.rng = rng
        self._rounds = (int(settings.first_iterations), int(settings.iterations_per_step))
        H = int(settings.window)
        self.W = spline_matrix(H, s.knots, s.interpolation)
        self.V = resample_matrix(H, s.knots)
        m = int(sim.action_dim)
        self.low = np.asarray(sim.action_low, dtype=float).reshape(m)
        self.high = np.asarray(sim.action_high, dtype=float).reshape(m)
        span = self.high - self.low
        self.scale = np.where(np.isfinite(span), span, 1.0)
        self.knots: np.ndarray | None = None

    def controls(self, knots: np.ndarray) -> np.ndarray:
        """The per-step controls (..., H, m) of knot values (..., K, m), clipped to the limits
        (a cubic spline can overshoot its knots)."""
        return np.clip(np.einsum("hk,...km->...hm", self.W, knots), self.low, self.high)

    def plan(self, x: np.ndarray, t: int, u_start: np.ndarray, *, cold: bool,
             deadline: float | None, init: np.ndarray) -> tuple[np.ndarray, float, int]:
        """:meth:`Planner.plan` by rounds of sampling from ``u_start`` re-expressed at the
        knots (``init`` is not needed: a round always has a finite nominal to fall back on)."""
        s = self.settings
        self.window_cost.t0 = t
        mean = np.clip(self.V @ np.asarray(u_start, dtype=float), self.low, self.high)
        std = np.broadcast_to(s.noise * self.scale, mean.shape)
        rounds = self._rounds[0] if cold else self._rounds[1]
        done = 0
        while done < rounds:
            if done and deadline is not None and time.perf_counter() >= deadline:
                break
            cand = self._candidates(mean, std)
            U = self.controls(cand)
            run = open_loop(self.sim, x, U, cost=True)
            J = run.cost[:, 0]
            best = int(np.argmin(J))  # the nominal (row 0) wins ties
            plan = (cand[best], U[best], run.x[best, 0], float(J[best]))
            mean, std = self._update(cand, J, mean, std)
            done += 1
        if s.method != "predictive" and not s.check_average:
            plan = (mean, self.controls(mean), plan[2], plan[3])  # the average, unchecked
        elif s.method != "predictive":  # the average is no candidate yet: roll it out
            U = self.controls(mean)
            run = open_loop(self.sim, x, U[None], cost=True)
            if run.cost[0, 0] <= plan[3]:
                plan = (mean, U, run.x[0, 0], float(run.cost[0, 0]))
        self.knots, self.u_plan, self.x_plan, self.cost = plan
        return self.u_plan.copy(), self.cost, done

    def _candidates(self, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
        """(N, K, m): the nominal knots, then N - 1 noisy copies, clipped to the limits."""
        N = self.settings.samples
        eps = self.rng.standard_normal((N - 1, *mean.shape))
        noisy = np.clip(mean + std * eps, self.low, self.high)
        return np.concatenate([mean[None], noisy])

    def _update(self, cand: np.ndarray, J: np.ndarray, mean: np.ndarray,
                std: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The next nominal knots and noise deviation from the round's candidates (N, K, m)
        and their costs (N,) (inf for a rollout that diverged: never chosen)."""
        s = self.settings
        ok = np.isfinite(J)
        if not ok.any():
            return mean, std  # nothing finite to learn from: keep the nominal
        if s.method == "predictive":
            return cand[int(np.argmin(J))], std
        if s.method == "cem":
            order = np.argsort(J, kind="stable")[:min(s.elites, int(ok.sum()))]
            elite = cand[order]
            return elite.mean(axis=0), np.maximum(elite.std(axis=0), s.min_noise * self.scale)
        Jf = J[ok]
        spread = float(Jf.max() - Jf.min())
        w = np.exp(-(Jf - Jf.min()) / (s.temperature * spread)) if spread > 0 \
            else np.ones(Jf.shape[0])
        w /= w.sum()
        return np.einsum("r,rkm->km", w, cand[ok]), std
