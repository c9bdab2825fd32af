"""Benchmark of ``gpslab/SUPERball-MJCF-v0``: env overhead over raw MuJoCo stepping, batched
rollouts, and the scripted gait's speed.

Run ``python -m gpslab.scripts.bench_superball`` (about a minute on 2 cores). Prints markdown
tables:

1. single-env throughput: raw ``mj_step(model, data, frame_skip)`` vs ``env.step`` (the bare env
   and the ``gymnasium.make`` one with its checker wrappers) on the same model, in control steps
   per second, and the env's overhead in percent;
2. batched one-control-period transitions: ``mujoco.rollout`` called directly vs
   ``env.step_state`` (which runs on it), 1 and 2 threads;
3. the scripted gait (:class:`~gpslab.envs.superball.ScriptedGait`) from each belt face over
   60 s: centroid speed along the heading (m/s) and the number of closed-face flops.

Timings are the best of several interleaved repeats, so that load from other processes hits raw
and env runs alike; single-threaded runs use the thread's CPU clock, batched (thread-pool) runs
the wall clock.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

__all__ = ["main", "bench_single", "bench_batched", "bench_gait"]


def _best(fn, repeats: int, clock=time.perf_counter) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def bench_single(steps: int = 10, repeats: int = 80) -> dict:
    """Control steps per second: raw stepping, bare env, ``gymnasium.make`` env.

    Single-threaded work is timed with the thread's CPU clock (``time.thread_time``), which
    other processes' load does not inflate; the best of ``repeats`` interleaved runs counts.
    """
    import gymnasium as gym
    import mujoco

    import gpslab  # noqa: F401  (registers the id)
    from gpslab.envs.superball import SuperballEnv

    env = SuperballEnv(horizon=10**9)
    made = gym.make("gpslab/SUPERball-MJCF-v0", horizon=10**9)
    env.reset(seed=0, options={"face": 2})
    m, d = env.model, mujoco.MjData(env.model)
    q0, a0 = env.data.qpos.copy(), env.data.act.copy()
    fs = env.frame_skip
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, env.action_dim)).astype(np.float32)
    ctrl = env.action_to_control(actions)

    def raw():
        for k in range(steps):
            d.ctrl[: env.action_dim] = np.clip((ctrl[k] - d.act) / env.dt, -0.25, 0.25)
            mujoco.mj_step(m, d, fs)

    def bare():
        for a in actions:
            env.step(a)

    def wrapped():
        for a in actions:
            made.step(a)

    times = {"raw": np.inf, "env": np.inf, "make": np.inf}
    for _ in range(repeats):  # interleaved, each from the same resting state
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.act[:] = q0, a0
        mujoco.mj_forward(m, d)
        times["raw"] = min(times["raw"], _best(raw, 1, time.thread_time))
        env.reset(seed=0, options={"face": 2})
        times["env"] = min(times["env"], _best(bare, 1, time.thread_time))
        made.reset(seed=0, options={"face": 2})
        times["make"] = min(times["make"], _best(wrapped, 1, time.thread_time))
    out = {k: steps / v for k, v in times.items()}
    out["frame_skip"] = fs
    out["overhead_env"] = 100.0 * (times["env"] / times["raw"] - 1.0)
    out["overhead_make"] = 100.0 * (times["make"] / times["raw"] - 1.0)
    env.close()
    made.close()
    return out


def bench_batched(batch: int = 64, repeats: int = 40) -> list[dict]:
    """One-control-period transitions per second for a batch: mujoco.rollout vs step_state
    (wall clock: the work runs on a thread pool)."""
    import mujoco
    from mujoco import rollout

    from gpslab.envs.superball import SuperballEnv

    rows = []
    for nthread in (1, 2):
        env = SuperballEnv(nthread=nthread)
        env.reset(seed=0, options={"face": 2})
        rng = np.random.default_rng(1)
        x = env.get_state()[None] + np.concatenate(
            [1e-3 * rng.normal(size=(batch, 36)), np.zeros((batch, env.state_dim - 36))], 1)
        u = env.action_to_control(rng.uniform(-1, 1, (batch, env.action_dim)))
        m, fs = env.model, env.frame_skip
        s0 = env.mujoco_state(x)
        ctrl = np.zeros((batch, fs, m.nu))
        ctrl[:, :, : env.action_dim] = env._motor_velocity(u, x[:, -env.action_dim:])[:, None]
        roller = rollout.Rollout(nthread=0 if nthread == 1 else nthread)
        datas = [mujoco.MjData(m) for _ in range(nthread)]
        state = np.empty((batch, fs, s0.shape[1]))

        def direct(roller=roller, datas=datas, s0=s0, ctrl=ctrl, state=state, m=m, fs=fs):
            roller.rollout([m] * batch, datas, s0, ctrl, skip_checks=True, nstep=fs,
                           initial_warmstart=None, state=state, sensordata=None)

        def wrapped(env=env, x=x, u=u):
            env.step_state(x, u)

        t_direct, t_env = np.inf, np.inf
        for _ in range(repeats):
            t_direct = min(t_direct, _best(direct, 1))
            t_env = min(t_env, _best(wrapped, 1))
        rows.append({"nthread": nthread, "batch": batch, "rollout": batch / t_direct,
                     "step_state": batch / t_env,
                     "overhead": 100.0 * (t_env / t_direct - 1.0)})
        roller.close()
        env.close()
    return rows


def bench_gait(seconds: float = 60.0) -> list[dict]:
    """Scripted gait from each belt face: speed along the heading (m/s) and flops."""
    from gpslab.envs.superball import ScriptedGait, SuperballEnv

    env = SuperballEnv(horizon=10**9)
    gait = ScriptedGait(env)
    rows = []
    for face in env.belt_faces:
        obs, info = env.reset(options={"face": int(face)})
        c0, faces, state = info["centroid"].copy(), [int(face)], None
        for _ in range(int(round(seconds / env.dt))):
            a, state = gait.predict(obs, state)
            obs, _, _, _, info = env.step(a)
            if info["face"] >= 0 and info["face"] != faces[-1]:
                faces.append(info["face"])
        disp = info["centroid"][:2] - c0[:2]
        rows.append({"face": int(face), "speed": float(disp @ env.heading) / seconds,
                     "lateral": float(abs(disp @ np.array([-env.heading[1], env.heading[0]]))),
                     "flops": len(faces) - 1})
    env.close()
    return rows


def main(argv: list[str] | None = None) -> None:
    """Run all benchmarks and print markdown tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10, help="control steps per timing")
    ap.add_argument("--batch", type=int, default=64, help="batch size for rollouts")
    ap.add_argument("--seconds", type=float, default=60.0, help="gait run length (s)")
    args = ap.parse_args(argv)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# SUPERball-MJCF benchmark ({os.cpu_count()} CPUs, load average {load:.2f})\n")
    s = bench_single(args.steps)
    fs = s["frame_skip"]
    print(f"## Single env, control period {fs} physics steps (control steps/s; x{fs} for "
          "physics steps/s)\n")
    print("| stepping | control steps/s | physics steps/s | overhead vs raw |")
    print("|---|---|---|---|")
    print(f"| raw `mj_step(m, d, {fs})` | {s['raw']:.0f} | {s['raw'] * fs:.0f} | - |")
    print(f"| `SuperballEnv.step` | {s['env']:.0f} | {s['env'] * fs:.0f} | "
          f"{s['overhead_env']:+.1f}% |")
    print(f"| `gymnasium.make(...).step` | {s['make']:.0f} | {s['make'] * fs:.0f} | "
          f"{s['overhead_make']:+.1f}% |\n")
    rows = bench_batched(args.batch)
    print(f"## Batched transitions (batch {args.batch}, one control period each; "
          "transitions/s)\n")
    print("| threads | `mujoco.rollout` | `env.step_state` | overhead |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['nthread']} | {r['rollout']:.0f} | {r['step_state']:.0f} | "
              f"{r['overhead']:+.1f}% |")
    print()
    g = bench_gait(args.seconds)
    print(f"## Scripted gait, {args.seconds:.0f} s from each belt face\n")
    print("| face | speed along heading (m/s) | lateral drift (m) | closed-face flops |")
    print("|---|---|---|---|")
    for r in g:
        print(f"| {r['face']} | {r['speed']:.3f} | {r['lateral']:.2f} | {r['flops']} |")
    print(f"\nmean gait speed {np.mean([r['speed'] for r in g]):.3f} m/s")


if __name__ == "__main__":
    main()
