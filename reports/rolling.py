"""SUPERball rolling evaluation and what ``gps-train experiment=superball`` writes (thesis
4.4.2: the network rolls the robot "off-line", without planner or controller).

- :class:`RollingEvaluation` (an experiment's ``rolling`` node): how long and from where a
  policy is evaluated;
- :func:`roll` / :func:`rolling_evaluation`: the policy alone, through ``predict`` and the env's
  own ``step``, for ``seconds`` from each belt face, each passive face and ``noisy_resets``
  held-out noisy resets (their own seed; never training conditions): distance along the
  heading, mean speed, lateral drift, flops (closed-face to closed-face rolls);
- :class:`RollingCurve`: the per-iteration callback (the network alone from every belt face,
  ``curve_seconds`` each, on the batched simulator of a separate env: not counted as training
  transitions) giving ``eval_speed`` / ``eval_flops_min`` in the iteration's log;
- :class:`Rolling` (the report): after training, the evaluation (with the scripted gait
  measured alongside as the baseline), ``rolling.csv``, ``learning_curve.png``/``.csv``, the
  exported MJCF and an mp4 of the policy rolling the robot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gpslab.reports.base import Report
from gpslab.reports.curves import best_path, budget, by_env_steps, curve_rows, every_env_steps
from gpslab.reports.episodes import write_curve, write_rows
from gpslab.settings import Settings, check_float, check_int

__all__ = ["Rolling", "RollingCurve", "RollingEvaluation", "belt_speeds", "count_flops",
           "markdown_table", "predicted_controls", "roll", "rolling_evaluation", "summarize"]


@dataclass(frozen=True)
class RollingEvaluation(Settings):
    """Rolling evaluation settings: ``seconds`` of simulated time per start; the belt and the
    passive faces; ``noisy_resets`` resets on random faces with ``reset_noise_scale`` =
    ``noise_scale`` drawn from ``seed``; ``curve_seconds`` per belt face after every training
    iteration (0: no curve); an mp4 of ``video_seconds`` from the first belt face (0: none).
    ``curve_faces``: the faces the curve (and the kept best network's selection) rolls from:
    ``"belt"`` (the six belt faces) or ``"all"`` (the eight closed faces, the two passive ones
    included, for a network trained from every face)."""

    seconds: Any = 60.0
    noisy_resets: Any = 10
    noise_scale: Any = 0.02
    seed: Any = 20261215
    curve_seconds: Any = 20.0
    video_seconds: Any = 20.0
    baseline: Any = True
    curve_faces: Any = "belt"

    def __post_init__(self) -> None:
        super().__post_init__()
        put = object.__setattr__
        put(self, "seconds", check_float("rolling.seconds", self.seconds, low=0.0, low_open=True))
        put(self, "noisy_resets", check_int("rolling.noisy_resets", self.noisy_resets, 0))
        put(self, "noise_scale", check_float("rolling.noise_scale", self.noise_scale, low=0.0))
        put(self, "seed", check_int("rolling.seed", self.seed, 0))
        for name in ("curve_seconds", "video_seconds"):
            put(self, name, check_float(f"rolling.{name}", getattr(self, name), low=0.0))
        if self.curve_faces not in ("belt", "all"):
            raise ValueError(f"rolling.curve_faces must be 'belt' or 'all', got "
                             f"{self.curve_faces!r}")
        if not isinstance(self.baseline, bool):
            raise ValueError(f"rolling.baseline must be true or false, got {self.baseline!r}")


def predicted_controls(model, sim) -> Callable[[np.ndarray, int], np.ndarray]:
    """A batched state-feedback function ``(x (B, n), t) -> controls (B, m)`` of a policy that
    acts on the env's observations (``sim.observation(x)``) through ``predict``."""
    def act(x: np.ndarray, t: int) -> np.ndarray:
        a, _ = model.predict(sim.observation(x), deterministic=True)
        return sim.action_to_control(np.asarray(a, dtype=float))
    return act


def count_flops(faces) -> int:
    """Closed-face to closed-face rolls in a sequence of ground faces (0-19; >= 8 are open
    faces, passed through mid-roll)."""
    last, flops = None, 0
    for f in faces:
        f = int(f)
        if f >= 8:
            continue
        if last is not None and f != last:
            flops += 1
        last = f
    return flops


def roll(env, policy, *, seconds: float, options: dict | None = None,
         seed: int | None = None) -> dict[str, Any]:
    """``policy`` alone (SB3 ``predict``; ``predict_state`` for a state-feedback policy whose
    env's observation is not its state, e.g. MPC) in ``env`` for ``seconds`` from
    ``env.reset(seed=seed, options=options)``: distance along the heading (m), mean speed
    (m/s), lateral drift (m), flops, the face it started on and whether the physics stayed
    stable."""
    from gpslab.reports.episodes import observations_give_states

    sim = env.unwrapped
    steps = int(round(seconds / sim.dt))
    obs, info = env.reset(seed=seed, options=options)
    # a planner (MPC) acts on the simulator state where the observation is not it
    by_state = hasattr(policy, "predict_state") and not observations_give_states(sim, obs)
    c0, faces = info["centroid"][:2].copy(), [info["ground_triangle"]]
    state, start, unstable = None, np.ones((1,), dtype=bool), False
    for _ in range(steps):
        if by_state:
            action, state = policy.predict_state(sim.get_state(), state=state,
                                                 episode_start=start)
        else:
            action, state = policy.predict(obs, state=state, episode_start=start,
                                           deterministic=True)
        start = np.zeros((1,), dtype=bool)
        obs, _, _, truncated, info = env.step(action)
        faces.append(info["ground_triangle"])
        if info["sim_unstable"]:
            unstable = True
            break
    disp = info["centroid"][:2] - c0
    h = sim.heading
    along = float(disp @ h)
    return {"start_face": int(faces[0]), "distance": along, "speed": along / seconds,
            "lateral": float(abs(disp @ np.array([-h[1], h[0]]))), "flops": count_flops(faces),
            "stable": not unstable}


def rolling_evaluation(make_env, policy, ev: RollingEvaluation) -> list[dict[str, Any]]:
    """Rows of :func:`roll` from every belt face, every passive face and the noisy resets.
    ``make_env(**overrides)`` makes the SUPERball env (its horizon is raised to the length);
    ``policy`` has SB3's ``predict``, or is a function ``env -> policy`` for a policy that
    reads the env it drives (e.g. :class:`~gpslab.envs.superball.ScriptedGait`)."""
    steps = int(round(ev.seconds / make_env().unwrapped.dt)) + 1
    env = make_env(horizon=steps)
    bound = isinstance(policy, type) or not hasattr(policy, "predict")
    bind = policy if bound else (lambda _env: policy)
    sb = env.unwrapped
    belt = [int(f) for f in sb.belt_faces]
    passive = [f for f in range(8) if f not in belt]
    pol = bind(env)
    rows = [{"start": "belt", **roll(env, pol, seconds=ev.seconds, options={"face": f})}
            for f in belt]
    rows += [{"start": "passive", **roll(env, pol, seconds=ev.seconds, options={"face": f})}
             for f in passive]
    if ev.noisy_resets:
        noisy = make_env(horizon=steps, reset_noise_scale=ev.noise_scale)
        pol = bind(noisy)
        rows += [{"start": "noisy", "seed": ev.seed + i,
                  **roll(noisy, pol, seconds=ev.seconds, seed=ev.seed + i)}
                 for i in range(ev.noisy_resets)]
    return rows


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The rows of :func:`rolling_evaluation` as a Markdown table (one line per start)."""
    lines = ["| start | face | distance (m) | speed (m/s) | lateral drift (m) | flops |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        start = r["start"] + (f" (seed {r['seed']})" if "seed" in r else "")
        lines.append(f"| {start} | {r['start_face']} | {r['distance']:.2f} | {r['speed']:.3f} | "
                     f"{r['lateral']:.2f} | {r['flops']} |")
    return "\n".join(lines)


def summarize(rows: list[dict[str, Any]], prefix: str = "") -> dict[str, Any]:
    """Per group (belt, passive, noisy): mean and minimum speed, minimum flops, mean drift; per
    belt face its speed (flat keys, for sweep summaries)."""
    out: dict[str, Any] = {}
    for group in ("belt", "passive", "noisy"):
        g = [r for r in rows if r["start"] == group]
        if not g:
            continue
        sp = np.array([r["speed"] for r in g])
        out.update({f"{prefix}{group}_speed_mean": float(sp.mean()),
                    f"{prefix}{group}_speed_min": float(sp.min()),
                    f"{prefix}{group}_flops_min": int(min(r["flops"] for r in g)),
                    f"{prefix}{group}_lateral_mean": float(np.mean([r["lateral"] for r in g]))})
    for r in rows:
        if r["start"] in ("belt", "passive"):
            out[f"{prefix}speed_face{r['start_face']}"] = r["speed"]
    return out


def belt_speeds(env, act, seconds: float, faces=None) -> tuple[np.ndarray, list[int]]:
    """A batched policy ``act(x (B, n), t) -> u (B, m)`` (controls) from every belt face (or
    the closed faces ``faces``) for ``seconds``, on the batched simulator of ``env`` (not a
    training env: not counted): the speed along the heading (m/s) and the flops, per face."""
    from gpslab.sampling import sample

    sb = env.unwrapped
    faces = sb.belt_faces if faces is None else faces
    x0s = np.stack([sb.reset(options={"face": int(f)})[1]["state"] for f in faces])
    steps = int(round(seconds / sb.dt))
    X = sample(sb, act, x0s, n_samples=1, horizon=steps, cost=False).x[:, 0]
    c = X[:, :, :36].reshape(X.shape[0], X.shape[1], 6, 6)[..., :2].mean(axis=2)
    speed = ((c[:, -1] - c[:, 0]) @ sb.heading) / seconds
    return speed, [count_flops(sb.ground_triangles(x)) for x in X]


@dataclass
class RollingCurve:
    """Per-iteration callback (SB3's callable form): the network alone from every belt face
    (every closed face with ``ev.curve_faces="all"``) for ``ev.curve_seconds`` on the batched
    simulator of ``env`` (a separate env, so these transitions are not training transitions);
    adds ``eval_speed`` (mean m/s along the
    heading), ``eval_speed_min`` (the slowest face) and ``eval_flops_min`` to the iteration's
    log entry and keeps ``rows``. With ``best_path`` it also saves the network of the iteration
    whose slowest face is fastest (a face that does not roll scores 0), as SB3's
    ``EvalCallback`` keeps its best model: the selection sees only the training faces."""

    env: Any
    ev: RollingEvaluation
    rows: list = field(default_factory=list)
    best_path: Any = None
    best_score: float = -np.inf
    best_iteration: int | None = None

    def __call__(self, locals_: dict, globals_: dict) -> bool:
        model, entry = locals_["self"], locals_["entry"]
        if self.ev.curve_seconds <= 0:
            return True
        def act(x: np.ndarray, t: int) -> np.ndarray:  # the network's inputs, as in training
            u = model.policy.act(model._inputs(x, t))
            return np.clip(u, model.action_low, model.action_high)

        faces = None if self.ev.curve_faces == "belt" else range(8)
        speed, flops = belt_speeds(self.env, act, self.ev.curve_seconds, faces)
        entry.update(eval_speed=float(speed.mean()), eval_speed_min=float(speed.min()),
                     eval_flops_min=int(min(flops)))
        self.rows.append(curve_row(entry))
        score = float(speed.min()) if min(flops) > 0 else 0.0
        if self.best_iteration is None:  # a resumed run: the best so far is in the log
            done = {e["iteration"]: e for e in model.history[:-1]}
            last = next((e.get("best_iteration") for e in reversed(model.history[:-1])), None)
            if last is not None and last in done:
                b = done[last]
                self.best_iteration = int(last)
                self.best_score = b["eval_speed_min"] if b["eval_flops_min"] > 0 else 0.0
        if self.best_path is not None and score > self.best_score:
            self.best_score, self.best_iteration = score, int(entry["iteration"])
            model.save(self.best_path)
        entry["best_iteration"] = self.best_iteration
        return True


def curve_row(entry: dict) -> dict[str, Any]:
    """A learning-curve row from an iteration's log entry (so a resumed run's curve is whole:
    the entries are in the checkpoint)."""
    return {"iteration": int(entry["iteration"]), "transitions": int(entry["num_timesteps"]),
            "eval_speed": entry.get("eval_speed"), "eval_speed_min": entry.get("eval_speed_min"),
            "eval_flops_min": entry.get("eval_flops_min"),
            "sample_cost": float(entry["cost_mean"]), "wall_s": entry.get("wall_s")}


class Rolling(Report):
    """SUPERball rolling (an experiment's ``rolling`` node: :class:`RollingEvaluation`)."""

    key = "rolling"

    node_settings = RollingEvaluation

    def callback(self):
        run, ev = self.run, self.ev
        if by_env_steps(run):
            if ev.curve_seconds <= 0:
                return None
            from gpslab.envs.superball.residual import without_residual

            env = run.make_env()
            stepped = without_residual(env) is not env  # actions correct the gait: env.step
            if stepped:
                env = run.make_env(horizon=int(round(ev.curve_seconds / env.unwrapped.dt)) + 1)

            def rolling(model) -> dict[str, Any]:
                if stepped:
                    rows = [roll(env, model, seconds=ev.curve_seconds, options={"face": int(f)})
                            for f in env.unwrapped.belt_faces]
                    speed = np.array([r["speed"] for r in rows])
                    flops = [r["flops"] for r in rows]
                else:
                    speed, flops = belt_speeds(env, predicted_controls(model, env.unwrapped),
                                               ev.curve_seconds)
                return {"eval_speed": float(speed.mean()), "eval_speed_min": float(speed.min()),
                        "eval_flops_min": int(min(flops))}
            # the slowest belt face's speed, 0 if a face does not roll
            return every_env_steps(run, rolling, score=lambda r: r["eval_speed_min"]
                                   if r["eval_flops_min"] > 0 else 0.0)
        return RollingCurve(run.make_env(), ev, best_path=best_path(run))

    def evaluate(self) -> dict[str, Any]:
        import logging

        rows = rolling_evaluation(self.run.make_env, self.run.algo, self.ev)
        logging.getLogger("gps-train").info("rolling evaluation, the policy alone:\n%s",
                                            markdown_table(rows))
        return {**summarize(rows), "rolling": rows}

    def after_training(self) -> dict[str, Any]:
        """The rolling evaluation of the policy (and of the scripted gait, the baseline), its
        CSV, the learning curve, the MJCF and the mp4."""
        from gpslab.envs.superball import ScriptedGait

        run, model, ev, make_env = self.run, self.run.algo, self.ev, self.run.make_env
        label = getattr(model, "policy_kind", "network")  # MPC: "planner"
        rows = [{"policy": label, **r} for r in rolling_evaluation(make_env, model, ev)]
        out: dict[str, Any] = summarize(rows)
        curve = run.curves.get(self.key)
        best, best_model = getattr(curve, "best_path", None), None
        if best is not None and Path(best).is_file():
            best_model = type(model).load(best, env=make_env())
            rb = rolling_evaluation(make_env, best_model, ev)
            out.update(summarize(rb, prefix="best_"), best_policy_path=str(best))
            out.update({k: getattr(curve, k) for k in ("best_iteration", "best_transitions")
                        if hasattr(curve, k)})
            rows += [{"policy": "best", **r} for r in rb]
        if ev.baseline:  # the gait on the plain env (a residual env would add it twice)
            from gpslab.envs.superball.residual import without_residual

            base = rolling_evaluation(lambda **kw: without_residual(make_env(**kw)),
                                      ScriptedGait, ev)
            out.update(summarize(base, prefix="gait_"))
            rows += [{"policy": "gait", **r} for r in base]
        out["rolling_csv"] = str(write_rows(run.run_dir / "rolling.csv", rows))
        out.update(budget(run))
        out["mjcf_path"] = str(make_env().unwrapped.export_xml(run.run_dir))
        curve_rows_ = curve_rows(run, self.key, "eval_speed", curve_row)
        name = type(model).__name__
        out.update(write_curve(run.run_dir, curve_rows_, "eval_speed", plots=run.plots,
                               ylabel=f"speed along heading, policy alone, {ev.curve_seconds:g} s "
                                      f"(m/s)", label=f"{name} policy (mean over belt faces)",
                               reference=out.get("gait_belt_speed_mean"),
                               reference_label="scripted gait", logx=by_env_steps(run),
                               title=f"{run.cfg.get('name')} ({name}): rolling speed vs "
                                     "transitions"))
        if ev.video_seconds > 0:
            from gpslab.envs.rendering import record_video

            sb = make_env().unwrapped
            venv = make_env(render_mode="rgb_array",
                            horizon=int(round(ev.video_seconds / sb.dt)) + 1)
            shown = best_model if best_model is not None else model  # the best policy, if kept
            out["video_path"] = str(record_video(venv, shown, run.run_dir / "superball_offline.mp4",
                                                 seconds=ev.video_seconds,
                                                 options={"face": int(sb.belt_faces[0])}))
        return out
