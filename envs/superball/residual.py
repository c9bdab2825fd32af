"""SUPERball with the scripted gait built in: the policy's action is a correction to the gait.

``gymnasium.make("gpslab/SUPERball-gait-residual-v0", **kwargs)`` makes
:class:`SuperballGaitResidualEnv`, a :class:`GaitResidual` around
:class:`~gpslab.envs.superball.SuperballEnv` (``kwargs`` are the env's, plus
``residual_scale``). Each step commands ``clip(gait + residual_scale * action, -1, 1)`` in the
env's normalised action units, where ``gait`` is :class:`~gpslab.envs.superball.ScriptedGait`'s
action for the current state: a zero action rolls exactly as the gait does. This is the
"residual policy" way of giving a direct-policy-search baseline the knowledge MDGPS starts from
(its iteration 0 is the gait's rollout); the observation, reward and episode are the env's.

The wrapper changes only ``step``'s action; the simulator interface of the env inside
(``env.unwrapped``: ``step_state``, ``rollout``) is the plain SUPERball's, so the algorithms that
plan on it (iLQR, MPC, MDGPS) refuse this id (``steps_differ``); PPO and SAC step the env.
"""

from __future__ import annotations

import gymnasium
import numpy as np

from gpslab.envs.superball.env import SuperballEnv
from gpslab.envs.superball.gait import ScriptedGait
from gpslab.validation import check_positive

__all__ = ["GaitResidual", "SuperballGaitResidualEnv", "without_residual"]


class GaitResidual(gymnasium.Wrapper):
    """Actions are corrections to the scripted gait's (see the module docstring).

    Parameters
    ----------
    env : SuperballEnv (or a wrapper of one)
    residual_scale : float > 0
        Normalised action units per unit of the policy's action (1: the policy can command any
        rest length from the gait's).
    """

    #: ``step`` does not act as the simulator inside would (algorithms that plan on it refuse)
    steps_differ = True

    def __init__(self, env: gymnasium.Env, residual_scale: float = 1.0):
        super().__init__(env)
        self.residual_scale = float(check_positive("residual_scale", residual_scale))
        self.gait = ScriptedGait(env)

    def reset(self, **kwargs):
        self.gait.reset()
        return self.env.reset(**kwargs)

    def step(self, action):
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("action contains non-finite entries (NaN or inf)")
        base = self.gait(None)  # the gait reads which face is down from the env's state
        return self.env.step(np.clip(base + self.residual_scale * a, -1.0, 1.0))


class SuperballGaitResidualEnv(GaitResidual):
    """The env of ``gpslab/SUPERball-gait-residual-v0``: :class:`GaitResidual` around
    ``SuperballEnv(**kwargs)``."""

    def __init__(self, residual_scale: float = 1.0, **kwargs):
        super().__init__(SuperballEnv(**kwargs), residual_scale=residual_scale)


def without_residual(env: gymnasium.Env) -> gymnasium.Env:
    """``env`` with its :class:`GaitResidual` layer (and the wrappers around it) taken off: the
    env on which the plain gait, or a plain policy, acts; ``env`` itself when it has none."""
    e = env
    while isinstance(e, gymnasium.Wrapper):
        if isinstance(e, GaitResidual):
            return e.env
        e = e.env
    return env
