"""Benchmark of planning on environments gpslab did not write: per-transition cost of the
MuJoCo adapter against the env's own Python step, and MPC's milliseconds per control step
against the env's control period.

Run ``python -m gpslab.scripts.bench_mpc`` (about two minutes on 2 cores). Prints two markdown
tables:

1. **per transition**, side by side in one run on the same random states and controls:
   ``MujocoAdapter.step_state`` (``mujoco.rollout`` on a private data pool) for a
   finite-difference-sized batch and a line-search-sized one, against the env's own Python
   step as a planner without the adapter would use it (``set_state``, the env's ``step``,
   ``get_state`` per transition), for dm_control ``pendulum/swingup`` (through shimmy) and
   ``InvertedPendulum-v5``; and Gymnasium ``Pendulum-v1`` through ``SimulatorAdapter`` (its
   own step, the only way to run it). The ratio is python step / adapter.
2. **MPC per control step** with the settings of :data:`gpslab.scripts.mpc_returns.CONFIGS`
   on one episode per env: median, mean and 95th percentile of the planning time per control
   step, the control period, and transitions per step.

Timings are the best of ``--repeats`` interleaved repeats (the adapter and the Python step
alternate, so load from other processes hits both alike), on the thread's CPU clock.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

__all__ = ["bench_transitions", "bench_mpc_steps", "main"]


def _best(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.thread_time()
        fn()
        best = min(best, time.thread_time() - t0)
    return best


def _python_step(sim, env_step):
    """One transition per row through the env's own step: set_state, step, get_state."""
    def step_rows(x, u):
        out = np.empty_like(x)
        for i in range(x.shape[0]):
            sim.set_state(x[i])
            env_step(u[i])
            out[i] = sim.get_state()
        return out
    return step_rows


def _states(name: str, rng, B: int) -> np.ndarray:
    if name == "InvertedPendulum-v5":
        return np.column_stack([rng.uniform(-0.5, 0.5, B), rng.uniform(-0.2, 0.2, B),
                                rng.uniform(-1, 1, B), rng.uniform(-1, 1, B)])
    return np.column_stack([rng.uniform(-np.pi, np.pi, B), rng.uniform(-4.0, 4.0, B)])


def _bench_env(name: str, rng, repeats: int, python_rows: int, window: int) -> dict:
    from gpslab.adapters import make_adapter

    sim = make_adapter(name)
    sim.env.reset(seed=0)
    n, m = sim.state_dim, sim.action_dim
    fd_rows = window * 2 * (n + m)  # one iLQR iteration's finite differences over the window
    x = _states(name, rng, fd_rows)
    u = rng.uniform(sim.action_low, sim.action_high, (fd_rows, m))
    xs, us = x[:python_rows], u[:python_rows]
    row = {"env": name, "adapter": type(sim).__name__, "fd_batch": fd_rows}
    if type(sim).__name__ != "MujocoAdapter":  # SimulatorAdapter: the env's own step per row
        tp = _best(lambda: sim.step_state(xs, us), repeats) / python_rows
        row["python_step_us"] = 1e6 * tp
        return row
    env_step = sim.env.unwrapped.step
    py = _python_step(sim, env_step)
    t = {"fd": np.inf, "ls": np.inf, "py": np.inf, "step_only": np.inf}
    for _ in range(repeats):  # interleaved
        t["fd"] = min(t["fd"], _best(lambda: sim.step_state(x, u), 1) / fd_rows)
        t["ls"] = min(t["ls"], _best(lambda: [sim.step_state(x[:10], u[:10])
                                              for _ in range(20)], 1) / 200)
        # (a fresh episode first: dm_control resets itself after 1000 of its steps)
        sim.env.reset(seed=0)
        t["py"] = min(t["py"], _best(lambda: py(xs, us), 1) / python_rows)
        sim.env.reset(seed=0)
        sim.set_state(x[0])
        t["step_only"] = min(t["step_only"], _best(
            lambda: [env_step(us[i]) for i in range(python_rows)], 1) / python_rows)
    sim.env.reset(seed=0)
    np.testing.assert_allclose(sim.step_state(xs, us), py(xs, us), atol=1e-10)
    row.update({"adapter_fd_us": 1e6 * t["fd"], "adapter_10_us": 1e6 * t["ls"],
                "python_step_us": 1e6 * t["py"], "env_step_only_us": 1e6 * t["step_only"],
                "ratio_fd": t["py"] / t["fd"], "ratio_10": t["py"] / t["ls"]})
    return row


