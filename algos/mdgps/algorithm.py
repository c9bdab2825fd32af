"""Mirror Descent Guided Policy Search (Montgomery & Levine 2016) with unknown dynamics
(Levine & Abbeel 2014): thesis chapter 4, Algorithm 3.

One iteration (:meth:`MDGPS.iteration`) reads like the paper, one named step each::

    _sample_conditions   samples of the local controllers (or the network), every condition
                                                                        # Alg. 3 line 2
    _fit_dynamics        per-step linear-Gaussian dynamics with the GMM prior, the cost
                         expanded about each condition's mean sample    # line 3
    _first_s_step        iteration 0 only: the network first fits the initial controllers
    _linearize_policies  p_bar, the network's linear-Gaussian approximation, MDGPS's
                         reference for the C-step
    _update_step_sizes   Montgomery & Levine's rule: predicted vs actual improvement
    _c_step              controllers = argmin cost s.t. KL(p || p_bar) <= kl_step * step_mult
                                                                        # line 4
    _s_step              network = fit to the controllers' means at the sampled states, weighted
                         by their precisions                            # line 5
    _update_duals        Algorithm 3's lambda += alpha KL (with ``dual_variables``)  # line 6

With ``teacher="mpc"`` (:class:`~gpslab.algos.mdgps.mpc_guide.MPCTeacher`) an iteration is
instead: sample (the network's own closed loop after iteration 0) -> ``_relabel`` (MPC's
control at every visited state) -> ``_fit_teacher`` (the network fitted to every relabelled
state so far, DAgger's aggregate).

Two counts are kept (``summary``, every log entry): ``rollout_transitions``, the samples of
the system (what a robot would spend), and ``planning_transitions``, the simulator queries of
planners, MPC and iLQR; ``num_timesteps`` is their sum.

The steps share one :class:`~gpslab.algos.mdgps.iteration.IterationData`. The network acts on
the env's observations, the local controllers on the full simulator state. ``predict`` runs
the network alone (no controller, no planner, no model).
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
from gpslab.algos.mdgps.init import condition_states, initial_controllers
from gpslab.algos.mdgps.iteration import TIME_SPLIT, IterationData, record
from gpslab.algos.mdgps.linearization import linearize_network
from gpslab.algos.mdgps.mpc_guide import MPCGuided
from gpslab.algos.mdgps.settings import MDGPSSettings
from gpslab.algos.mdgps.traj_opt import (
    CStepError,
    TrajInfo,
    c_step,
    expected_cost,
    in_frame,
    kl_per_step,
    s_step_targets,
    step_change,
)
from gpslab.lq import LinearGaussianController, quadratize_cost
from gpslab.sampling import Samples, sample, simulation_context, usable_rows
from gpslab.state_feedback import as_rows, env_actions, time_indices
from gpslab.validation import resolve_horizon

__all__ = ["MDGPS"]


class MDGPS(MPCGuided, MDGPSPersistence, BaseAlgorithm, name="mdgps"):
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
        Written (atomically, pickle-free) after every iteration; :meth:`resume` continues it.
    """

    settings_class = MDGPSSettings
    checkpoint_file = "checkpoint.safetensors"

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
        self._log_rows = 0  # progress.csv rows written (a resumed run keeps them)
        self.planning_transitions = 0  # planners' and MPC's queries (the rest are rollouts)
        self.init_transitions = self.init_planning_transitions = 0
        self._teacher = None
        sim = self.sim
        if sim is None:
            return
        self.state_dim, self.action_dim = int(sim.state_dim), int(sim.action_dim)
        self.action_low = np.asarray(sim.action_low, dtype=float).reshape(self.action_dim)
        self.action_high = np.asarray(sim.action_high, dtype=float).reshape(self.action_dim)
        self.horizon = resolve_horizon(s.horizon, sim, self.env)
        # a loaded model takes its conditions from the file (here: the current state's shape)
        self.x0s = condition_states(conditions, self.env, sim, self.seed) if _init_setup_model \
            else sim.get_state()[None]
        obs = dyn.observe(sim, self.x0s[:1])
        self.obs_dim = int(obs.shape[-1])  # the env's observation; the network may add time
        if _init_setup_model:
            self._setup_model()

    @classmethod
    def from_config(cls, cfg: Any, env: Any, *, run_dir: str | os.PathLike | None = None):
        """MDGPS of a composed ``gps-train`` config: ``cfg.algo`` as its settings, the
        experiment's ``conditions`` (:func:`gpslab.algos.config.build_conditions`)."""
        from gpslab.algos.config import algo_settings, build_conditions, construct

        return construct(cls, env, algo_settings(cfg, cls), cfg, run_dir,
                         conditions=build_conditions(cfg, env))

    def progress(self) -> dict[str, Any]:
        return {"done": int(self.iteration_count), "total": int(self.settings.iterations),
                "unit": "iterations", "env_steps": int(self.num_timesteps)}

    # -- setup ------------------------------------------------------------------------------------
    def _canonical(self, x: np.ndarray) -> np.ndarray:
        """States moved by the env's ``canonical_state`` (its symmetries), if it has one."""
        fn = getattr(self.sim, "canonical_state", None)
        return np.asarray(fn(x) if callable(fn) else x, dtype=float)

    @property
    def n_given_conditions(self) -> int:
        """Conditions given by the user (the rest, with ``continue_conditions``, continue)."""
        C = self.x0s.shape[0]
        return C // 2 if self.settings.continue_conditions else C

    def _continue(self, run: Samples, keep: np.ndarray) -> None:
        """Continuing conditions start where sample 0 of their source condition just ended
        (its first sample that did not diverge)."""
        C0 = self.n_given_conditions
        if self.settings.continue_conditions:
            first = np.argmax(keep[:C0], axis=1)
            self.x0s[C0:] = self._canonical(run.x[np.arange(C0), first, -1])

    def _setup_model(self) -> None:
        from gpslab.algos.mdgps.policy import GaussianMLPPolicy

        s, C, T, m = self.settings, self.x0s.shape[0], self.horizon, self.action_dim
        self._setup_sampler()
        self.policy = GaussianMLPPolicy(self.obs_dim + int(s.time_input), m, hidden=s.hidden,
                                        activation=s.activation, seed=self.seed,
                                        action_low=self.action_low,
                                        action_high=self.action_high)
        before = self.num_timesteps
        ctrls, spent, self.init_info = initial_controllers(self.sim.sim, self.x0s, T, s,
                                                           seed=self.seed, counted=self.sim)
        self.sim.record(spent)  # the initial controllers' planners and iLQR runs
        self.planning_transitions += spent
        if s.continue_conditions:
            # one more condition per given one, starting where its reference ends (then, every
            # iteration, where its sample 0 ended: _continue)
            self.x0s = np.concatenate([self.x0s, self._canonical(
                np.stack([ctrl.x_ref[-1] for ctrl in ctrls]))])
            more, spent2, info2 = initial_controllers(self.sim.sim, self.x0s[len(ctrls):], T, s,
                                                      seed=self.seed, counted=self.sim)
            self.sim.record(spent2)
            self.planning_transitions += spent2
            ctrls, self.init_info = ctrls + more, self.init_info + info2
            C = self.x0s.shape[0]
        self.init_transitions = self.num_timesteps - before
        self.init_planning_transitions = self.planning_transitions
        self.controllers: list[LinearGaussianController] = ctrls
        self._setup_teacher()
        self._train_rng = np.random.default_rng(self.seed)
        self._iterations_left = None
        self.eta = np.ones(C)
        self.step_mult = np.ones(C)
        self.dual = np.ones((C, T))
        self._prev: list[tuple[TrajInfo, float] | None] = [None] * C
        self._setup_priors()

    # -- the steps of an iteration ----------------------------------------------------------------
    def iteration(self, rng: np.random.Generator) -> dict[str, Any]:
        """One MDGPS iteration (module docstring); returns its log entry."""
        it = IterationData(self.iteration_count, rng)
        with it.timed("sampling_s"):
            self._sample_conditions(it)         # Alg. 3 line 2
        if self._teacher is not None:           # teacher="mpc" (module docstring)
            with it.timed("teacher_s"):
                self._relabel(it)
            with it.timed("s_step_s"):
                self._fit_teacher(it)
            self.iteration_count += 1
            return it.entry(self.step_mult, self.num_timesteps, self.planning_transitions)
        with it.timed("dynamics_s"):
            self._fit_dynamics(it)              # line 3
        with it.timed("s_step_s"):
            self._first_s_step(it)
        with it.timed("policy_linearization_s"):
            self._linearize_policies(it)
            self._update_step_sizes(it)
        with it.timed("c_step_s"):
            self._c_step(it)                    # line 4
        with it.timed("s_step_s"):
            self._s_step(it)                    # line 5
            self._update_duals(it)              # line 6
        self.iteration_count += 1
        return it.entry(self.step_mult, self.num_timesteps, self.planning_transitions)

    def _sample_conditions(self, it: IterationData) -> None:
        """Sample every condition (one batch); unwrap the usable samples into the continuous
        chart about their start, and move the continuing conditions' starts."""
        run, keep = self._sample(it.rng)
        X = np.full_like(run.x, np.nan)  # diverged samples stay NaN, and out of every fit
        for c in range(len(self.x0s)):
            X[c, keep[c]] = dyn.unwrap(run.x[c, keep[c]], self.sim.state_difference, self.x0s[c])
        self._continue(run, keep)
        it.X, it.U, it.keep, it.cost, it.x_raw = X, run.u, keep, run.cost, run.x

    def _fit_dynamics(self, it: IterationData) -> None:
        """Update the dynamics prior with this iteration's transitions, then fit each
        condition's dynamics from its samples alone (never the simulator's derivatives)."""
        X, U, keep = it.X, it.U, it.keep
        tuples = np.concatenate([X[:, :, :-1], U, X[:, :, 1:]], axis=-1)[keep]
        self._dyn_prior.update(tuples.reshape(-1, tuples.shape[-1]), n_trajectories=len(tuples))
        it.infos = self._condition_infos(it)

    def _condition_infos(self, it: IterationData) -> list[TrajInfo]:
        """Each condition's :class:`TrajInfo` fitted from its samples alone with the current
        dynamics prior (also how a checkpoint's previous models are rebuilt)."""
        infos = []
        for c in range(len(self.x0s)):
            Xc, Uc = it.samples(c)
            dynamics = dyn.fit_dynamics(Xc, Uc, prior=self._dyn_prior)
            n = Xc.shape[-1]
            x0_cov = np.cov(Xc[:, 0].T, bias=True).reshape(n, n) + 1e-6 * np.eye(n)
            infos.append(self._condition_info(dynamics, Xc.mean(axis=0), Uc.mean(axis=0),
                                              Xc[:, 0].mean(axis=0), x0_cov))
        return infos

    def _first_s_step(self, it: IterationData) -> None:
        """Iteration 0 of ``variant="mdgps"``: the network first fits the initial controllers,
        so that its linearisation is a reference worth staying near."""
        if self.settings.variant == "mdgps" and it.number == 0:
            self._fit_policy(it, weights=None)

    def _linearize_policies(self, it: IterationData) -> None:
        """The C-step's references: the network's linearisation about each condition's
        samples (``variant="mdgps"``), or the current controllers (``"trajopt"``)."""
        s = self.settings
        if s.variant != "mdgps":
            it.refs = list(self.controllers)
            return
        if s.policy_linearization == "regression":
            self._update_policy_prior(it)
        it.refs = [self._linearize_policy(it.samples(c)[0], it.infos[c])
                   for c in range(len(self.x0s))]

    def _update_step_sizes(self, it: IterationData) -> None:
        """Each condition's step multiplier by Montgomery & Levine's rule, against the
        previous iteration's model and its linearisation's expected cost there (kept for the
        next one, with the samples that rebuild the model: ``_last_samples``)."""
        s = self.settings
        if s.variant != "mdgps":
            return
        for c, (info, pol) in enumerate(zip(it.infos, it.refs)):
            obj = expected_cost(info, *in_frame(pol, info))
            if self._prev[c] is not None:
                mult = step_change(*self._prev[c], pol, obj) * self.step_mult[c]
                self.step_mult[c] = float(np.clip(mult, s.min_step_mult, s.max_step_mult))
            self._prev[c] = (info, obj)
        self._last_samples = (it.X, it.U, it.keep)

    def _c_step(self, it: IterationData) -> None:
        """New controllers, one condition at a time: the expected cost under the fitted
        dynamics, with mean KL per step from the reference at most kl_step * step_mult."""
        new = []
        for c, (info, ref) in enumerate(zip(it.infos, it.refs)):
            ref = in_frame(ref, info, self.sim.state_difference)
            try:
                res = c_step(info, ref, self.settings.kl_step * self.step_mult[c],
                             eta=self.eta[c], condition=c)
            except CStepError as exc:
                # no eta gave a positive definite Q_uu (in floating point: the KL term's
                # K' P K and -P K cancel for large network gains). The C-step's limit as eta
                # grows is the reference itself: keep it, say so, and count it in the log.
                warnings.warn(f"iteration {it.number}: {exc}; condition {c} keeps its "
                              f"reference this iteration", RuntimeWarning, stacklevel=3)
                it.kept.append(c)
                new.append(LinearGaussianController(*ref[:2], info.x_ref, info.u_ref, ref[2]))
                it.kl.append(0.0)
                it.eta.append(float(self.eta[c]))
                continue
            new.append(res.controller)
            self.eta[c] = res.eta
            it.kl.append(res.kl)
            it.eta.append(res.eta)
        self.controllers = new

    def _s_step(self, it: IterationData) -> None:
        """Fit the network to the new controllers (``variant="mdgps"``), each (condition,
        t) weighted by Algorithm 3's lambda with ``dual_variables``."""
        s = self.settings
        if s.variant == "mdgps":
            fit = self._fit_policy(it, self.dual if s.dual_variables else None, it.refs)
            it.policy_loss = float(fit["loss"])

    def _update_duals(self, it: IterationData) -> None:
        """Algorithm 3 line 6 (``dual_variables``): ``lambda_{i,t} += alpha KL(p_i pi_theta ||
        p_i)`` per step, the new network linearised about the same samples."""
        s = self.settings
        if s.variant != "mdgps" or not s.dual_variables:
            return
        for c, (info, ctrl) in enumerate(zip(it.infos, self.controllers)):
            pol = self._linearize_policy(it.samples(c)[0], info)
            kl_t = kl_per_step(info, in_frame(ctrl, info), in_frame(pol, info))
            self.dual[c] += s.dual_alpha * kl_t

    # -- pieces of the steps ----------------------------------------------------------------------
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
            if (s.on_policy or s.teacher == "mpc") and it > 0:
                pol = self.policy

                def act(x: np.ndarray, t: int) -> np.ndarray:
                    return pol.sample(self._inputs(x, t), rng)

                run = sample(self.sim, act, self.x0s, n_samples=S, horizon=T, step_costs=True)
            else:
                run = sample(self.sim, self.controllers, self.x0s, n_samples=S, noise=True,
                             seed=rng, step_costs=True)
        return run, usable_rows(run, min_per_condition=min(2, S), context=f"iteration {it}")

    def _condition_info(self, dynamics: dyn.LinearGaussianDynamics, x_ref: np.ndarray,
                        u_ref: np.ndarray, x0_mean: np.ndarray, x0_cov: np.ndarray) -> TrajInfo:
        """A condition's :class:`TrajInfo`: its fitted dynamics, reference x_ref (T+1, n),
        u_ref (T, m), start distribution and the task cost expanded about the reference."""
        return TrajInfo(dynamics.fx, dynamics.fu, dynamics.fc, dynamics.dyn_cov, x_ref, u_ref,
                        quadratize_cost(self.sim.cost, x_ref, u_ref), x0_mean, x0_cov,
                        self.action_low, self.action_high)

    def _update_policy_prior(self, it: IterationData) -> None:
        """The policy prior of ``policy_linearization="regression"``: rows ``[x_t, pi(x_t)]``
        of every usable sample under the current network."""
        T = self.horizon
        Xk = it.X[it.keep][:, :T]
        U_pol = self.policy.act(self._inputs(Xk, np.arange(T)).reshape(-1, self.policy.obs_dim))
        pts = np.concatenate([Xk, U_pol.reshape(Xk.shape[0], T, -1)], axis=-1)
        self._pol_prior.update(pts.reshape(-1, pts.shape[-1]), n_trajectories=Xk.shape[0])

    def _linearize_policy(self, Xc: np.ndarray, info: TrajInfo) -> LinearGaussianController:
        """The network's linear-Gaussian approximation about the condition's samples Xc
        (S_c, T+1, n) (:func:`~gpslab.algos.mdgps.linearization.linearize_network`)."""
        return linearize_network(self.policy.act, self._inputs, Xc, info.x_ref, self.policy.var,
                                 method=self.settings.policy_linearization,
                                 prior=self._pol_prior)

    def _fit_policy(self, it: IterationData, weights: np.ndarray | None,
                    refs: list[LinearGaussianController] | None = None) -> dict:
        """Fit the network to the controllers' means at the usable sampled states, each point
        weighted by its controller's precision (and by ``weights`` (C, T), when given).

        With ``s_step_targets="residual"`` and the C-step's references ``refs`` (the network's
        linearisations), the target is the network's own action plus the C-step's change,
        ``pi(o) + (mu_new(x) - mu_ref(x))``: the same as the controller's mean where the
        linearisation is exact, and no pull towards the linearisation's error where it is not.
        Returns :meth:`GaussianMLPPolicy.fit`'s record."""
        s, T, m, X = self.settings, self.horizon, self.action_dim, it.X
        cs, js = np.nonzero(it.keep)  # the rows
        obs = self._inputs(X[cs, js, :T], np.arange(T))  # (R, T, d_in)
        residual = refs is not None and s.s_step_targets == "residual"
        own = self.policy.act(obs.reshape(-1, obs.shape[-1])).reshape(len(cs), T, m) \
            if residual else None
        targets, prec = s_step_targets(self.controllers, X[cs, js, :T], cs,
                                       self.sim.state_difference,
                                       refs=refs if residual else None, own=own)
        w = None if weights is None else weights[cs].reshape(-1)  # each row's condition's dual
        return self.policy.fit(obs.reshape(-1, obs.shape[-1]), targets.reshape(-1, m),
                               prec.reshape(-1, m, m), iterations=s.policy_iterations,
                               batch_size=s.batch_size, lr=s.lr, weight_decay=s.weight_decay,
                               seed=int(it.rng.integers(2**31)), weights=w,
                               holdout=s.policy_holdout, patience=s.policy_patience)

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
            entry["iteration_s"] = sum(entry[k] for k in TIME_SPLIT)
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
        if self._logging:
            record(self.logger, entry, self.num_timesteps)
            if (entry["iteration"] + 1) % log_interval == 0:
                self.logger.dump(step=self.num_timesteps)
                self._log_rows += 1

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
        obs, single = as_rows("observation", observation)
        if obs.shape[1] != self.obs_dim:
            raise ValueError(f"observation must have shape ({self.obs_dim},) or (B, "
                             f"{self.obs_dim}), got {np.shape(observation)}")
        if self.settings.time_input:
            t = time_indices(state, episode_start, obs.shape[0])
            obs, state = self._with_time(obs, np.minimum(t, self.horizon)), t + 1
        u = self.policy.inference(obs) if deterministic else self.policy.sample(obs, self.rng)
        a = env_actions(self, u)
        return (a[0] if single else a), state

    def summary(self) -> dict[str, Any]:
        last = self.history[-1] if self.history else {}
        return {"iterations": len(self.history), "final_cost": last.get("cost_mean"),
                "initial_cost": self.history[0]["cost_mean"] if self.history else None,
                "env_steps": int(self.num_timesteps),
                "init_transitions": int(getattr(self, "init_transitions", 0)),
                "rollout_transitions": self.rollout_transitions,
                "planning_transitions": int(self.planning_transitions),
                "init": self.settings.init, "teacher": self.settings.teacher,
                "dropped_samples": sum(int(h.get("dropped_samples", 0)) for h in self.history),
                "horizon": int(self.horizon), **self._speeds()}
