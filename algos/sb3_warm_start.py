"""The behaviour-cloning warm start of gpslab's SB3 baselines (``algo.bc_episodes``): give a
direct-policy-search method the knowledge MDGPS starts from (on SUPERball: the scripted gait)
without changing its task.

:func:`teacher_rollouts` runs the teacher through a training copy of the env (the experiment's
conditions, the training episode length) and counts its env steps where the copy is stepped
(:class:`StepCounter`); :func:`clone` regresses the policy's mean action on the teacher's
(full-batch Adam). :meth:`gpslab.algos.sb3_base.SB3Algorithm.learn` calls both before the first
update and adds the counted steps to SB3's env-step count, so learning curves and budgets
include them; SAC also keeps the teacher's transitions in its replay buffer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

__all__ = ["StepCounter", "TeacherData", "clone", "make_teacher", "teacher_rollouts"]


class StepCounter(gymnasium.Wrapper):
    """Counts the env's ``step`` calls (``steps``)."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        self.steps = 0

    def step(self, action):
        self.steps += 1
        return self.env.step(action)


def make_teacher(name: str, env: gymnasium.Env):
    """The teacher ``name`` bound to ``env``: ``"gait"``, SUPERball's scripted gait (a plain
    SUPERball env only: on the gait-residual env the gait is already the zero action)."""
    if name != "gait":
        raise ValueError(f"bc_teacher must be 'gait', got {name!r}")
    from gpslab.envs.superball import ScriptedGait, SuperballEnv
    from gpslab.envs.superball.residual import GaitResidual

    e = env
    while isinstance(e, gymnasium.Wrapper):
        if isinstance(e, GaitResidual):
            raise ValueError("bc_teacher='gait' on the gait-residual env: its zero action is "
                             "already the gait; use bc_episodes=0 there")
        e = e.env
    if not isinstance(env.unwrapped, SuperballEnv):
        raise ValueError(f"bc_teacher='gait' needs the SUPERball env, got "
                         f"{type(env.unwrapped).__name__}")
    return ScriptedGait(env)


@dataclass
class TeacherData:
    """The teacher's transitions: observations, actions (env units), rewards, next
    observations, terminated/truncated flags, and the env steps they took."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    steps: int


def teacher_rollouts(env: gymnasium.Env, teacher_name: str, episodes: int,
                     seed: int | None) -> TeacherData:
    """``episodes`` episodes of the teacher on ``env`` (a training copy), the first reset
    seeded with ``seed``; on a :class:`~gpslab.algos.sb3_base.ConditionResets` copy the
    episodes start from its conditions in turn (12 episodes on 6 belt faces: two each), so
    that every condition is demonstrated."""
    counted = StepCounter(env)
    teacher = make_teacher(teacher_name, counted)
    rows: dict[str, list] = {k: [] for k in ("obs", "actions", "rewards", "next_obs",
                                             "terminated", "truncated")}
    starts = getattr(env, "reset_options", None)  # ConditionResets: each in turn, not drawn
    for k in range(episodes):
        opts = None if not starts else starts[k % len(starts)]
        obs, _ = counted.reset(seed=seed if k == 0 else None, options=opts)
        teacher.reset()
        done = False
        while not done:
            action = teacher(obs)
            nxt, reward, term, trunc, _ = counted.step(action)
            for key, v in zip(rows, (obs, action, reward, nxt, term, trunc)):
                rows[key].append(v)
            obs, done = nxt, bool(term or trunc)
    return TeacherData(*(np.asarray(rows[k]) for k in rows), steps=counted.steps)


def clone(mean_action, params, obs: np.ndarray, targets: np.ndarray, *, steps: int,
          learning_rate: float, seed: int | None) -> dict[str, float]:
    """Full-batch Adam on the mean squared error between ``mean_action(obs)`` (a torch
    function of the policy) and ``targets``; returns the loss before and after."""
    import torch

    if seed is not None:
        torch.manual_seed(seed)
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(targets, dtype=torch.float32)
    opt = torch.optim.Adam(params, lr=learning_rate)

    def loss_now() -> Any:
        return torch.mean((mean_action(x) - y) ** 2)

    with torch.no_grad():
        before = float(loss_now())
    for _ in range(steps):
        opt.zero_grad()
        loss = loss_now()
        loss.backward()
        opt.step()
    with torch.no_grad():
        after = float(loss_now())
    return {"loss_before": before, "loss_after": after}
