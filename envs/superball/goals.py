"""Steering SUPERball to places: :class:`Waypoints` drives a course by setting the env's goal
heading at every step (pure pursuit on the course's segments), from the robot's own position
estimate when it has one.

    env = Waypoints(gymnasium.make("gpslab/SUPERball-MJCF-v0", obs="robot"),
                    [(8, 0), (8, 8), (0, 8), (0, 0)], radius=1.0)
    obs, info = env.reset(options={"face": 0})
    while True:
        action, _ = model.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:   # terminated: every waypoint reached
            break
    info["reached"], info["reached_time"]

A goal-conditioned policy needs nothing else: its observation is in the goal frame, so a new
heading is a new goal (:meth:`SuperballEnv.set_heading`).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from gpslab.validation import check_positive

__all__ = ["Waypoints", "pursuit_bearing", "travel_direction"]


def travel_direction(trail, steps: int, min_distance: float = 0.5) -> np.ndarray | None:
    """Unit (2,) direction of the displacement over the last ``steps`` positions of ``trail``
    (a list of (2,) m), or None when that displacement is under ``min_distance`` m (the robot
    has not moved enough to tell)."""
    d = np.asarray(trail[-1]) - np.asarray(trail[max(0, len(trail) - 1 - int(steps))])
    n = float(np.linalg.norm(d))
    return d / n if n >= min_distance else None


def pursuit_bearing(position: np.ndarray, start: np.ndarray, end: np.ndarray,
                    lookahead: float) -> np.ndarray:
    """Unit (2,) direction from ``position`` to the pure-pursuit point of segment
    ``start -> end`` (all (2,) m): the point ``lookahead`` m beyond the projection of
    ``position`` on the segment, clipped at ``end``. Cross-track errors thus turn the heading
    back towards the line by about ``atan(error / lookahead)``."""
    seg = end - start
    L = float(np.linalg.norm(seg))
    if L < 1e-9:
        d = end - position
    else:
        along = float(np.clip(np.dot(position - start, seg) / L, 0.0, L))
        carrot = start + seg / L * min(L, along + lookahead)
        d = carrot - position
    n = float(np.linalg.norm(d))
    return d / n if n > 1e-9 else (seg / L if L > 1e-9 else np.array([1.0, 0.0]))


class Waypoints(gym.Wrapper):
    """Drive a SUPERball env through waypoints by steering its goal heading.

    Parameters
    ----------
    env : a SUPERball env (or a wrapper of one) with ``set_heading``.
    waypoints : (K, 2) m, the course, relative to the robot's position at reset
        (``relative=True``, default) or in world coordinates.
    radius : m, a waypoint counts as reached within this distance (then the next one is the
        goal).
    lookahead : m, pure pursuit's look-ahead on the segment to the current waypoint.
    use_fix : steer from ``info["position_fix"]`` (the robot's noisy estimate, ``obs="robot"``)
        when the env gives one; else from the true centroid.
    terminate : end the episode (``terminated``) once the last waypoint is reached.
    max_turn : rad or None; the largest angle the goal heading may make with the robot's
        direction of travel (its displacement over the last ``travel_window`` s, from the same
        position source; while that is under 0.5 m, the last direction of travel known, at
        first the heading at reset, which the reset pose rolls along). A rolling
        policy that follows goals only near its travel direction then turns step by step
        instead of being asked for a bearing it cannot roll (None: the bearing itself).
    travel_window : s, see ``max_turn``.

    ``info`` gains ``waypoint`` (index of the current goal, K when done), ``reached`` (count),
    ``reached_time`` (s, per reached waypoint), ``distance`` (m, to the current goal, from the
    true centroid) and ``cross_track`` (m, true distance from the current segment's line).
    """

    def __init__(self, env, waypoints, *, radius: float = 1.0, lookahead: float = 3.0,
                 relative: bool = True, use_fix: bool = True, terminate: bool = True,
                 max_turn: float | None = None, travel_window: float = 3.0):
        super().__init__(env)
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) == 0 or not np.all(np.isfinite(wp)):
            raise ValueError(f"waypoints must be a non-empty (K, 2) array of finite numbers (m), "
                             f"got shape {wp.shape}")
        if not hasattr(env.unwrapped, "set_heading"):
            raise TypeError(f"Waypoints needs an env with set_heading (a SUPERball env), got "
                            f"{type(env.unwrapped).__name__}")
        self.waypoints = wp
        self.radius = check_positive("radius", radius)
        self.lookahead = check_positive("lookahead", lookahead)
        self.relative, self.use_fix, self.terminate = bool(relative), bool(use_fix), bool(terminate)
        self.max_turn = None if max_turn is None else check_positive("max_turn", max_turn)
        self.travel_window = check_positive("travel_window", travel_window)

    def _steer(self, info: dict) -> dict:
        true = np.asarray(info["centroid"], dtype=float)[:2]
        pos = np.asarray(info["position_fix"], dtype=float) if (
            self.use_fix and "position_fix" in info) else true
        K = len(self._course) - 1
        while self._k <= K and np.linalg.norm(pos - self._course[self._k]) < self.radius:
            self._reached_time.append(float(info["time"]))
            self._k += 1
        out = dict(info, waypoint=self._k - 1, reached=len(self._reached_time),
                   reached_time=list(self._reached_time))
        self._trail.append(pos)
        if self._k <= K:
            a, b = self._course[self._k - 1], self._course[self._k]
            self.env.unwrapped.set_heading(self._limited(pursuit_bearing(pos, a, b,
                                                                         self.lookahead)))
            seg = b - a
            n = float(np.linalg.norm(seg))
            out["distance"] = float(np.linalg.norm(true - b))
            out["cross_track"] = (float(abs(seg[0] * (true - a)[1] - seg[1] * (true - a)[0]) / n)
                                  if n > 1e-9 else out["distance"])
        return out

    def _limited(self, bearing: np.ndarray) -> np.ndarray:
        """``bearing`` turned back to within ``max_turn`` of the direction of travel."""
        if self.max_turn is None:
            return bearing
        n = max(1, int(round(self.travel_window / self.env.unwrapped.dt)))
        d = travel_direction(self._trail, n)
        if d is not None:
            self._travel = d
        ref = self._travel
        ang = np.arctan2(ref[0] * bearing[1] - ref[1] * bearing[0], ref @ bearing)
        ang = float(np.clip(ang, -self.max_turn, self.max_turn))
        c, s = np.cos(ang), np.sin(ang)
        return np.array([c * ref[0] - s * ref[1], s * ref[0] + c * ref[1]])

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        start = np.asarray(info["centroid"], dtype=float)[:2]
        wp = self.waypoints + start if self.relative else self.waypoints
        self._course = np.vstack([start, wp])   # segment k runs course[k-1] -> course[k]
        self._k, self._reached_time, self._trail = 1, [], []
        self._travel = self.env.unwrapped.heading.copy()  # the reset pose rolls along it
        info = self._steer(info)
        return self.env.unwrapped.current_observation(), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = self._steer(info)
        done = self._k > len(self._course) - 1
        if not done:
            obs = self.env.unwrapped.current_observation()  # in the new goal's frame
        return obs, reward, terminated or (self.terminate and done), truncated, info
