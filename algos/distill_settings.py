"""Settings of :class:`gpslab.algos.Distill` (a privileged teacher distilled into a student
network on the robot's own observation, DAgger): every option's default, type and range, once.

Light on purpose (no torch): the Hydra configs import it to register ``algo/distill_settings``.
"""

from __future__ import annotations

import dataclasses

from gpslab.settings import Settings, check_bool, check_float, check_int, register

__all__ = ["DistillSettings", "register_configs"]


@dataclasses.dataclass(frozen=True)
class DistillSettings(Settings):
    """Options of :class:`gpslab.algos.Distill`.

    Attributes
    ----------
    expert : str
        The teacher (DAgger's expert): a shipped name (``gpslab.policies.names()``) or a policy
        file. It acts on the privileged ``"state"`` observation of the same physics in the
        current goal frame (``SuperballEnv.privileged_observation``).
    iterations : int >= 1
        DAgger rounds: collect episodes, relabel every visited state with the teacher, refit.
    episodes : int >= 1
        Episodes per round (their reset faces cycle through ``faces``).
    horizon : int >= 1
        Env steps per episode.
    beta_decay : float in [0, 1]
        The executed action is the teacher's with probability ``beta_decay ** round`` (round 0:
        the teacher only), else the student's (DAgger's mixture).
    action_noise : float >= 0
        Std of Gaussian noise added to the executed action (normalised units): states off the
        teacher's own path get labels too (DART).
    goal_offset : float >= 0, rad
        Each goal's offset, drawn uniformly within this, from the robot's direction of travel
        (its displacement over the last 3 s; ``goal_relative``) or from the reset pose's
        rolling direction.
    goal_relative : bool
        Goals relative to the direction of travel (default): the goal turns with the robot,
        so sustained turns are demonstrated.
    goal_switch : float in [0, 1]
        Per-step probability of drawing a new goal bearing (a policy must follow new goals).
    faces : tuple of int
        The reset faces, cycled (default: SUPERball's six belt faces).
    hidden : tuple of int; activation : "relu" | "tanh"
        The student network.
    policy_iterations, batch_size : int >= 1; learning_rate : float > 0; weight_decay >= 0
        The fit after each round (Adam steps on all rows gathered so far).
    """

    expert: str = "superball_mdgps"
    iterations: int = 6
    episodes: int = 12
    horizon: int = 300
    beta_decay: float = 0.5
    action_noise: float = 0.1
    goal_offset: float = 0.35
    goal_switch: float = 0.01
    goal_relative: bool = True
    faces: tuple[int, ...] = (0, 1, 2, 5, 6, 7)
    hidden: tuple[int, ...] = (128, 128, 128)
    activation: str = "relu"
    policy_iterations: int = 4000
    batch_size: int = 256
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        if not isinstance(self.expert, str) or not self.expert:
            raise ValueError(f"expert must be a shipped policy name or a file path, got "
                             f"{self.expert!r}")
        for name in ("iterations", "episodes", "horizon", "policy_iterations", "batch_size"):
            put(self, name, check_int(name, getattr(self, name), 1))
        for name, hi in (("beta_decay", 1.0), ("goal_switch", 1.0), ("action_noise", None),
                         ("goal_offset", None), ("weight_decay", None)):
            put(self, name, check_float(name, getattr(self, name), low=0.0, high=hi))
        put(self, "learning_rate", check_float("learning_rate", self.learning_rate, low=0.0,
                                               low_open=True))
        put(self, "goal_relative", check_bool("goal_relative", self.goal_relative))
        faces = tuple(check_int("faces", f, 0) for f in self.faces)
        if not faces or max(faces) > 7:
            raise ValueError(f"faces must name reset faces 0-7 (at least one), got "
                             f"{self.faces!r}")
        put(self, "faces", faces)
        put(self, "hidden", tuple(check_int("hidden", h, 1) for h in self.hidden))
        if self.activation not in ("relu", "tanh"):
            raise ValueError(f"activation must be 'relu' or 'tanh', got {self.activation!r}")


def register_configs() -> None:
    """Register ``algo/distill_settings`` (the defaults above plus ``name: distill``)."""
    register("algo", "distill_settings", DistillSettings, name="distill")
