"""Benchmarks of MDGPS's pieces at SUPERball's size, each as a ratio measured side by side in
one process (the machine's load hits both sides alike):

1. ``backward``: the compiled backward pass (n = 84, m = 12, T = 50, box limits) through BLAS
   (the default from :data:`gpslab._lq_kernels.BLAS_MIN_STATE` states) against the scalar
   loops small systems keep; alternating repeats, medians.
2. ``s_step``: one S-step on SUPERball-shaped data (6000 points, 84 inputs, 12 controls,
   3 x 64 ReLU, batch 25): the fixed 2000 Adam steps against ``policy_holdout=0.1`` early
   stopping, wall time and the held-out fit error of both.
3. ``ray``: SUPERball's batched transition (120 rows, one 0.1 s control period each) on 1 and
   2 Ray workers (one thread each) and, for reference, locally on 1 thread: rows per second.

Run ``python -m gpslab.scripts.bench_perf``, or with ``--small`` (fewer repeats and steps, as
``make bench`` does); ``--only backward s_step`` runs a subset; ``--json F`` writes the
figures.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Any

import numpy as np

__all__ = ["bench_backward", "bench_ray", "bench_s_step", "main"]


def bench_backward(repeats: int = 10, n: int = 84, m: int = 12, T: int = 50) -> dict[str, Any]:
    """ms per backward pass through BLAS and through the loops (same problem, alternating)."""
    from gpslab.backward import backward_pass
    from gpslab.lq import LQApproximation

    rng = np.random.default_rng(0)
    A = np.eye(n) + 0.05 * rng.normal(size=(T, n, n)) / np.sqrt(n)
    B = 0.1 * rng.normal(size=(T, n, m))
    Lx = rng.normal(size=(T, n, n)) / np.sqrt(n)
    lq = LQApproximation(
        x_ref=np.zeros((T + 1, n)), u_ref=np.zeros((T, m)), fx=A, fu=B, lx=rng.normal(size=(T, n)),
        lu=rng.normal(size=(T, m)), lxx=Lx @ np.swapaxes(Lx, 1, 2) + np.eye(n),
        luu=np.tile(np.eye(m), (T, 1, 1)), lux=np.zeros((T, m, n)), vx=rng.normal(size=n),
        vxx=np.eye(n))
    low, high = -np.ones(m), np.ones(m)
    times: dict[str, list[float]] = {"blas": [], "loops": []}
    for _path, big in (("blas", None), ("loops", 10**9)):  # compile both first
        backward_pass(lq, 1e-3, low, high, mode="boxqp", blas_min_state=big)
    for _ in range(repeats):
        for path, big in (("blas", None), ("loops", 10**9)):
            t0 = time.perf_counter()
            backward_pass(lq, 1e-3, low, high, mode="boxqp", blas_min_state=big)
            times[path].append(1e3 * (time.perf_counter() - t0))
    out = {f"{k}_ms": statistics.median(v) for k, v in times.items()}
    out["speedup"] = out["loops_ms"] / out["blas_ms"]
    return out


def bench_s_step(iterations: int = 2000, N: int = 6000) -> dict[str, Any]:
    """The fixed S-step against early stopping on the same data and start."""
    from gpslab.algos.mdgps.policy import GaussianMLPPolicy

    rng = np.random.default_rng(1)
    d, m = 84, 12
    teacher = GaussianMLPPolicy(d, m, hidden=(32,), seed=7)
    obs = rng.normal(size=(N + 1000, d))
    u = teacher.mean(obs) + 0.05 * rng.normal(size=(N + 1000, m))
    P = np.tile(np.eye(m) * 4.0, (N, 1, 1))
    out: dict[str, Any] = {}
    GaussianMLPPolicy(d, m, hidden=(64, 64, 64), seed=0).fit(  # torch's first-call costs
        obs[:100], u[:100], P[:100], iterations=50, seed=0)
    for name, holdout in (("fixed", 0.0), ("holdout", 0.1)):
        pi = GaussianMLPPolicy(d, m, hidden=(64, 64, 64), seed=0)
        t0 = time.perf_counter()
        info = pi.fit(obs[:N], u[:N], P, iterations=iterations, batch_size=25, lr=1e-3,
                      weight_decay=5e-3, seed=0, holdout=holdout)
        out[f"{name}_s"] = time.perf_counter() - t0
        out[f"{name}_steps"] = int(info.get("steps", iterations))
        err = pi.mean(obs[N:]) - teacher.mean(obs[N:])
        out[f"{name}_test_rms"] = float(np.sqrt(np.mean(err**2)))
    out["speedup"] = out["fixed_s"] / out["holdout_s"]
    return out


def bench_ray(steps: int = 10, rows: int = 120) -> dict[str, Any]:
    """SUPERball transitions per second: local (1 thread), Ray with 1 and 2 workers."""
    import gymnasium
    import ray

    import gpslab  # noqa: F401
    from gpslab.ray_sim import RaySimulator
    from gpslab.simulator import as_simulator

    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=steps, nthread=1)
    sim = as_simulator(env)
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    x0 = np.repeat(sim.get_state()[None], rows, axis=0)
    us = rng.uniform(sim.action_low, sim.action_high, size=(steps, rows, sim.action_dim))

    def run(step) -> float:
        x = x0
        t0 = time.perf_counter()
        for u in us:
            x = step(x, u)
        return rows * steps / (time.perf_counter() - t0)

    out: dict[str, Any] = {"local_1_thread": run(sim.step_state)}
    started = not ray.is_initialized()
    if started:
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
                 configure_logging=False)
    try:
        for w in (1, 2):
            remote = RaySimulator(sim, env, workers=w)
            remote.step_state(x0[:w], us[0, :w])  # the workers are up
            out[f"ray_{w}_workers"] = run(remote.step_state)
            if w == 2:  # the driver's round trip: one row per worker, next to no physics
                t0 = time.perf_counter()
                for _ in range(20):
                    remote.step_state(x0[:2], us[0, :2])
                out["round_trip_ms"] = 1e3 * (time.perf_counter() - t0) / 20
                t0 = time.perf_counter()
                for _ in range(20):
                    sim.step_state(x0[:1], us[0, :1])
                out["one_row_local_ms"] = 1e3 * (time.perf_counter() - t0) / 20
            remote.close()
    finally:
        if started:
            ray.shutdown()
    out["speedup_2_vs_1"] = out["ray_2_workers"] / out["ray_1_workers"]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="+", choices=("backward", "s_step", "ray"),
                        default=("backward", "s_step", "ray"))
    parser.add_argument("--small", action="store_true", help="fewer repeats and steps")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    from gpslab.threads import set_thread_limits

    set_thread_limits(1)  # MDGPS runs its fits on one thread
    res: dict[str, Any] = {}
    if "backward" in args.only:
        res["backward"] = bench_backward(repeats=3 if args.small else 10)
        r = res["backward"]
        print(f"backward pass n=84: BLAS {r['blas_ms']:.1f} ms, loops {r['loops_ms']:.1f} ms "
              f"-> {r['speedup']:.1f}x")
    if "s_step" in args.only:
        res["s_step"] = r = bench_s_step(iterations=600 if args.small else 2000,
                                         N=3000 if args.small else 6000)
        print(f"S-step: fixed {r['fixed_steps']} steps {r['fixed_s']:.1f} s (test RMS "
              f"{r['fixed_test_rms']:.3f}), held-out stop after {r['holdout_steps']} steps "
              f"{r['holdout_s']:.1f} s (test RMS {r['holdout_test_rms']:.3f}) -> "
              f"{r['speedup']:.1f}x")
    if "ray" in args.only:
        res["ray"] = r = bench_ray(steps=4 if args.small else 10)
        print(f"SUPERball transitions/s: local 1 thread {r['local_1_thread']:.0f}, Ray 1 worker "
              f"{r['ray_1_workers']:.0f}, 2 workers {r['ray_2_workers']:.0f} -> "
              f"{r['speedup_2_vs_1']:.2f}x; a 2-row call on 2 workers {r['round_trip_ms']:.1f} ms "
              f"(one row's physics locally {r['one_row_local_ms']:.1f} ms)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
