"""Mirror Descent Guided Policy Search (Montgomery & Levine 2016) with unknown dynamics
(Levine & Abbeel 2014): thesis chapter 4, Algorithm 3.

One iteration (:meth:`MDGPS.iteration`) reads like the paper::

    samples  = sample(local controllers or the network, every condition)      # Alg. 3 line 2
    dynamics = fit_dynamics(samples, GMM prior)                               # line 3
    p_bar    = linearise(network, samples)                 # MDGPS's reference for the C-step
    step     = adjust(step, predicted vs actual improvement)      # Montgomery & Levine's rule
    controllers = c_step(dynamics, cost, p_bar, epsilon = kl_step * step)     # line 4
    network  = s_step(controllers' means at the sampled states, precisions)   # line 5

The network acts on the env's observations, the local controllers on the full simulator
state. ``predict`` runs the network alone (no controller, no planner, no model).
"""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from gpslab.algos.base import BaseAlgorithm
from gpslab.algos.mdgps import dynamics as dyn
from gpslab.algos.mdgps.checkpoint import MDGPSPersistence
from gpslab.algos.mdgps.init import initial_controllers
from gpslab.algos.mdgps.settings import MDGPSSettings
from gpslab.algos.mdgps.traj_opt import CStepError, TrajInfo, c_step, expected_cost, in_frame, kl_per_step
from gpslab.lq import LinearGaussianController, LQApproximation
from gpslab.policies import time_indices as _time_indices
from gpslab.sampling import Samples, sample, simulation_context, usable_rows
from gpslab.validation import as_array

__all__ = ["MDGPS"]

#: the parts of an iteration's wall time, as logged
_TIME_SPLIT = ("sampling_s", "dynamics_s", "policy_linearization_s", "c_step_s", "s_step_s")


