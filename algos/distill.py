"""``algo=distill``: a teacher that sees the simulator's state, distilled into a student network
that sees only what the robot senses (DAgger, Ross et al. 2011, with DART's action noise).

    model = Distill("gpslab/SUPERball-MJCF-v0", env_kwargs={"obs": "robot"}, seed=0)
    model.learn()
    action, _ = model.predict(obs)          # obs: the robot's own observation

Each round collects ``episodes`` episodes in the env (reset faces cycled; the goal bearing an
offset drawn within ``goal_offset`` of the direction of travel (``goal_relative``, so the robot
is taught sustained turns as :class:`~gpslab.envs.superball.goals.Waypoints` with ``max_turn``
asks for them) or of the reset pose's rolling direction, redrawn at random steps), executing the teacher's
action with probability ``beta_decay ** round`` and the student's otherwise, with action noise;
every visited state is labelled with the teacher's action on its privileged observation
(``env.unwrapped.privileged_observation()``: the ``"state"`` observation in the current goal
frame); the student is refitted on all rows so far (DAgger's aggregate). Env steps are counted
where the env is stepped (a counting wrapper), and ``num_timesteps`` reads that count.

The student is a :class:`~gpslab.algos.mdgps.policy.GaussianMLPPolicy` on the env's own
observation, outputting normalised actions. Seeds make a run reproducible (the env's resets,
goals, noise and the fits all draw from ``seed``). The run keeps no checkpoint: a round is
minutes.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from gpslab.algos.base import BaseAlgorithm
from gpslab.algos.distill_settings import DistillSettings
from gpslab.algos.registry import load_policy
from gpslab.algos.sb3_warm_start import StepCounter
from gpslab.envs.superball.goals import travel_direction
from gpslab.state_feedback import as_rows

__all__ = ["Distill", "DistillSettings"]


class Distill(BaseAlgorithm, name="distill"):
    """DAgger from a privileged teacher (see the module docstring).

    Parameters
    ----------
    env : a SUPERball env (or its id) whose unwrapped env has ``privileged_observation`` and
        ``set_heading``; its observation is the student's.
    settings : DistillSettings, optional (``**overrides`` change single options).
    seed, verbose, log_dir : as :class:`~gpslab.algos.base.BaseAlgorithm`.

    Attributes
    ----------
    policy : GaussianMLPPolicy or None (before the first fit)
    history : list of dict, one per round (rows, env steps, the fit's loss, the speed along
        the goal and the teacher's share of the executed actions).
    """

    settings_class = DistillSettings
    simulator_optional = True
    needs_state_differences = False
    progress_unit = "rounds"

    def __init__(self, env: Any = None, settings: DistillSettings | None = None, *,
                 env_kwargs: dict | None = None, seed: int | None = None, verbose: int = 0,
                 log_dir: str | None = None, tensorboard_log: str | None = None,
                 _init_setup_model: bool = True, **overrides: Any):
        super().__init__(env, env_kwargs=env_kwargs, seed=seed, verbose=verbose,
                         tensorboard_log=tensorboard_log, log_dir=log_dir)
        s = settings if settings is not None else DistillSettings()
        self.settings = s.replace(**overrides) if overrides else s
        self.policy = None
        self.history: list[dict[str, Any]] = []
        self._rows_obs: list[np.ndarray] = []
        self._rows_act: list[np.ndarray] = []
        self._counter = None
        self._teacher = None
        self.obs_dim = self.act_dim = None
        if self.env is not None:
            u = self.env.unwrapped
            for attr in ("privileged_observation", "set_heading"):
                if not hasattr(u, attr):
                    raise ValueError(f"Distill needs an env with {attr} (a SUPERball env), got "
                                     f"{type(u).__name__}")
            # the reset poses roll along the env's heading at construction: goals are drawn
            # about it (or about the direction of travel, goal_relative)
            self._base_heading = float(np.arctan2(u.heading[1], u.heading[0]))
            self.obs_dim = int(np.prod(self.env.observation_space.shape))
            self.act_dim = int(np.prod(self.env.action_space.shape))
            self._counter = StepCounter(self.env)

    # -- the SB3 contract ------------------------------------------------------------------------
    @property
    def num_timesteps(self) -> int:
        """Env steps taken by :meth:`learn` (counted where the env is stepped)."""
        return self._num_timesteps + (self._counter.steps if self._counter is not None else 0)

    @num_timesteps.setter
    def num_timesteps(self, value: int) -> None:
        self._num_timesteps = int(value) - (self._counter.steps if self._counter else 0)

    def learn(self, total_timesteps: int | None = None, callback: Any = None,
              progress_bar: bool = False) -> Distill:
        """Run ``iterations`` DAgger rounds (``total_timesteps``: stop after the round that
        reaches that many env steps). ``callback``'s ``on_step`` runs once per round; False
        stops. Returns self."""
        if self.env is None:
            raise ValueError("this model has no environment; pass env= to load() to train it")
        s = self.settings
        if self._teacher is None:
            self._teacher = load_policy(s.expert)  # a shipped name or a file, no code run
        callback = self._init_callback(callback, progress_bar, total=s.iterations)
        callback.on_training_start(locals(), globals())
        for _ in range(s.iterations):
            r = len(self.history)
            t0 = time.perf_counter()
            stats = self._collect(s.beta_decay ** r)
            loss = self._fit()
            entry = dict(round=r, rows=int(sum(len(o) for o in self._rows_obs)),
                         env_steps=int(self.num_timesteps), fit_loss=loss,
                         time_s=time.perf_counter() - t0, **stats)
            self.history.append(entry)
            if self._logging:
                for k, v in entry.items():
                    self.logger.record(f"distill/{k}", v)
                self.logger.dump(step=int(self.num_timesteps))
            callback.update_locals(locals())
            if callback.on_step() is False:
                break
            if total_timesteps is not None and self.num_timesteps >= total_timesteps:
                break
        callback.on_training_end()
        return self

    def _collect(self, beta: float) -> dict[str, float]:
        """One round of episodes: (observation, teacher action) rows of every visited state."""
        s, env, rng = self.settings, self._counter, self.rng
        u = env.unwrapped
        base = self._base_heading
        window = max(1, int(round(3.0 / u.dt)))  # the direction of travel: the last 3 s
        obs_rows, act_rows, speeds, teacher_steps, n = [], [], [], 0, 0
        for e in range(s.episodes):
            face = s.faces[(len(self.history) * s.episodes + e) % len(s.faces)]
            obs, info = env.reset(seed=int(rng.integers(2**31)), options={"face": face})
            offset = rng.uniform(-s.goal_offset, s.goal_offset)
            trail = [info["centroid"][:2].copy()]
            progress, steps = 0.0, 0
            for _ in range(s.horizon):
                if rng.random() < s.goal_switch:
                    offset = rng.uniform(-s.goal_offset, s.goal_offset)
                ref = base  # until the robot has moved 0.5 m in the window
                if s.goal_relative:  # the goal turns with the robot: a sustained turn
                    d = travel_direction(trail, window)
                    if d is not None:
                        ref = float(np.arctan2(d[1], d[0]))
                u.set_heading(ref + offset)
                obs = u.current_observation()
                label = self._teacher_action(u.privileged_observation())
                obs_rows.append(np.asarray(obs, dtype=float))
                act_rows.append(label)
                use_teacher = self.policy is None or rng.random() < beta
                a = label if use_teacher else self._student_action(obs)
                teacher_steps += int(use_teacher)
                a = np.clip(a + s.action_noise * rng.standard_normal(a.shape), -1.0, 1.0)
                obs, _, terminated, truncated, info = env.step(a.astype(np.float32))
                progress += float(np.dot(info["centroid_velocity"][:2], u.heading)) * u.dt
                n, steps = n + 1, steps + 1
                trail.append(info["centroid"][:2].copy())
                if terminated or truncated:
                    break
            speeds.append(progress / (steps * u.dt))
        self._rows_obs.append(np.asarray(obs_rows))
        self._rows_act.append(np.asarray(act_rows))
        return dict(speed=float(np.mean(speeds)), teacher_share=teacher_steps / max(n, 1),
                    beta=float(beta))

    def _teacher_action(self, privileged: np.ndarray) -> np.ndarray:
        a, _ = self._teacher.predict(privileged, deterministic=True)
        return np.asarray(a, dtype=float).reshape(-1)

    def _student_action(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self.policy.inference(np.asarray(obs, float)[None])[0], -1.0, 1.0)

    def _fit(self) -> float:
        from gpslab.algos.mdgps.policy import GaussianMLPPolicy

        s = self.settings
        O, A = np.concatenate(self._rows_obs), np.concatenate(self._rows_act)
        if self.policy is None:
            self.policy = GaussianMLPPolicy(self.obs_dim, self.act_dim, hidden=s.hidden,
                                            activation=s.activation,
                                            seed=int(self.rng.integers(2**31)),
                                            action_low=-1.0, action_high=1.0)
        info = self.policy.fit(O, A, np.broadcast_to(np.eye(self.act_dim), (len(O),) +
                                                     (self.act_dim,) * 2),
                               iterations=s.policy_iterations, batch_size=s.batch_size,
                               lr=s.learning_rate, weight_decay=s.weight_decay,
                               seed=int(self.rng.integers(2**31)), renormalize=True)
        return float(info["loss"])

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The student's mean action (normalised, clipped to [-1, 1]) for observations
        (obs_dim,) or (B, obs_dim); ``state`` comes back unchanged (memoryless)."""
        if self.policy is None:
            raise ValueError("the model has no policy yet (learn() or load() first)")
        obs, single = as_rows("observation", observation)
        if obs.shape[1] != self.policy.obs_dim:
            raise ValueError(f"observation must have shape ({self.policy.obs_dim},) or (B, "
                             f"{self.policy.obs_dim}), got {np.shape(observation)}")
        a = np.clip(self.policy.inference(obs), -1.0, 1.0).astype(np.float32)
        return (a[0] if single else a), state

    def progress(self) -> dict[str, Any]:
        return {"done": len(self.history), "total": self.settings.iterations,
                "unit": self.progress_unit, "env_steps": int(self.num_timesteps)}

    def summary(self) -> dict[str, Any]:
        last = self.history[-1] if self.history else {}
        # final_cost: the last fit's imitation loss (mean squared action error, normalised
        # units), what DAgger minimises; what gps-train returns to a sweeper by default
        return {"env_steps": int(self.num_timesteps), "rounds": len(self.history),
                "rows": last.get("rows", 0), "fit_loss": last.get("fit_loss"),
                "final_cost": last.get("fit_loss"), "speed_last_round": last.get("speed")}

    # -- files -----------------------------------------------------------------------------------
    def _get_arrays(self) -> dict[str, np.ndarray]:
        if self.policy is None:
            raise ValueError("nothing to save: the model has no policy yet")
        return self.policy.to_arrays()

    def _extra_metadata(self) -> dict[str, Any]:
        return {"policy": self.policy.config(), "history": self.history}

    def _set_arrays(self, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
        from gpslab.algos.mdgps.policy import GaussianMLPPolicy

        results = metadata.get("results") or {}
        self.policy = GaussianMLPPolicy.from_arrays(results["policy"], arrays)
        self.history = list(results.get("history") or [])
        if self.obs_dim is not None and self.obs_dim != self.policy.obs_dim:
            raise ValueError(f"the env's observation has {self.obs_dim} entries, the policy "
                             f"takes {self.policy.obs_dim}")
