"""MPC as MDGPS's guide: the initial controllers of ``init="mpc"`` and the teacher of
``teacher="mpc"`` (MPC-guided policy search: Zhang, Kahn, Levine & Abbeel 2016; the DAgger
view of PLATO, Kahn et al. 2017).

Both drive one :class:`gpslab.algos.MPC` built on the raw simulator (:func:`make_mpc`). Two
counts are kept apart, as a real robot would see them:

- **rollout transitions**: the closed-loop rollouts from the conditions, stepped through
  MDGPS's counted simulator by the one sampler (what the system itself is asked for);
- **planning transitions**: the planner's own simulator queries (window rollouts, line
  searches, finite differences), counted by the MPC's counted planning model and returned
  as a number, which MDGPS records as such.

The initial controller of a condition (:func:`mpc_controllers`) is, in the continuous chart
about its start, ``u = u_ref_t + K_t (x - x_ref_t)`` with ``x_ref``, ``u_ref`` the mean states
and controls of ``rollouts`` closed-loop MPC rollouts, and ``K_t`` the planner's first-step gain
at step t (iLQR: the feedback of its plan's first step, the LQR gain on a linear-quadratic
problem), averaged over the rollouts; a planner without gains (sampling) gets gains fitted by
a per-step regression of the controls on the states (with at least 2 rollouts; a GMM prior
over all conditions' rows makes the regression well posed), whose residual plus ``init_var``
is the covariance, else zero gains. Of the two covariances one could take ("Q_uu^-1 or the
rollouts' spread"), the regression's residual is used where gains are fitted; with the
planner's gains the covariance is ``init_var``, the exploration noise every other init uses
(Q_uu^-1 is in the cost's units, not the controls'; it is not kept by the planner and was not
tried).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from gpslab.lq import LinearGaussianController

if TYPE_CHECKING:
    from gpslab.algos.mdgps.iteration import IterationData

__all__ = ["MPCGuided", "MPCTeacher", "closed_loop", "make_mpc", "mpc_controllers",
           "planned_controls", "planning_ms", "predict_ms", "speeds"]


def make_mpc(sim: Any, options: dict, seed: int | None):
    """The :class:`gpslab.algos.MPC` of the options ``options`` (MDGPS's ``mpc`` node) on the
    raw simulator ``sim``; it counts its own planning transitions (``num_timesteps``)."""
    from gpslab.algos.mpc import MPC
    from gpslab.algos.mpc_settings import MPCSettings

    return MPC(sim, settings=MPCSettings.from_dict(options), seed=seed)


def planned_controls(mpc, x: np.ndarray, t: int) -> np.ndarray:
    """The controls (B, m), in simulator units, MPC applies at episode step t to the rows of
    x (B, n), each row its own episode (warm-started from its plan at the previous step)."""
    rows = x.shape[0]
    a, _ = mpc.predict_state(x, state=np.full(rows, t), episode_start=np.full(rows, t == 0))
    return mpc.actions_to_controls(a)  # predict_state answers in the env's action units


def closed_loop(mpc, counted: Any, x0s: np.ndarray, T: int, rollouts: int, *,
                noise_var: float, rng: np.random.Generator):
    """``rollouts`` closed-loop MPC rollouts of T steps from each condition of ``x0s`` (C, n),
    stepped through ``counted`` by the one sampler (those are the rollout transitions).

    Rollout 0 of each condition applies the planner's controls; the others add Gaussian noise
    of variance ``noise_var`` (control units^2) to them, drawn from ``rng``, so that their states
    spread. Returns the :class:`gpslab.sampling.Samples` (C, R, T) and the planners' first-step
    gains (C, R, T, m, n), NaN where the planner has none (the planning transitions are the
    MPC's own count, ``mpc.num_timesteps``).
    """
    from gpslab.sampling import sample

    C, n = x0s.shape
    m = int(mpc.action_dim)
    R = int(rollouts)
    gains = np.full((C * R, T, m, n), np.nan)
    noisy = (np.arange(C * R) % R) > 0  # rows are condition-major
    sd = np.sqrt(noise_var)

    def act(x: np.ndarray, t: int) -> np.ndarray:
        u = planned_controls(mpc, x, t)
        for b in range(x.shape[0]):
            g = mpc.last_gains.get(b)
            if g is not None:
                gains[b, t] = g
        if noisy.any():
            u = u + noisy[:, None] * sd * rng.standard_normal(u.shape)
        return u

    run = sample(counted, act, x0s, n_samples=R, horizon=T, step_costs=False)
    return run, gains.reshape(C, R, T, m, n)


def mpc_controllers(sim: Any, counted: Any, x0s: np.ndarray, T: int, settings: Any, *,
                    seed: int | None) -> tuple[list[LinearGaussianController], int, list[dict]]:
    """The initial controllers of ``init="mpc"`` (module docstring) for the conditions ``x0s``
    (C, n) over T steps: MPC of ``settings.mpc`` on the raw simulator ``sim``, its rollouts
    through the counted ``counted``. Returns the controllers, the planning transitions spent
    (not counted by ``counted``) and one info dict per condition (``mpc_cost``: the task cost of
    the noiseless closed loop; ``mpc_gains``: where the feedback came from)."""
    from gpslab.algos.mdgps import dynamics as dyn

    s = settings
    C, n = x0s.shape
    m = int(sim.action_dim)
    mpc = make_mpc(sim, s.mpc, seed)
    rng = np.random.default_rng(None if seed is None else [seed, 1])  # not the planner's stream
    run, gains = closed_loop(mpc, counted, x0s, T, s.mpc_rollouts, noise_var=s.init_var,
                             rng=rng)
    planning = int(mpc.num_timesteps)  # its setup (the goal's LQR) included
    from gpslab.sampling import usable_rows

    keep = usable_rows(run, min_per_condition=1, context="init='mpc' closed loops")
    diff = getattr(sim, "state_difference", None)
    X = [dyn.unwrap(run.x[c, keep[c]], diff, x0s[c]) for c in range(C)]
    U = [run.u[c, keep[c]] for c in range(C)]
    var = np.full(m, s.init_var)
    cov0 = np.broadcast_to(s.init_var * np.eye(m), (T, m, m)).copy()
    prior = None
    has_gains = bool(np.all(np.isfinite(gains[keep])))
    if not has_gains and s.mpc_rollouts >= 2:
        prior = dyn.GMMPrior(max_clusters=s.max_clusters,
                             min_samples_per_cluster=s.min_samples_per_cluster,
                             max_samples=s.mpc_rollouts * C, strength=s.prior_strength,
                             max_iter=30, seed=seed)
        pts = np.concatenate([np.concatenate([Xc[:, :T], Uc], axis=-1) for Xc, Uc in zip(X, U)])
        prior.update(pts.reshape(-1, n + m), n_trajectories=pts.shape[0])
    ctrls, infos = [], []
    for c in range(C):
        Xc, Uc = X[c], U[c]
        x_ref, u_ref = Xc.mean(axis=0), Uc.mean(axis=0)
        info = {"mpc_cost": float(run.cost[c, 0]), "mpc_rollouts": int(Xc.shape[0]),
                "mpc_ms_per_step": float(np.median(mpc.step_ms))}
        if has_gains:
            K, cov, info["mpc_gains"] = gains[c, keep[c]].mean(axis=0), cov0, "planner"
        elif prior is not None and Xc.shape[0] >= 2:
            K, k_abs, cov = dyn.fit_policy_linearization(Xc[:, :T], Uc, var, prior=prior)
            u_ref = k_abs + np.einsum("tmn,tn->tm", K, x_ref[:T])  # u = K x + k_abs
            info["mpc_gains"] = "fitted"
        else:
            K, cov, info["mpc_gains"] = np.zeros((T, m, n)), cov0, "none"
        ctrls.append(LinearGaussianController(K, np.zeros((T, m)), x_ref, u_ref, cov))
        infos.append(info)
    return ctrls, planning, infos


def planning_ms(teacher: MPCTeacher | None, init_info: list[dict] | None) -> float | None:
    """The MPC's median planning time per control step (ms): the teacher's over its relabels,
    else that of ``init="mpc"``'s closed loops (in ``init_info``); None without either."""
    if teacher is not None and teacher.mpc.step_ms:
        return float(np.median(teacher.mpc.step_ms))
    ms = [i["mpc_ms_per_step"] for i in (init_info or []) if "mpc_ms_per_step" in i]
    return float(np.median(ms)) if ms else None


def speeds(model: Any) -> dict[str, float]:
    """MDGPS ``model``'s MPC-guided speeds: the MPC's median planning time per control step
    (:func:`planning_ms`) and the network's own (:func:`predict_ms` on the first condition's
    observation), both measured on this machine in this run, and their ratio; empty without
    an MPC guide or a network."""
    from gpslab.algos.mdgps.dynamics import observe

    mpc = planning_ms(getattr(model, "_teacher", None), getattr(model, "init_info", None))
    if mpc is None or model.policy is None or model.sim is None:
        return {}
    net = predict_ms(model, observe(model.sim, model.x0s[:1])[0])
    return {"mpc_ms_per_step": mpc, "network_ms_per_step": net, "speedup": mpc / net}


def predict_ms(model: Any, obs: np.ndarray, calls: int = 200) -> float:
    """The median wall time (ms) of ``model.predict`` on the one observation ``obs`` (what a
    controller does each control step), over ``calls`` calls after one warm-up call."""
    import time

    model.predict(obs)
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        model.predict(obs)
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


class MPCTeacher:
    """``teacher="mpc"``: MPC relabels the states the network visits; the relabelled rows
    aggregate over iterations (DAgger), and the S-step fits the network to all of them.

    Parameters
    ----------
    sim : the raw simulator; ``options``: MDGPS's ``mpc`` node; ``seed``: the MPC's seed.

    Attributes
    ----------
    obs (N, d_in), u (N, m) : the aggregated network inputs and MPC's controls (control units).
    """

    def __init__(self, sim: Any, options: dict, seed: int | None):
        # a stream of its own (not the initial closed loops' planner's)
        self.mpc = make_mpc(sim, options, None if seed is None else
                            int(np.random.SeedSequence([seed, 2]).generate_state(1)[0]))
        self.obs: np.ndarray | None = None
        self.u: np.ndarray | None = None
        self._reported = 0  # the MPC's transitions already returned (its setup's at first)

    def relabel(self, X: np.ndarray, obs: np.ndarray) -> int:
        """Relabel the trajectories X (R, T+1, n) (simulator states; each row planned as an
        episode from its step 0, warm-started along the row) with MPC's control at each of their
        T steps, and aggregate those with the network's inputs there, obs (R, T, d_in).
        Returns the planning transitions spent."""
        R, T = X.shape[0], X.shape[1] - 1
        u = np.empty((R, T, int(self.mpc.action_dim)))
        for t in range(T):
            u[:, t] = planned_controls(self.mpc, X[:, t], t)
        self.add(obs.reshape(R * T, -1), u.reshape(R * T, -1))
        spent, self._reported = self.mpc.num_timesteps - self._reported, self.mpc.num_timesteps
        return int(spent)

    def add(self, obs: np.ndarray, u: np.ndarray) -> None:
        """Aggregate rows obs (N, d_in), u (N, m)."""
        self.obs = obs if self.obs is None else np.concatenate([self.obs, obs])
        self.u = u if self.u is None else np.concatenate([self.u, u])

    def fit(self, policy: Any, settings: Any, *, seed: int) -> float:
        """Fit ``policy`` (:class:`~gpslab.algos.mdgps.policy.GaussianMLPPolicy`) to every row
        aggregated so far, each with precision ``1 / settings.init_var`` (so that the network's
        own variance becomes ``init_var``), by the settings' Adam steps; returns the loss."""
        s, m = settings, self.u.shape[1]
        prec = np.broadcast_to(np.eye(m) / s.init_var, (self.rows, m, m))
        fit = policy.fit(self.obs, self.u, prec, iterations=s.policy_iterations,
                         batch_size=s.batch_size, lr=s.lr, weight_decay=s.weight_decay, seed=seed)
        return float(fit["loss"])

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps besides the rows (JSON): the planner's random stream."""
        return {"rng": self.mpc.rng.bit_generator.state}

    def restore(self, state: dict[str, Any]) -> None:
        """Put :meth:`state` back on a freshly made teacher: its stream continues, and its
        setup's transitions (already counted by the run that wrote the checkpoint) are not
        reported again."""
        self.mpc.rng.bit_generator.state = state["rng"]
        self._reported = int(self.mpc.num_timesteps)

    @property
    def rows(self) -> int:
        """Rows aggregated so far."""
        return 0 if self.u is None else int(self.u.shape[0])


class MPCGuided:
    """The MPC-guided pieces of :class:`~gpslab.algos.MDGPS` (mixed into it, as its
    persistence is): the two transition counts, the teacher's setup, relabelling and S-step,
    and the speeds in the summary."""

    @property
    def rollout_transitions(self) -> int:
        """Transitions of rollouts of the system (``num_timesteps`` less the planners')."""
        return int(self.num_timesteps - self.planning_transitions)

    @property
    def sampled_transitions(self) -> int:
        """The iterations' samples of the system: ``num_timesteps`` less the initialisation's
        transitions and the teacher's planning."""
        teacher = self.planning_transitions - self.init_planning_transitions
        return int(self.num_timesteps - self.init_transitions - teacher)

    def _setup_teacher(self) -> None:
        """``teacher="mpc"``: the MPC that relabels (built for training only, never by
        ``load``; its setup's transitions, e.g. a goal LQR, are counted at the first relabel)."""
        if self.settings.teacher == "mpc":
            self._teacher = MPCTeacher(self.sim.sim, self.settings.mpc, self.seed)

    def _relabel(self, it: IterationData) -> None:
        """``teacher="mpc"``: MPC's control at every state of every usable sample, aggregated
        with the network's inputs there (planning transitions, recorded as such)."""
        obs = self._inputs(it.X[it.keep][:, :self.horizon], np.arange(self.horizon))
        spent = self._teacher.relabel(it.x_raw[it.keep], obs)
        self.sim.record(spent)
        self.planning_transitions += spent

    def _fit_teacher(self, it: IterationData) -> None:
        """``teacher="mpc"``: the S-step on every relabelled state so far."""
        it.policy_loss = self._teacher.fit(self.policy, self.settings,
                                           seed=int(it.rng.integers(2**31)))

    def _speeds(self) -> dict[str, float]:
        """:func:`speeds`, measured once per iteration of training (``summary`` is read
        several times by gps-train)."""
        key = self.iteration_count
        if getattr(self, "_speed_cache", None) is None or self._speed_cache[0] != key:
            self._speed_cache = (key, speeds(self))
        return self._speed_cache[1]
