"""A scripted rolling gait for SUPERball: the baseline a learned policy must beat.

SUPERball's 12 actuated cables run along a *belt*: the closed cycle of 12 faces (six closed
belt faces alternating with six open faces, :attr:`Topology.belt_cycle`) around the axis through
the two all-passive faces. Rolling along the belt is rolling about that axis, so the robot moves
in a straight line. Each closed belt face has two actuated cables, one shared with the open face
behind it in the cycle and one with the open face ahead.

The rule (found by simulating every single and paired contraction from a resting belt face):
contracting the actuated cable a belt face shares with the face *behind* it pulls the rear
corner in and tips the centre of mass over the front edge; the robot flops onto the open face
ahead and, with the momentum, on to the next closed belt face, two belt steps per contraction.
The gait is therefore a fixed cyclic contraction sequence (cable ``c_k`` for the k-th belt face)
that is *triggered by which face is down*: while closed belt face ``F`` is on the ground it
commands ``contraction`` (default: the shortest rest length) on ``F``'s rear actuated cable and
the nominal rest length on all others; on an open face it keeps the previous command; on a
passive face it commands nominal rest lengths (it cannot roll from there). The cycle runs in the
positive sense of the belt (the other sense does not roll with one-cable contractions: the
six-bar is chiral), and the env's resting poses are turned so that this sense rolls along the
env's ``heading``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ScriptedGait"]


class ScriptedGait:
    """Face-triggered open-loop contraction sequence that rolls SUPERball along its belt.

    Parameters
    ----------
    env : SuperballEnv (or a wrapper of one)
        The gait reads which face is on the ground from ``env.unwrapped`` (a fixed rule on the
        env's state, not a learned policy).
    contraction : float, m, optional
        Rest length commanded on the contracted cable (default: the range's minimum).

    ``predict(observation, state=None, episode_start=None, deterministic=True)`` follows the
    stable-baselines3 contract for a single (non-vectorised) env and returns the normalised
    action (m,) float32 and the recurrent state (the last commanded rest lengths (m,), m).
    """

    def __init__(self, env, contraction: float | None = None):
        self.env = env.unwrapped
        e = self.env
        lo, hi = e.params.rest_length_range
        self.contraction = float(lo if contraction is None else contraction)
        if not lo <= self.contraction <= hi:
            raise ValueError(f"contraction must lie in rest_length_range "
                             f"{e.params.rest_length_range}, got {contraction!r}")
        topo = e.sb.topology
        cyc = [int(t) for t in topo.belt_cycle]
        slot = {int(c): j for j, c in enumerate(e.sb.active_cables)}
        self.rule: dict[int, int] = {}
        """Closed belt face -> index (into the actuated cables) of the cable to contract."""
        for i, f in enumerate(cyc):
            if f >= 8:
                continue
            behind = cyc[(i - 1) % 12]
            shared = set(topo.triangle_cables(f)) & set(topo.triangle_cables(behind))
            (cable,) = shared
            self.rule[f] = slot[cable]
        self.nominal = e.nominal_rest.copy()
        self._state = None

    def target_rest_lengths(self, triangle: int, previous: np.ndarray | None = None) -> np.ndarray:
        """Commanded rest lengths (m,) in m with ``triangle`` (0-19) on the ground."""
        if triangle in self.rule:
            tgt = self.nominal.copy()
            tgt[self.rule[triangle]] = self.contraction
            return tgt
        if triangle >= 8 and previous is not None:  # open face: mid-flop, keep the command
            return np.array(previous, dtype=float)
        return self.nominal.copy()

    def predict(self, observation=None, state=None, episode_start=None, deterministic=True):
        """Action for the env's current state: ``(action (m,) float32, state (m,))``."""
        e = self.env
        if episode_start is not None and np.any(episode_start):
            state = None
        tgt = self.target_rest_lengths(e.ground_triangle(), state)
        if e.action_mode == "rest_length":
            u = tgt
        else:
            vmax = e.params.motor_speed
            u = np.clip((tgt - e.data.act[: e.action_dim]) / e.dt, -vmax, vmax)
        return e.control_to_action(u).astype(np.float32), tgt

    def __call__(self, observation):
        """Stateful shortcut: the action for the env's current state (keeps its own memory)."""
        action, self._state = self.predict(observation, self._state)
        return action

    def reset(self) -> None:
        """Forget the last command (call at episode start when using ``__call__``)."""
        self._state = None