class MDGPS(MDGPSPersistence, BaseAlgorithm):
    """MDGPS: a neural-network policy trained from local linear-Gaussian controllers.

    Parameters
    ----------
    env : gymnasium.Env | str | Simulator
        The env (its ``unwrapped`` implements :class:`gpslab.simulator.Simulator`; its
        ``observation(x)`` maps states to the network's input).
    conditions : (C, n) array or int
        Initial states of the local controllers; an int C takes C env resets with seeds
        ``seed, seed + 1, ...``.
    settings : MDGPSSettings, optional; ``**options`` override its fields (documented there).
    seed : int, optional
        Seeds sampling noise, the GMM fits, the network's initialisation and minibatches: the
        same seed, env and settings give the same run.
    verbose, tensorboard_log, log_dir, env_kwargs : see :class:`gpslab.algos.base.BaseAlgorithm`.
    checkpoint : path, optional
        Written (atomically, pickle-free) after every iteration.
    """

    settings_class = MDGPSSettings

    def __init__(self, env: Any, conditions: Any = 1, *, settings: MDGPSSettings | None = None,
                 env_kwargs: dict | None = None, seed: int | None = None, verbose: int = 0,
                 tensorboard_log: str | os.PathLike | None = None,
                 log_dir: str | os.PathLike | None = None,
                 checkpoint: str | os.PathLike | None = None, _init_setup_model: bool = True,
                 **options: Any):
        base = settings.to_dict() if settings is not None else {}
        self.settings = s = MDGPSSettings.from_dict(base, **options)
        super().__init__(env, env_kwargs=env_kwargs, seed=seed, verbose=verbose,
                         tensorboard_log=tensorboard_log, log_dir=log_dir)
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.policy = None
        self.history: list[dict[str, Any]] = []
        self.iteration_count = 0
        sim = self.sim
        if sim is None:
            return
        self.state_dim, self.action_dim = int(sim.state_dim), int(sim.action_dim)
        self.action_low = np.asarray(sim.action_low, dtype=float).reshape(self.action_dim)
        self.action_high = np.asarray(sim.action_high, dtype=float).reshape(self.action_dim)
        self.horizon = s.horizon or getattr(sim, "horizon", None)
        if self.horizon is None:
            raise ValueError("horizon must be given: the env has no 'horizon' attribute")
        self.x0s = self._conditions(conditions)
        obs = dyn.observe(sim, self.x0s[:1])
        self.obs_dim = int(obs.shape[-1])  # the env's observation; the network may add time
        if _init_setup_model:
            self._setup_model()

    def _canonical(self, x: np.ndarray) -> np.ndarray:
        """States moved by the env's ``canonical_state`` (its symmetries), if it has one."""
        fn = getattr(self.sim, "canonical_state", None)
        return np.asarray(fn(x) if callable(fn) else x, dtype=float)

    @property
    def n_given_conditions(self) -> int:
        """Conditions given by the user (the rest, with ``continue_conditions``, continue)."""
        C = self.x0s.shape[0]
        return C // 2 if self.settings.continue_conditions else C

    def _continue(self, run, keep: np.ndarray) -> None:
        """Continuing conditions start where sample 0 of their source condition just ended
        (its first sample that did not diverge)."""
        C0 = self.n_given_conditions
        if self.settings.continue_conditions:
            first = np.argmax(keep[:C0], axis=1)
            self.x0s[C0:] = self._canonical(run.x[np.arange(C0), first, -1])

    def _conditions(self, conditions: Any) -> np.ndarray:
        n = self.state_dim
        if isinstance(conditions, (int, np.integer)) and not isinstance(conditions, bool):
            if conditions < 1:
                raise ValueError(f"conditions must be >= 1, got {conditions!r}")
            x0s = []
            for c in range(int(conditions)):
                if self.env is not None:
                    self.env.reset(seed=None if self.seed is None else self.seed + c)
                x0s.append(self.sim.get_state())
            return np.array(x0s)
        return np.ascontiguousarray(as_array("conditions", conditions, ndim=2, shape=(None, n)))

    def _setup_model(self) -> None:
        from gpslab.algos.mdgps.policy import GaussianMLPPolicy

        s, C, T, m = self.settings, self.x0s.shape[0], self.horizon, self.action_dim
        self.policy = GaussianMLPPolicy(self.obs_dim + int(s.time_input), m, hidden=s.hidden,
                                        activation=s.activation, seed=self.seed,
                                        action_low=self.action_low,
                                        action_high=self.action_high)
        before = self.num_timesteps
        ctrls, spent, self.init_info = initial_controllers(self.sim.sim, self.x0s, T, s,
                                                           seed=self.seed, counted=self.sim)
        self.sim.record(spent)  # the initial controllers' planners and iLQR runs
        if s.continue_conditions:
            # one more condition per given one, starting where its reference ends (then, every
            # iteration, where its sample 0 ended: _continue)
            self.x0s = np.concatenate([self.x0s, self._canonical(
                np.stack([ctrl.x_ref[-1] for ctrl in ctrls]))])
            more, spent2, info2 = initial_controllers(self.sim.sim, self.x0s[len(ctrls):], T, s,
                                                      seed=self.seed, counted=self.sim)
            self.sim.record(spent2)
            ctrls, self.init_info = ctrls + more, self.init_info + info2
            C = self.x0s.shape[0]
        self.init_transitions = self.num_timesteps - before
        self.controllers: list[LinearGaussianController] = ctrls
        self._train_rng = np.random.default_rng(self.seed)
        self._iterations_left = None
        self.eta = np.ones(C)
        self.step_mult = np.ones(C)
        self.dual = np.ones((C, T))
        self._prev: list[tuple[TrajInfo, LinearGaussianController] | None] = [None] * C
        self._setup_priors()

    def _setup_priors(self) -> None:
        # one prior for all conditions, keeping the newest max_samples trajectories of each
        # (the rows of an update are grouped by trajectory, so a capacity of fewer than C * S
        # would drop whole conditions)
        s, C = self.settings, self.x0s.shape[0]
        prior = dict(max_clusters=s.max_clusters, min_samples_per_cluster=s.min_samples_per_cluster,
                     max_samples=s.max_samples * C, strength=s.prior_strength, max_iter=30)
        self._dyn_prior = dyn.GMMPrior(seed=self.seed, **prior)
        self._pol_prior = dyn.GMMPrior(seed=None if self.seed is None else self.seed + 1, **prior)

    # -- pieces of an iteration -----------------------------------------------------------------
    def _inputs(self, X: np.ndarray, t: np.ndarray | int) -> np.ndarray:
        """Network inputs (..., d_in) of states X (..., n) at time steps t (broadcast against
        X's leading shape): the env's observation, plus ``t / T`` with ``time_input``."""
        obs = dyn.observe(self.sim, X)
        return self._with_time(obs, t)

    def _with_time(self, obs: np.ndarray, t) -> np.ndarray:
        if not self.settings.time_input:
            return obs
        tt = np.broadcast_to(np.asarray(t, dtype=float) / self.horizon, obs.shape[:-1])
        return np.concatenate([obs, tt[..., None]], axis=-1)

    def _sample(self, rng: np.random.Generator) -> tuple[Samples, np.ndarray]:
        """The samples and the (C, S) mask of those usable: a diverged one (a physics blow-up)
        is truncated, flagged and left out of the fits, with a warning; fewer than 2 usable in
        a condition, or a simulator that raises, stop the run with a
        :class:`gpslab.sampling.SimulationError` naming iteration, condition(s) and time step
        (the last checkpoint stays as it was)."""
        s, T, it = self.settings, self.horizon, self.iteration_count
        S = s.samples_per_condition
        with simulation_context(f"iteration {it}, sampling conditions 0-{len(self.x0s) - 1} "
                                "(one batch)"):
            if s.on_policy and it > 0:
                pol = self.policy

                def act(x: np.ndarray, t: int) -> np.ndarray:
                    return pol.sample(self._inputs(x, t), rng)

                run = sample(self.sim, act, self.x0s, n_samples=S, horizon=T, step_costs=True)
            else:
                run = sample(self.sim, self.controllers, self.x0s, n_samples=S, noise=True,
                             seed=rng, step_costs=True)
        return run, usable_rows(run, min_per_condition=min(2, S), context=f"iteration {it}")

    def _traj_info(self, Xc: np.ndarray, Uc: np.ndarray, dynamics) -> TrajInfo:
        """Reference, cost expansion and start distribution of one condition's samples."""
        n = Xc.shape[-1]
        X0 = Xc[:, 0]
        x0_cov = np.cov(X0.T, bias=True).reshape(n, n) + 1e-6 * np.eye(n)
        return self._make_traj_info(dynamics.Fm, dynamics.fv, dynamics.dyn_cov, Xc.mean(axis=0),
                                    Uc.mean(axis=0), X0.mean(axis=0), x0_cov)

    def _make_traj_info(self, Fm, fv, dyn_cov, x_ref, u_ref, x0_mean, x0_cov) -> TrajInfo:
        """A :class:`TrajInfo` with the cost expanded about ``(x_ref, u_ref)``."""
        T, n = u_ref.shape[0], x_ref.shape[1]
        cost = self.sim.cost
        rd = cost.running_derivatives(x_ref[:-1], u_ref, np.arange(T))
        td = cost.terminal_derivatives(x_ref[-1:])
        lq = LQApproximation(x_ref=x_ref, u_ref=u_ref, fx=np.zeros((T, n, n)),
                             fu=np.zeros((T, n, u_ref.shape[1])), lx=rd.l_x, lu=rd.l_u,
                             lxx=rd.l_xx, luu=rd.l_uu, lux=rd.l_ux, vx=td.l_x[0],
                             vxx=td.l_xx[0], l=rd.l, l_final=float(td.l[0]))
        return TrajInfo(Fm, fv, dyn_cov, x_ref, u_ref, lq, x0_mean, x0_cov, self.action_low,
                        self.action_high)

    def _linearize_policy(self, Xc: np.ndarray, info: TrajInfo) -> LinearGaussianController:
        """The network's linear-Gaussian approximation about the condition's samples.

        ``"jacobian"`` (default): the first-order expansion of the network's mean about the
        samples' mean state ``x_ref_t`` (central differences through the env's observation
        map; the network is ours, so this costs no simulator transition), with covariance the
        policy's variance plus the residual of that linear model at the sampled states (the
        network's curvature over the samples' spread). ``"regression"``: cbfinn/gps's per-step
        linear regression of the network's outputs on the sampled states with the GMM policy
        prior (few samples per step make it noisy; kept for comparison).
        """
        T, m, n = self.horizon, self.action_dim, self.state_dim
        d_in = self.policy.obs_dim
        times = np.arange(T)
        U_pol = self.policy.act(self._inputs(Xc[:, :T], times).reshape(-1, d_in))
        U_pol = U_pol.reshape(Xc.shape[0], T, m)
        if self.settings.policy_linearization == "regression":
            # u ~ K x + k_abs in the continuous chart, i.e. u = K (x - x_ref) + (K x_ref + k_abs)
            K, k_abs, cov = dyn.fit_policy_linearization(Xc[:, :T], U_pol, self.policy.var,
                                                         prior=self._pol_prior)
            k = k_abs + np.einsum("tmn,tn->tm", K, info.x_ref[:T])
            return LinearGaussianController(K, k, info.x_ref, np.zeros((T, m)), cov)
        x = info.x_ref[:T]
        h = 1e-4 * np.maximum(1.0, np.abs(x))  # (T, n)
        pts = np.concatenate([x[:, None] + np.eye(n)[None] * h[:, :, None],
                              x[:, None] - np.eye(n)[None] * h[:, :, None], x[:, None]], axis=1)
        out = self.policy.act(self._inputs(pts, times[:, None]).reshape(-1, d_in)).reshape(
            T, 2 * n + 1, m)
        K = np.swapaxes((out[:, :n] - out[:, n:2 * n]) / (2 * h[:, :, None]), 1, 2)  # (T, m, n)
        k = out[:, 2 * n]
        res = U_pol - (k[None] + np.einsum("tmn,stn->stm", K, Xc[:, :T] - x[None]))
        cov = np.einsum("sti,stj->tij", res, res) / Xc.shape[0] + np.diag(self.policy.var)
        return LinearGaussianController(K, k, info.x_ref, np.zeros((T, m)), cov)

    def _adjust_step(self, c: int, info: TrajInfo, pol: LinearGaussianController) -> None:
        """Montgomery & Levine's step rule: compare the improvement the previous model predicted
        for the new global policy with the one the new model sees (Laplace estimates)."""
        prev = self._prev[c]
        if prev is None:
            return
        prev_info, prev_pol = prev
        prev_obj = expected_cost(prev_info, *in_frame(prev_pol, prev_info))
        pred_obj = expected_cost(prev_info, *in_frame(pol, prev_info))
        new_obj = expected_cost(info, *in_frame(pol, info))
        predicted, actual = prev_obj - pred_obj, prev_obj - new_obj
        mult = predicted / (2.0 * max(1e-4, predicted - actual))
        mult = float(np.clip(mult, 0.1, 5.0)) if np.isfinite(mult) else 0.1
        s = self.settings
        self.step_mult[c] = float(np.clip(mult * self.step_mult[c], s.min_step_mult,
                                          s.max_step_mult))

    def _s_step(self, X: np.ndarray, weights: np.ndarray | None, rng: np.random.Generator,
                refs: list[LinearGaussianController] | None = None,
                keep: np.ndarray | None = None) -> dict:
        """Fit the network to the controllers' means at the sampled states (Alg. 3 line 5),
        each point weighted by its controller's precision.

        With ``s_step_targets="residual"`` and the C-step's references ``refs`` (the network's
        linearisations), the target is the network's own action plus the C-step's change,
        ``pi(o) + (mu_new(x) - mu_ref(x))``: the same as the controller's mean where the
        linearisation is exact, and no pull towards the linearisation's error where it is not.
        ``keep`` (C, S): the samples fitted on (default all)."""
        s, T, m = self.settings, self.horizon, self.action_dim
        C, S = X.shape[:2]
        cs, js = np.nonzero(np.ones((C, S), dtype=bool) if keep is None else keep)  # the rows
        obs = self._inputs(X[cs, js, :T], np.arange(T))  # (R, T, d_in)
        R = cs.shape[0]
        targets = np.empty((R, T, m))
        prec = np.empty((R, T, m, m))
        diff = self.sim.state_difference
        residual = refs is not None and s.s_step_targets == "residual"
        if residual:
            own = self.policy.act(obs.reshape(-1, obs.shape[-1])).reshape(R, T, m)
        times = np.arange(T)
        for r, (c, j) in enumerate(zip(cs, js)):
            ctrl = self.controllers[c]
            targets[r] = ctrl.mean(X[c, j, :T], times, diff)
            if residual:
                targets[r] += own[r] - refs[c].mean(X[c, j, :T], times, diff)
            prec[r] = ctrl.inv_cov
        w = None if weights is None else weights[cs]  # (R, T): the dual of each row's condition
        return self.policy.fit(obs.reshape(-1, obs.shape[-1]), targets.reshape(-1, m),
                               prec.reshape(-1, m, m), iterations=s.policy_iterations,
                               batch_size=s.batch_size, lr=s.lr, weight_decay=s.weight_decay,
                               seed=int(rng.integers(2**31)),
                               weights=None if w is None else w.reshape(-1))

    def iteration(self, rng: np.random.Generator) -> dict[str, Any]:
        """One MDGPS iteration (module docstring); returns its log entry."""
        s, C, T = self.settings, self.x0s.shape[0], self.horizon
        times: dict[str, float] = {}
        t0 = time.perf_counter()
        run, keep = self._sample(rng)  # line 2 (keep: the samples that did not diverge)
        X = np.full_like(run.x, np.nan)  # diverged samples stay NaN, and out of every fit
        for c in range(C):
            X[c, keep[c]] = dyn.unwrap(run.x[c, keep[c]], self.sim.state_difference, self.x0s[c])
        U = run.u
        self._continue(run, keep)
        times["sampling_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()  # line 3: dynamics from samples, never the simulator's
        tuples = np.concatenate([X[:, :, :-1], U, X[:, :, 1:]], axis=-1)[keep]
        self._dyn_prior.update(tuples.reshape(-1, tuples.shape[-1]), n_trajectories=len(tuples))
        infos = [self._traj_info(X[c, keep[c]], U[c, keep[c]], dyn.fit_dynamics(
            X[c, keep[c]], U[c, keep[c]], prior=self._dyn_prior)) for c in range(C)]
        times["dynamics_s"] = time.perf_counter() - t0

        costs = np.where(keep, run.cost, 0.0).sum(axis=1) / keep.sum(axis=1)
        entry: dict[str, Any] = {"iteration": self.iteration_count, "cost": costs.tolist(),
                                 "cost_mean": float(run.cost[keep].mean()),
                                 "dropped_samples": int((~keep).sum())}
        t0 = time.perf_counter()
        if s.variant == "mdgps" and self.iteration_count == 0:
            self._s_step(X, None, rng, keep=keep)  # the network catches up with the controllers
        times["s_step_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        refs = []
        if s.variant == "mdgps":
            if s.policy_linearization == "regression":
                Xk = X[keep][:, :T]
                pol_pts = np.concatenate([Xk, self.policy.act(self._inputs(
                    Xk, np.arange(T)).reshape(-1, self.policy.obs_dim)).reshape(
                        Xk.shape[0], T, -1)], axis=-1)
                self._pol_prior.update(pol_pts.reshape(-1, pol_pts.shape[-1]),
                                       n_trajectories=Xk.shape[0])
            for c in range(C):
                pol = self._linearize_policy(X[c, keep[c]], infos[c])
                self._adjust_step(c, infos[c], pol)
                self._prev[c] = (infos[c], pol)
                refs.append(pol)
        else:
            refs = list(self.controllers)
        times["policy_linearization_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        new, kls, etas, kept = [], [], [], []
        for c in range(C):  # line 4: the C-step, one condition at a time
            ref = in_frame(refs[c], infos[c], self.sim.state_difference)
            try:
                res = c_step(infos[c], ref, s.kl_step * self.step_mult[c], eta=self.eta[c],
                             condition=c)
            except CStepError as exc:
                # no eta gave a positive definite Q_uu (in floating point: the KL term's
                # K' P K and -P K cancel for large network gains). The C-step's limit as eta
                # grows is the reference itself: keep it, say so, and count it in the log.
                warnings.warn(f"iteration {self.iteration_count}: {exc}; condition {c} keeps "
                              f"its reference this iteration", RuntimeWarning, stacklevel=2)
                kept.append(c)
                ctrl = LinearGaussianController(*ref[:2], infos[c].x_ref, infos[c].u_ref, ref[2])
                new.append(ctrl)
                kls.append(0.0)
                etas.append(float(self.eta[c]))
                continue
            new.append(res.controller)
            self.eta[c] = res.eta
            kls.append(res.kl)
            etas.append(res.eta)
        self.controllers = new
        entry["c_step_kept_reference"] = kept
        times["c_step_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        if s.variant == "mdgps":  # line 5: the S-step
            fit = self._s_step(X, self.dual if s.dual_variables else None, rng, refs, keep)
            entry["policy_loss"] = float(fit["loss"])
            if s.dual_variables:  # line 6: lambda_{i,t} += alpha KL(p_i pi_theta || p_i)
                for c in range(C):
                    pol = self._linearize_policy(X[c, keep[c]], infos[c])
                    kl_t = kl_per_step(infos[c], in_frame(new[c], infos[c]),
                                       in_frame(pol, infos[c]))
                    self.dual[c] += s.dual_alpha * kl_t
        times["s_step_s"] += time.perf_counter() - t0
        entry.update(kl=kls, eta=etas, step_mult=self.step_mult.tolist(),
                     num_timesteps=int(self.num_timesteps), **times)
        self.iteration_count += 1
        return entry

    # -- training ---------------------------------------------------------------------------------
    def learn(self, total_timesteps: int | None = None, callback: Any = None,
              progress_bar: bool = False, log_interval: int = 1) -> MDGPS:
        """Run ``settings.iterations`` iterations (or stop after the one that reaches
        ``total_timesteps`` transitions); a model from :meth:`resume` runs the iterations its
        interrupted run had left. ``callback``: SB3's kinds; ``on_step()`` once per
        iteration, False stops. The random stream (sampling noise, fits) continues across
        calls and through a checkpoint. Returns self."""
        if self.sim is None:
            raise ValueError("this model has no environment; pass env= to load() to train it")
        rng = self._train_rng
        resumed = self._iterations_left is not None
        todo = self._iterations_left if resumed else self.settings.iterations
        self._iterations_left = None
        callback = self._init_callback(callback, progress_bar, total=todo)
        callback.on_training_start(locals(), globals())
        # a resumed run's clock continues from its checkpoint
        start = time.perf_counter() - (self.history[-1]["wall_s"] if resumed else 0.0)
        for _ in range(todo):
            # the fits multiply small matrices: one BLAS thread is much faster than a pool
            # (measured 15x on the GMM fit with the cores busy)
            with threadpool_limits(limits=1):
                entry = self.iteration(rng)
            entry["wall_s"] = time.perf_counter() - start
            entry["iteration_s"] = sum(entry[k] for k in _TIME_SPLIT)
            self.history.append(entry)
            callback.update_locals({"iteration": entry["iteration"], "entry": entry})
            keep_going = callback.on_step()  # may add evaluation figures to the entry
            self._log(entry, log_interval)
            if self.checkpoint is not None:
                self.save_checkpoint(self.checkpoint)
            if not keep_going:
                break
            if total_timesteps is not None and self.num_timesteps >= total_timesteps:
                break
        self.train_time_s = time.perf_counter() - start
        callback.on_training_end()
        return self

    def _log(self, entry: dict, log_interval: int) -> None:
        if not self._logging:
            return
        lg = self.logger
        lg.record("train/cost", entry["cost_mean"])
        for c, (cost, kl) in enumerate(zip(entry["cost"], entry["kl"])):  # per condition
            lg.record(f"condition/cost_{c}", float(cost))
            lg.record(f"condition/kl_{c}", float(kl))
        lg.record("train/kl", float(np.mean(entry["kl"])))
        lg.record("train/eta", float(np.mean(entry["eta"])))
        lg.record("train/step_mult", float(np.mean(entry["step_mult"])))
        lg.record("train/dropped_samples", entry.get("dropped_samples", 0))
        if "policy_loss" in entry:
            lg.record("train/policy_loss", entry["policy_loss"])
        for key, value in entry.items():  # what evaluation callbacks added (held_out_success,
            # eval_speed, train_success, best_iteration, ...)
            if key.startswith(("held_out_", "eval_", "train_", "best_")) and value is not None:
                lg.record(f"eval/{key.removeprefix('eval_')}", value)
        lg.record("time/iteration_s", entry.get("iteration_s", 0.0))
        for key in _TIME_SPLIT:
            lg.record(f"time/{key}", entry[key])
        lg.record("time/total_timesteps", int(self.num_timesteps))
        if (entry["iteration"] + 1) % log_interval == 0:
            lg.dump(step=self.num_timesteps)

    # -- policy -----------------------------------------------------------------------------------
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The network alone: actions for observations (obs_dim,) or (B, obs_dim).

        Deterministic: the mean (clipped to the control limits, mapped to the env's actions);
        otherwise a sample of the policy's Gaussian. Without ``time_input`` the policy is
        memoryless and ``state`` comes back unchanged; with it, ``state`` holds each env's
        time index as for :class:`~gpslab.algos.ILQR` (None: 0; returned incremented;
        ``episode_start`` resets it)."""
        if self.policy is None:
            raise ValueError("the model has no policy yet")
        obs = np.asarray(observation, dtype=float)
        single = obs.ndim == 1
        obs2 = np.atleast_2d(obs)
        if obs2.ndim != 2 or obs2.shape[1] != self.obs_dim:
            raise ValueError(f"observation must have shape ({self.obs_dim},) or (B, "
                             f"{self.obs_dim}), got {obs.shape}")
        if not np.all(np.isfinite(obs2)):
            raise ValueError("observation contains non-finite entries (NaN or inf)")
        if self.settings.time_input:
            t = _time_indices(state, episode_start, obs2.shape[0])
            inp, state = self._with_time(obs2, np.minimum(t, self.horizon)), t + 1
        else:
            inp = obs2
        u = self.policy.act(inp) if deterministic else self.policy.sample(inp, self.rng)
        u = np.clip(u, self.action_low, self.action_high)
        a = self.controls_to_actions(u)
        space = getattr(self.env, "action_space", None) if self.env is not None else None
        if getattr(space, "dtype", None) is not None and np.issubdtype(space.dtype, np.floating):
            a = np.clip(a.astype(space.dtype), space.low, space.high)
        return (a[0] if single else a), state

    def summary(self) -> dict[str, Any]:
        last = self.history[-1] if self.history else {}
        return {"iterations": len(self.history), "final_cost": last.get("cost_mean"),
                "initial_cost": self.history[0]["cost_mean"] if self.history else None,
                "env_steps": int(self.num_timesteps),
                "init_transitions": int(getattr(self, "init_transitions", 0)),
                "dropped_samples": sum(int(h.get("dropped_samples", 0)) for h in self.history),
                "horizon": int(self.horizon)}
