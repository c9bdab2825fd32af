"""Benchmark of an MPC-guided network against the MPC it replaces: planning time per control
step of the MPC recipe against ``predict`` of the network, on the same machine in one run,
driving the same env along the same episode.

Run ``python -m gpslab.scripts.bench_distill --policy RUN/policy.safetensors --experiment
pendulum_v1`` (``--experiment`` names the gps-train experiment the policy was trained with: its
env and its ``algo.mpc`` recipe are composed from it). One episode from reset seed ``--seed``:
the network acts alone (its ``predict`` on each observation is timed), then MPC plans from
every state the network visited, in order (timed, its controls discarded): both are timed on
the same states, one after the other (a deployed network does not share the cores with the
planner's thread pools). Prints the medians, the ratio and the control period (docs/mdgps.md quotes it).

Times are wall-clock (``time.perf_counter``) of single calls, as a controller would see them.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

__all__ = ["bench", "main"]


def bench(policy: str, experiment: str, *, seed: int = 20261400, steps: int | None = None,
          overrides: tuple[str, ...] = ()) -> dict:
    """Median ms per control step of the network (``predict``) and of the experiment's MPC
    recipe (``plan`` from the same states), over one episode of ``steps`` (default: the env's)
    from reset seed ``seed``."""
    from hydra import compose, initialize_config_module

    from gpslab.algos import MDGPS
    from gpslab.algos.config import make_env
    from gpslab.algos.mdgps.mpc_guide import make_mpc
    from gpslab.simulator import as_simulator

    with initialize_config_module("gpslab.configs", version_base="1.3"):
        cfg = compose("train", overrides=[f"experiment={experiment}", *overrides])
    env = make_env(cfg)
    sim = as_simulator(env)
    model = MDGPS.load(policy, env=env)
    from omegaconf import OmegaConf

    opts = OmegaConf.to_container(cfg.algo.mpc, resolve=True)
    mpc = make_mpc(sim, opts, seed)
    obs, _ = env.reset(seed=seed)
    T = steps or env.spec.max_episode_steps or 1000
    net_ms, states, ret = [], [], 0.0
    for _ in range(T):  # the network alone drives the episode
        states.append(sim.get_state())
        t0 = time.perf_counter()
        action, _ = model.predict(obs)
        net_ms.append(1e3 * (time.perf_counter() - t0))
        obs, reward, terminated, truncated, _ = env.step(action)
        ret += float(reward)
        if terminated or truncated:
            break
    for k, x in enumerate(states):  # then MPC plans from each state it visited, in order
        mpc.predict_state(x, state=np.array([k]), episode_start=np.array([k == 0]))
    mpc_med, net_med = float(np.median(mpc.step_ms)), float(np.median(net_ms))
    return {"experiment": experiment, "policy": str(policy), "seed": seed, "steps": len(states),
            "network_return": ret, "network_ms_per_step": net_med, "mpc_ms_per_step": mpc_med,
            "speedup": mpc_med / net_med, "control_period_ms": 1e3 * float(sim.dt)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True, help="an MDGPS policy file")
    p.add_argument("--experiment", required=True, help="its gps-train experiment")
    p.add_argument("--seed", type=int, default=20261400, help="the episode's reset seed")
    p.add_argument("--steps", type=int, default=None, help="episode length (default: the env's)")
    p.add_argument("overrides", nargs="*", help="config overrides, e.g. conditions=24")
    a = p.parse_args(argv)
    out = bench(a.policy, a.experiment, seed=a.seed, steps=a.steps, overrides=tuple(a.overrides))
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
