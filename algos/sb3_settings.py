"""The options every stable-baselines3 baseline of gpslab shares (:class:`SB3Settings`, the base
of :class:`~gpslab.algos.ppo_settings.PPOSettings` and
:class:`~gpslab.algos.sac_settings.SACSettings`): the episode length, the budget, the env
copies, the learning-curve and checkpoint periods, and the behaviour-cloning warm start.

Light on purpose (no torch, no stable-baselines3), as every settings module.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from gpslab.settings import Settings, check_choice, check_float, check_int

__all__ = ["ACTIVATIONS", "BC_TEACHERS", "SB3Settings", "check_network"]

#: activation names -> torch.nn class names
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU"}
#: teachers of the behaviour-cloning warm start (``bc_teacher``)
BC_TEACHERS = ("gait",)


@dataclasses.dataclass(frozen=True)
class SB3Settings(Settings):
    """Options shared by gpslab's SB3 baselines.

    Attributes
    ----------
    horizon : int or None
        Episode length in env steps (the env's ``horizon`` follows it in the configs); None: the
        env's own.
    total_timesteps : int >= 1
        Env steps of training (``learn()`` without an argument), counted by SB3 where the
        vectorised env is stepped (the warm start's steps included).
    n_envs : int >= 1
        Parallel copies of the env (a ``DummyVecEnv``: one process, stepped in turn).
    eval_freq : int >= 0
        Env steps between two evaluations of the learning curve (0: only after training).
    checkpoint_freq : int >= 0
        Env steps between two checkpoints of the run (0: none).
    bc_episodes : int >= 0
        Behaviour-cloning warm start: before the first update, run the teacher for this many
        training episodes (from the experiment's conditions, through a training copy of the
        env; their env steps count towards ``total_timesteps``) and regress the policy's mean
        action on the teacher's (0, the default: no warm start).
    bc_teacher : "gait"
        The teacher: SUPERball's :class:`~gpslab.envs.superball.ScriptedGait`.
    bc_steps : int >= 1
        Adam steps of the regression (full batch).
    bc_learning_rate : float > 0
    """

    horizon: int | None = None
    total_timesteps: int = 1_000_000
    n_envs: int = 1
    eval_freq: int = 50_000
    checkpoint_freq: int = 1
    bc_episodes: int = 0
    bc_teacher: Literal["gait"] = "gait"
    bc_steps: int = 3000
    bc_learning_rate: float = 1e-3

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        put(self, "horizon", check_int("horizon", self.horizon, 1, optional=True))
        for name in ("total_timesteps", "n_envs", "bc_steps"):
            put(self, name, check_int(name, getattr(self, name), 1))
        for name in ("eval_freq", "checkpoint_freq", "bc_episodes"):
            put(self, name, check_int(name, getattr(self, name), 0))
        put(self, "bc_teacher", check_choice("bc_teacher", self.bc_teacher, BC_TEACHERS))
        put(self, "bc_learning_rate", check_float("bc_learning_rate", self.bc_learning_rate,
                                                  low=0.0, low_open=True))


def check_network(s) -> None:
    """Check and normalise settings ``s``'s ``net_arch`` (a tuple of widths >= 1) and
    ``activation`` (a key of :data:`ACTIVATIONS`): the networks of every SB3 baseline."""
    h = s.net_arch
    if isinstance(h, (str, bytes)) or not hasattr(h, "__iter__"):
        raise ValueError(f"net_arch must be a list of layer widths, got {h!r}")
    object.__setattr__(s, "net_arch", tuple(check_int(f"net_arch[{i}]", v, 1)
                                            for i, v in enumerate(h)))
    object.__setattr__(s, "activation", check_choice("activation", s.activation,
                                                     tuple(ACTIVATIONS)))