def bench_transitions(repeats: int = 5, python_rows: int = 200, window: int = 50) -> list[dict]:
    """Microseconds per transition, adapter vs the env's Python step (see the module doc);
    the two are checked equal (1e-10) on the timed states before the numbers count. The
    finite-difference batch is that of one iLQR iteration over a ``window``-step plan."""
    rng = np.random.default_rng(0)
    return [_bench_env(name, rng, repeats, python_rows, window)
            for name in ("dm_control/pendulum-swingup-v0", "InvertedPendulum-v5", "Pendulum-v1")]


def bench_mpc_steps(steps: int = 200, seed: int = 900) -> list[dict]:
    """MPC planning time per control step on one episode of each env (settings: CONFIGS)."""
    import gymnasium

    import gpslab  # noqa: F401  (registers the gpslab/ ids)
    from gpslab.adapters import make_adapter
    from gpslab.algos import MPC
    from gpslab.scripts.mpc_returns import CONFIGS, run_episode

    runs = []  # (name, what MPC plans on, the env stepped, settings)
    for name, cfg in CONFIGS.items():
        sim = make_adapter(name)
        runs.append((name, sim, sim.env, cfg))
    # gpslab's own pendulum (compiled step and cost) for comparison: thesis experiment 1's task
    own = gymnasium.make("gpslab/Pendulum-track-state-v0", cost="intermediate", horizon=240,
                         max_torque=5.0)
    runs.append(("gpslab/Pendulum-track-state-v0", own, own,
                 dict(window=60, iterations_per_step=2)))
    rows = []
    for name, target, env, cfg in runs:
        model = MPC(target, **cfg)
        run_episode(env, model, seed, max_steps=steps)
        ms = np.asarray(model.step_ms)
        rows.append({"env": name, "steps": int(ms.size), "ms_median": float(np.median(ms)),
                     "ms_mean": float(ms.mean()), "ms_p95": float(np.percentile(ms, 95)),
                     "first_step_ms": float(ms[0]), "control_period_ms": 1e3 * model.sim.dt,
                     "transitions_per_step": float(np.mean(model.step_transitions))})
    return rows


def _table(rows: list[dict], cols: list[tuple[str, str, str]]) -> str:
    head = "| " + " | ".join(c[1] for c in cols) + " |"
    sep = "|" + "---|" * len(cols)
    lines = [head, sep]
    for r in rows:
        cells = []
        for key, _, fmt in cols:
            v = r.get(key)
            cells.append("" if v is None else (fmt.format(v) if fmt else str(v)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--steps", type=int, default=200, help="MPC control steps per env")
    args = p.parse_args(argv)
    tr = bench_transitions(repeats=args.repeats)
    print("Per transition (us), adapter batches vs the env's own Python step:\n")
    print(_table(tr, [("env", "env", ""), ("adapter", "adapter", ""),
                      ("adapter_fd_us", "adapter, FD batch", "{:.2f}"),
                      ("fd_batch", "rows", ""),
                      ("adapter_10_us", "adapter, 10 rows", "{:.2f}"),
                      ("python_step_us", "set_state + step + get_state", "{:.1f}"),
                      ("env_step_only_us", "env step alone", "{:.1f}"),
                      ("ratio_fd", "ratio (FD batch)", "{:.1f}x"),
                      ("ratio_10", "ratio (10 rows)", "{:.1f}x")]))
    ms = bench_mpc_steps(steps=args.steps)
    print("\nMPC planning time per control step (ms) vs the control period:\n")
    print(_table(ms, [("env", "env", ""), ("steps", "steps", ""),
                      ("ms_median", "median", "{:.2f}"), ("ms_mean", "mean", "{:.2f}"),
                      ("ms_p95", "p95", "{:.2f}"), ("first_step_ms", "first step", "{:.1f}"),
                      ("control_period_ms", "control period", "{:.0f}"),
                      ("transitions_per_step", "transitions / step", "{:.0f}")]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
