"""Benchmark of ``gpslab/SUPERball-MJCF-v0``: env overhead over raw MuJoCo stepping, batched
rollouts, the scripted gait's speed, and the contact and rod-spin figures.

Run ``python -m gpslab.scripts.bench_superball`` (about 90 s on 2 cores). Prints markdown
tables:

1. single-env throughput: raw ``mj_step(model, data, frame_skip)`` vs ``env.step`` (the bare env
   and the ``gymnasium.make`` one with its checker wrappers) on the same model, in control steps
   per second, and the env's overhead in percent;
2. batched one-control-period transitions: ``mujoco.rollout`` called directly vs
   ``env.step_state`` (which runs on it), 1 and 2 threads;
3. the scripted gait (:class:`~gpslab.envs.superball.ScriptedGait`) from each belt face over
   60 s: centroid speed along the heading (m/s), the number of closed-face flops, and, over
   every physics step, the deepest contact penetration (mm) and the fastest rod spin about its
   own axis (rad/s);
4. physics checks: penetration at rest on every closed face and under bang-bang actions
   (random +-1 switching every control period), and the decay of a 40 rad/s spin of every rod.

``--only gait physics`` runs a subset (about 40 s); ``--pre-fix`` runs the gait and physics
figures on the model as it was before the stiff contacts and the spin damping
(:data:`PRE_FIX_PARAMS`), for comparison.

Timings are the best of several interleaved repeats, so that load from other processes hits raw
and env runs alike; single-threaded runs use the thread's CPU clock, batched (thread-pool) runs
the wall clock.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

__all__ = ["main", "bench_single", "bench_batched", "bench_gait", "bench_physics",
           "PRE_FIX_PARAMS"]

PRE_FIX_PARAMS = {"contact_solref": (0.02, 1.0), "contact_solimp": (0.9, 0.95, 0.001, 0.5, 2.0),
                  "spin_damping": 0.0}
"""``SuperballParams`` fields of the model before the stiff-contact and spin-damping fixes
(MuJoCo's default contact softness, free rod spin)."""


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


class _Watch:
    """Deepest contact penetration (m, > 0 = into the other geom) and fastest rod spin about
    its own axis (rad/s) seen so far, over physics steps."""

    def __init__(self):
        self.penetration, self.spin, self.unstable = 0.0, 0.0, False


def _watched_step(env, action, watch: _Watch) -> None:
    """``env.step(action)``'s physics, one physics step at a time, recording into ``watch``.

    The same ``mj_step`` calls as the env's own step (which steps ``frame_skip`` times in one
    call), so trajectories are identical; after them the env's cached state is refreshed as its
    step does. Contacts are those of each step's collision pass (``data.contact.dist``,
    negative = penetration); spin is ``qvel``'s body-z angular velocity of each rod.
    """
    import mujoco

    u = env.action_to_control(np.clip(np.asarray(action, dtype=float), -1.0, 1.0))
    m, d = env.model, env.data
    d.ctrl[: env.action_dim] = env._motor_velocity(u[None], d.act[None])[0]
    for _ in range(env.frame_skip):
        mujoco.mj_step(m, d)
        if d.ncon:
            watch.penetration = max(watch.penetration, -float(d.contact.dist[: d.ncon].min()))
        watch.spin = max(watch.spin, float(np.abs(d.qvel[5::6]).max()))
    watch.unstable |= env._unstable()
    env._x = env._chart_now()
    env._refresh()


def _warnings(env) -> int:
    return int(sum(w.number for w in env.data.warning))


def bench_gait(seconds: float = 60.0, params: dict | None = None) -> list[dict]:
    """Scripted gait from each belt face: speed along the heading (m/s), lateral drift (m),
    closed-face flops, deepest penetration (mm) and fastest rod spin (rad/s), MuJoCo
    warnings and whether the env flagged a blow-up."""
    from gpslab.envs.superball import ScriptedGait, SuperballEnv

    env = SuperballEnv(params, horizon=10**9)
    gait = ScriptedGait(env)
    rows = []
    for face in env.belt_faces:
        obs, info = env.reset(options={"face": int(face)})
        c0, faces, state, watch = info["centroid"].copy(), [int(face)], None, _Watch()
        for _ in range(int(round(seconds / env.dt))):
            a, state = gait.predict(obs, state)
            _watched_step(env, a, watch)
            obs = env._observation()
            tri = env.ground_triangle()
            if tri < 8 and tri != faces[-1]:
                faces.append(tri)
        disp = env._P.sum(axis=0)[:2] / 12.0 - c0[:2]
        rows.append({"face": int(face), "speed": float(disp @ env.heading) / seconds,
                     "lateral": float(abs(disp @ np.array([-env.heading[1], env.heading[0]]))),
                     "flops": len(faces) - 1, "penetration_mm": 1e3 * watch.penetration,
                     "spin": watch.spin, "warnings": _warnings(env),
                     "unstable": watch.unstable})
    env.close()
    return rows


def bench_physics(seconds: float = 60.0, seeds: int = 4, params: dict | None = None) -> dict:
    """Contact penetration and rod spin checks (figures in docs/superball.md).

    - ``rest``: deepest penetration (mm) over 2 s at nominal rest lengths on each closed face;
    - ``bang``: per seed (reset on a random face), deepest penetration (mm), fastest spin
      (rad/s), warnings and blow-ups over ``seconds`` of random +-1 actions switching every
      control period;
    - ``decay``: every rod given 40 rad/s about its own axis at rest on face 2 (nominal rest
      lengths): the fastest spin of any rod (rad/s) after each of the listed times (s).
    """
    import mujoco

    from gpslab.envs.superball import SuperballEnv

    env = SuperballEnv(params, horizon=10**9)
    nominal = env.control_to_action(env.nominal_rest)
    rest = []
    for face in range(8):
        env.reset(options={"face": face})
        watch = _Watch()
        for _ in range(20):
            _watched_step(env, nominal, watch)
        rest.append(1e3 * watch.penetration)
    bang = []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        watch = _Watch()
        for _ in range(int(round(seconds / env.dt))):
            _watched_step(env, rng.choice([-1.0, 1.0], env.action_dim), watch)
        bang.append({"seed": seed, "penetration_mm": 1e3 * watch.penetration, "spin": watch.spin,
                     "warnings": _warnings(env), "unstable": watch.unstable})
    env.reset(options={"face": 2})
    x = env.get_state()
    x[36 + 5:72:6] = 40.0  # qvel's body-z angular velocity of every rod
    env.set_state(x)
    decay, t = {}, 0
    for mark in (0.02, 0.1, 0.5, 2.0, 10.0, 50.0):
        while t < int(round(mark / env.model.opt.timestep)):
            env.data.ctrl[: env.action_dim] = 0.0  # motors held at nominal
            mujoco.mj_step(env.model, env.data)
            t += 1
        decay[mark] = float(np.abs(env.data.qvel[5::6]).max())
    env.close()
    return {"rest": rest, "bang": bang, "decay": decay}


def main(argv: list[str] | None = None) -> None:
    """Run the benchmarks and print markdown tables."""
    import json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10, help="control steps per timing")
    ap.add_argument("--batch", type=int, default=64, help="batch size for rollouts")
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="gait and bang-bang run length (s)")
    ap.add_argument("--only", nargs="+", choices=("timing", "gait", "physics"),
                    default=("timing", "gait", "physics"), help="which parts to run")
    ap.add_argument("--pre-fix", action="store_true",
                    help="gait and physics on the model before the contact/spin fixes")
    ap.add_argument("--params", type=json.loads, default=None,
                    help='JSON dict of SuperballParams fields for gait and physics, e.g. '
                         '\'{"spin_damping": 0}\'')
    args = ap.parse_args(argv)
    params = dict(PRE_FIX_PARAMS) if args.pre_fix else {}
    params.update(args.params or {})
    params = params or None

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# SUPERball-MJCF benchmark ({os.cpu_count()} CPUs, load average {load:.2f})\n")
    if params:
        print(f"gait and physics with params {params}\n")
    if "timing" in args.only:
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
    if "gait" in args.only:
        g = bench_gait(args.seconds, params)
        print(f"## Scripted gait, {args.seconds:.0f} s from each belt face\n")
        print("| face | speed along heading (m/s) | lateral drift (m) | closed-face flops | "
              "max penetration (mm) | max rod spin (rad/s) | warnings / blow-ups |")
        print("|---|---|---|---|---|---|---|")
        for r in g:
            print(f"| {r['face']} | {r['speed']:.3f} | {r['lateral']:.2f} | {r['flops']} | "
                  f"{r['penetration_mm']:.2f} | {r['spin']:.1f} | {r['warnings']} / "
                  f"{int(r['unstable'])} |")
        print(f"\nmean gait speed {np.mean([r['speed'] for r in g]):.3f} m/s\n")
    if "physics" in args.only:
        p = bench_physics(args.seconds, params=params)
        print("## Contact penetration and rod spin\n")
        print(f"at rest (2 s, each closed face): max penetration {max(p['rest']):.3f} mm\n")
        print(f"| bang-bang {args.seconds:.0f} s, seed | max penetration (mm) | "
              "max rod spin (rad/s) | warnings / blow-ups |")
        print("|---|---|---|---|")
        for r in p["bang"]:
            print(f"| {r['seed']} | {r['penetration_mm']:.2f} | {r['spin']:.1f} | "
                  f"{r['warnings']} / {int(r['unstable'])} |")
        print("\n40 rad/s spin of every rod at rest on face 2: fastest spin left (rad/s) "
              "after " + ", ".join(f"{t:g} s: {w:.3g}" for t, w in p["decay"].items()))


if __name__ == "__main__":
    main()
