"""SUPERball as a robot (an experiment's ``robot`` node): a policy steered by
:class:`~gpslab.envs.superball.goals.Waypoints` over a square course and along a straight line,
on randomised models and on rough ground.

The course, the line and the grounds use the nominal model (``randomize=None``).

- **course**: waypoints ``(s, 0), (s, s), (0, s), (0, 0)`` (``course_side`` m; ``clockwise``
  mirrors it) relative to the start, each reached within ``radius`` m, from every start face,
  ``course_seconds`` at most; ``course.png`` shows the centroid's path from above. The goal
  heading stays within ``max_turn`` degrees of the direction of travel (``Waypoints``).
- **straight**: a line along +x (pure pursuit towards it), ``seconds`` from every belt face:
  speed along the line and lateral drift at the end, also as a share of the distance.
- **models**: ``models`` models drawn from ``randomize`` widened ``model_scale`` times
  (:meth:`ModelRandomization.scaled`), straight, one belt face each (cycled).
- **ground**: each ground of ``grounds`` (:class:`~gpslab.envs.superball.terrain.Ground`
  fields), straight from every belt face.

Every part resets with seeds from ``seed`` (held out: no training run uses them) and steers
from the robot's own position fix when its observation is ``"robot"``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpslab.reports.base import Report
from gpslab.reports.episodes import write_rows
from gpslab.settings import Settings, check_float, check_int

__all__ = ["Robot", "RobotEvaluation", "course_run", "straight_run"]

log = logging.getLogger("gps-train")


@dataclass(frozen=True)
class RobotEvaluation(Settings):
    """Settings of the ``robot`` node (see the module docstring)."""

    seconds: Any = 60.0
    course_side: Any = 8.0
    course_seconds: Any = 240.0
    radius: Any = 1.0
    lookahead: Any = 3.0
    max_turn: Any = 20.0
    clockwise: Any = False
    faces: Any = (0, 1, 2, 3, 4, 5, 6, 7)
    models: Any = 20
    model_scale: Any = 1.5
    randomize: Any = None
    grounds: Any = ()
    seed: Any = 20261221
    video_seconds: Any = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        for name in ("seconds", "course_side", "course_seconds", "radius", "lookahead",
                     "max_turn"):
            put(self, name, check_float(f"robot.{name}", getattr(self, name), low=0.0,
                                        low_open=True))
        put(self, "video_seconds", check_float("robot.video_seconds", self.video_seconds, low=0.0))
        put(self, "model_scale", check_float("robot.model_scale", self.model_scale, low=0.0,
                                             low_open=True))
        put(self, "models", check_int("robot.models", self.models, 0))
        put(self, "seed", check_int("robot.seed", self.seed, 0))
        faces = tuple(check_int("robot.faces", f, 0) for f in self.faces)
        if not faces or max(faces) > 7:
            raise ValueError(f"robot.faces must be closed faces 0-7, got {self.faces!r}")
        put(self, "faces", faces)
        put(self, "grounds", tuple(dict(g) for g in (self.grounds or ())))
        if not isinstance(self.clockwise, bool):
            raise ValueError(f"robot.clockwise must be true or false, got {self.clockwise!r}")

    @property
    def course(self) -> list[tuple[float, float]]:
        """The course's waypoints (m, from the start): a square, anticlockwise unless
        ``clockwise``."""
        s, y = self.course_side, (-1.0 if self.clockwise else 1.0) * self.course_side
        return [(s, 0.0), (s, y), (0.0, y), (0.0, 0.0)]

    def waypoints(self, env, waypoints, **kw):
        """``Waypoints`` on ``env`` with this node's radius, look-ahead and turn limit."""
        from gpslab.envs.superball.goals import Waypoints

        return Waypoints(env, waypoints, radius=self.radius, lookahead=self.lookahead,
                         max_turn=np.deg2rad(self.max_turn), **kw)


