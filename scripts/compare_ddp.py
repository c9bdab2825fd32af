"""iLQR against DDP (thesis 2.3, 3) on the same problem: cost, iterations and time.

Run::

    python -m gpslab.scripts.compare_ddp --compare-ddp                 # experiment 2
    python -m gpslab.scripts.compare_ddp --compare-ddp --experiment 1

Both are :class:`gpslab.algos.ILQR` (DDP is ``second_order=True``); see docs/benchmarks.md.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

__all__ = ["compare_ddp"]


def compare_ddp(env_id: str = "gpslab/Pendulum-track-state-v0", env_kwargs: dict | None = None,
                init: Any = "zeros", repeats: int = 3, **ilqr_kwargs) -> dict[str, dict]:
    """Run iLQR and DDP (``second_order=True``) on the same problem; return their figures.

    Default problem: experiment 2 (``cost="final_only"``, N = 137, |u| <= 5, zero init).
    For each method: final cost, iterations, best-of-``repeats`` wall time (s, after a warm-up
    run that compiles the kernels), ms per iteration and its mean parts (derivatives, backward
    pass, line search), env transitions, and the iterations and time it took to get within
    1e-6 (relative) of the better of the two final costs.
    """
    import gymnasium

    import gpslab  # noqa: F401
    from gpslab.algos import ILQR

    env_kwargs = dict(cost="final_only", horizon=137, max_torque=5.0) if env_kwargs is None \
        else dict(env_kwargs)
    out: dict[str, dict] = {}
    runs = {}
    for name, second in (("ilqr", False), ("ddp", True)):
        env = gymnasium.make(env_id, **env_kwargs)
        ILQR(env, init=init, second_order=second, seed=0, **ilqr_kwargs).learn()  # warm-up
        best = None
        for _ in range(max(1, repeats)):
            model = ILQR(env, init=init, second_order=second, seed=0, **ilqr_kwargs)
            t0 = time.perf_counter()
            model.learn()
            wall = time.perf_counter() - t0
            if best is None or wall < best[0]:
                best = (wall, model)
        runs[name] = best
    target = min(m.cost for _, m in runs.values())
    for name, (wall, model) in runs.items():
        costs = np.array([h["cost"] for h in model.history])
        times = np.cumsum([h["time_s"] for h in model.history])
        hit = np.flatnonzero(costs <= target * (1 + 1e-6) + 1e-12)
        its = model.history[1:]
        parts = {f"ms_{p}": 1e3 * float(np.mean([h.get(f"time_{p}_s", 0.0) for h in its]))
                 for p in ("derivatives", "backward", "line_search")}
        out[name] = dict(cost=model.cost, iterations=model.n_iter, wall_s=wall,
                         ms_per_iteration=1e3 * wall / max(model.n_iter, 1), **parts,
                         num_timesteps=model.num_timesteps, stop_reason=model.stop_reason,
                         iterations_to_target=int(hit[0]) + 1 if hit.size else None,
                         time_to_target_s=float(times[hit[0]]) if hit.size else None,
                         final_state=model.x_bar[-1].tolist())
    return out


def _main(argv=None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m gpslab.scripts.compare_ddp",
                                description="iLQR / DDP on the gpslab pendulum")
    p.add_argument("--compare-ddp", action="store_true",
                   help="compare iLQR and DDP on experiment 2 (final_only, N=137, |u|<=5)")
    p.add_argument("--experiment", type=int, choices=(1, 2), default=2,
                   help="1: cost=intermediate, N=240, |u|<=10, init constant 2; "
                        "2: cost=final_only, N=137, |u|<=5, zero init (default)")
    p.add_argument("--repeats", type=int, default=3, help="timed runs per method (best kept)")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be >= 1")
    if args.compare_ddp:
        if args.experiment == 1:
            res = compare_ddp(env_kwargs=dict(cost="intermediate", horizon=240, max_torque=10.0),
                              init="constant", init_value=2.0, repeats=args.repeats)
        else:
            res = compare_ddp(repeats=args.repeats)
        print(json.dumps(res, indent=2))
        return 0
    p.print_help()
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
