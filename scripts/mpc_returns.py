"""Returns of MPC (receding-horizon iLQR) and of full-horizon iLQR on environments gpslab did
not write, through their registered adapters: the figures of ``docs/own_env.md``.

Run ``python -m gpslab.scripts.mpc_returns`` (all three envs, seeds 100-109, MPC only; about
15 minutes on 2 cores) or e.g. ``--env Pendulum-v1 --seeds 500-599 --full-horizon``. Each
episode starts from ``env.reset(seed=s)`` and is scored with the env's own reward; returns are
printed per seed, with their median and mean, MPC's planning time per control step and, with
``--full-horizon``, the return of one iLQR solve over the whole episode from zero controls,
executed through its feedback policy from the same start.

The seeds of the reported bars (100-109, 500-599) are used by no test and were not used to
choose the settings below (those were tried on seeds 2000-2019).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

__all__ = ["CONFIGS", "RECIPES", "evaluate", "full_horizon_return", "main", "run_episode"]

#: the MPC recipe (configs/mpc/<name>.yaml, shared with the experiments) of each registered
#: adapter; ``window``: the planning window in control steps (the episode is the env's own)
RECIPES: dict[str, str] = {"Pendulum-v1": "pendulum_v1",
                           "dm_control/pendulum-swingup-v0": "dm_pendulum",
                           "InvertedPendulum-v5": "inverted_pendulum"}


def recipe(name: str) -> dict:
    """The MPC options of the recipe ``configs/mpc/<name>.yaml`` (a plain dict)."""
    from importlib import resources

    from omegaconf import OmegaConf

    text = (resources.files("gpslab.configs") / "mpc" / f"{name}.yaml").read_text()
    return OmegaConf.to_container(OmegaConf.create(text), resolve=True)


#: MPC settings per registered adapter (docs/own_env.md quotes them), read from the recipes
CONFIGS: dict[str, dict] = {env_id: recipe(name) for env_id, name in RECIPES.items()}


def run_episode(env, model, seed: int, max_steps: int | None = None) -> tuple[float, int]:
    """One episode of ``model.predict`` and the env's own step from ``env.reset(seed=seed)``:
    (return, steps) (:func:`gpslab.reports.episodes.run_episode`)."""
    from gpslab.reports.episodes import run_episode as episode

    ep = episode(env, model, seed=seed, max_steps=max_steps)
    return ep.ret, ep.steps


def full_horizon_return(sim, seed: int, horizon: int, max_iter: int = 100) -> float:
    """iLQR over the whole episode from zero controls (the guide's full-horizon recipe),
    executed through its feedback policy from the same reset."""
    from gpslab.algos import ILQR

    sim.env.reset(seed=seed)
    model = ILQR(sim, horizon=horizon, x0=sim.get_state(), init="zeros",
                 max_iter=max_iter).learn()
    return run_episode(sim.env, model, seed)[0]


def evaluate(name: str, seeds, *, full_horizon: bool = False, max_steps: int | None = None,
             config: dict | None = None) -> dict:
    """MPC (and optionally full-horizon iLQR) returns of ``name``'s recipe over ``seeds``."""
    from gpslab.adapters import make_adapter
    from gpslab.algos import MPC

    sim = make_adapter(name)
    model = MPC(sim, **(config if config is not None else CONFIGS[name]))
    t0 = time.perf_counter()
    rets, steps = [], []
    for s in seeds:
        r, k = run_episode(sim.env, model, int(s), max_steps)
        rets.append(r)
        steps.append(k)
    out = {"env": name, "seeds": [int(s) for s in seeds], "mpc_returns": rets, "steps": steps,
           "mpc_median": float(np.median(rets)), "mpc_mean": float(np.mean(rets)),
           "mpc_min": float(np.min(rets)), "ms_per_step_median": float(np.median(model.step_ms)),
           "control_period_ms": 1e3 * sim.dt, "wall_s": time.perf_counter() - t0}
    if full_horizon:
        T = max(steps)
        fh = [full_horizon_return(sim, int(s), T) for s in seeds]
        out.update(full_returns=fh, full_median=float(np.median(fh)),
                   full_mean=float(np.mean(fh)))
    return out


def _seeds(text: str) -> list[int]:
    if "-" in text:
        lo, hi = (int(v) for v in text.split("-"))
        return list(range(lo, hi + 1))
    return [int(v) for v in text.split(",")]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", action="append", choices=sorted(CONFIGS),
                   help="env id (repeatable; default: all three)")
    p.add_argument("--seeds", default="100-109", help="'lo-hi' or 'a,b,c' (default 100-109)")
    p.add_argument("--full-horizon", action="store_true",
                   help="also full-horizon iLQR from zero controls on the same starts")
    args = p.parse_args(argv)
    seeds = _seeds(args.seeds)
    for name in args.env or list(CONFIGS):
        res = evaluate(name, seeds, full_horizon=args.full_horizon)
        print(f"{name}  {CONFIGS[name]}  seeds {args.seeds}")
        print("  MPC returns: " + ", ".join(f"{r:.1f}" for r in res["mpc_returns"]))
        print(f"  MPC median {res['mpc_median']:.1f}  mean {res['mpc_mean']:.1f}  min "
              f"{res['mpc_min']:.1f}  ({res['ms_per_step_median']:.1f} ms per step median, "
              f"control period {res['control_period_ms']:.0f} ms; {res['wall_s']:.0f} s)")
        if args.full_horizon:
            print("  full-horizon iLQR returns: "
                  + ", ".join(f"{r:.1f}" for r in res["full_returns"]))
            print(f"  full-horizon median {res['full_median']:.1f}  mean {res['full_mean']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