def _drive(env, policy, seconds: float, seed: int, face: int) -> dict[str, Any]:
    """One episode of ``policy`` in a :class:`Waypoints` env: its path and bookkeeping."""
    obs, info = env.reset(seed=seed, options={"face": int(face)})
    steps = int(round(seconds / env.unwrapped.dt))
    path, state, unstable = [info["centroid"][:2].copy()], None, False
    terminated = False
    for _ in range(steps):
        action, state = policy.predict(obs, state=state, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        path.append(info["centroid"][:2].copy())
        unstable |= bool(info["sim_unstable"])
        if terminated or truncated:
            break
    return {"path": np.asarray(path), "info": info, "stable": not unstable,
            "time": float(info["time"]), "done": bool(terminated)}


def _dt(make_env) -> float:
    """The env's control period (s), from one env made and closed."""
    env = make_env()
    try:
        return float(env.unwrapped.dt)
    finally:
        env.close()


def course_run(make_env, policy, ev: RobotEvaluation, face: int, seed: int,
               dt: float | None = None) -> dict[str, Any]:
    """The square course from ``face``: waypoints reached, their times, the path (K, 2)."""
    steps = int(round(ev.course_seconds / (dt or _dt(make_env)))) + 1
    env = ev.waypoints(make_env(horizon=steps, randomize=None), ev.course)
    r = _drive(env, policy, ev.course_seconds, seed, face)
    env.close()
    return {"part": "course", "face": int(face), "seed": seed,
            "reached": int(r["info"]["reached"]), "time": r["time"], "stable": r["stable"],
            "reached_time": r["info"]["reached_time"], "path": r["path"]}


def straight_run(make_env, policy, ev: RobotEvaluation, face: int, seed: int,
                 dt: float | None = None, **env_kwargs: Any) -> dict[str, Any]:
    """``ev.seconds`` along the +x line from ``face``: speed, final lateral drift (m, %)."""
    steps = int(round(ev.seconds / (dt or _dt(make_env)))) + 1
    env_kwargs.setdefault("randomize", None)  # the nominal model unless a part draws one
    env = ev.waypoints(make_env(horizon=steps, **env_kwargs), [(1000.0, 0.0)], terminate=False)
    r = _drive(env, policy, ev.seconds, seed, face)
    factors = getattr(env.unwrapped, "model_factors", None)
    env.close()
    d = r["path"][-1] - r["path"][0]
    dist = float(np.hypot(*d))
    out = {"face": int(face), "seed": seed, "speed": float(d[0]) / ev.seconds,
           "lateral": float(abs(d[1])), "drift_pct": float(100.0 * abs(d[1]) / max(dist, 1e-9)),
           "stable": r["stable"], "path": r["path"]}
    if factors:
        out.update({f"factor_{k}": float(v) for k, v in factors.items()})
    return out


def robot_evaluation(make_env, policy, ev: RobotEvaluation, parts=("course", "straight",
                                                                   "models", "ground")):
    """Rows of every part (see the module docstring), each with its ``part``."""
    rows: list[dict[str, Any]] = []
    seed = ev.seed
    probe = make_env()
    dt, belt = float(probe.unwrapped.dt), [int(f) for f in probe.unwrapped.belt_faces]
    probe.close()
    if "course" in parts:
        for i, f in enumerate(ev.faces):
            rows.append(course_run(make_env, policy, ev, f, seed + i, dt))
            log.info("course from face %d: %d of 4 waypoints in %.0f s", f, rows[-1]["reached"],
                     rows[-1]["time"])
    if "straight" in parts:
        rows += [{"part": "straight", **straight_run(make_env, policy, ev, f, seed + 100 + i, dt)}
                 for i, f in enumerate(belt)]
    if "models" in parts and ev.models and ev.randomize is not None:
        from gpslab.envs.superball.randomization import ModelRandomization

        wide = ModelRandomization.from_value(dict(ev.randomize)).scaled(ev.model_scale)
        rows += [{"part": "models", **straight_run(make_env, policy, ev, belt[i % len(belt)],
                                                   seed + 200 + i, dt, randomize=wide.as_dict())}
                 for i in range(ev.models)]
    if "ground" in parts:
        for j, g in enumerate(ev.grounds):
            rows += [{"part": "ground", "ground": _label(g),
                      **straight_run(make_env, policy, ev, f, seed + 300 + 10 * j + i, dt,
                                     ground=g)}
                     for i, f in enumerate(belt)]
    return rows


def _label(ground: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(ground.items())) or "flat"


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The bars' figures: waypoints reached per course, speeds, drift, models at >= 0.3 m/s,
    the slowest speed per ground."""
    out: dict[str, Any] = {}
    course = [r for r in rows if r["part"] == "course"]
    if course:
        out["course_reached"] = [r["reached"] for r in course]
        out["course_all_reached"] = int(sum(r["reached"] == 4 for r in course))
        out["course_starts"] = len(course)
    straight = [r for r in rows if r["part"] == "straight"]
    if straight:
        out["straight_speed_min"] = min(r["speed"] for r in straight)
        out["straight_speed_mean"] = float(np.mean([r["speed"] for r in straight]))
        out["straight_drift_pct_max"] = max(r["drift_pct"] for r in straight)
    models = [r for r in rows if r["part"] == "models"]
    if models:
        sp = np.array([r["speed"] for r in models])
        out.update(models_speed_min=float(sp.min()), models_speed_median=float(np.median(sp)),
                   models_at_0p3=int((sp >= 0.3).sum()), models_n=len(sp))
    for g in sorted({r["ground"] for r in rows if r["part"] == "ground"}):
        sp = [r["speed"] for r in rows if r["part"] == "ground" and r["ground"] == g]
        out[f"ground_speed_min[{g}]"] = min(sp)
    return out


def plot_course(rows: list[dict[str, Any]], ev: RobotEvaluation, path) -> None:
    """The course runs' centroid paths from above, with the waypoints and their radius."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    wp = np.array([(0.0, 0.0), *ev.course])
    ax.plot(wp[:, 0], wp[:, 1], "k--", lw=0.8, label="course")
    for p in wp[1:]:
        ax.add_patch(plt.Circle(p, ev.radius, fill=False, color="k", lw=0.8))
    for r in rows:
        if r["part"] == "course":
            p = r["path"] - r["path"][0]
            ax.plot(p[:, 0], p[:, 1], lw=1.2, label=f"face {r['face']}: {r['reached']}/4")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, from the start)")
    ax.set_ylabel("y (m)")
    ax.set_title("SUPERball centroid over the waypoint course")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


class Robot(Report):
    """SUPERball steered to goals (an experiment's ``robot`` node: :class:`RobotEvaluation`)."""

    key = "robot"
    order = 1
    node_settings = RobotEvaluation

    def _measure(self) -> dict[str, Any]:
        run, ev = self.run, self.ev
        rows = robot_evaluation(run.make_env, run.algo, ev)
        flat = [{k: v for k, v in r.items() if k != "path"} for r in rows]
        out = summarize(rows)
        log.info("robot evaluation: %s", out)
        out["robot_csv"] = str(write_rows(run.run_dir / "robot.csv", flat))
        if run.plots and any(r["part"] == "course" for r in rows):
            plot_course(rows, ev, run.run_dir / "course.png")
            out["course_png"] = str(run.run_dir / "course.png")
        if ev.video_seconds > 0:
            from gpslab.envs.rendering import record_video

            steps = int(round(ev.video_seconds / run.env.unwrapped.dt)) + 1
            env = ev.waypoints(run.make_env(horizon=steps, render_mode="rgb_array",
                                            randomize=None), ev.course)
            out["course_mp4"] = str(record_video(env, run.algo, run.run_dir / "course.mp4",
                                                 seconds=ev.video_seconds, seed=ev.seed,
                                                 options={"face": ev.faces[0]}))
        return out

    def evaluate(self) -> dict[str, Any]:
        return self._measure()

    def after_training(self) -> dict[str, Any]:
        return self._measure()
