"""A simulator whose batched transition runs on a Ray cluster: one training run's sampling
spread over several processes or machines (``algo.sampler=ray``).

:class:`RaySimulator` implements the simulator protocol (:mod:`gpslab.simulator`) around a
local copy of the env's simulator. Everything but ``step_state`` (observations, costs, state
differences, control limits, ...) is the local copy's; ``step_state(x (B, n), u (B, m))``
splits its B rows into one contiguous chunk per worker, steps each chunk on a Ray actor that
holds its own copy of the env (made from the same Gymnasium id and keyword arguments), and
stacks the answers in row order. Every batched rollout of an algorithm (MDGPS's samples, the
MPC closed loops of ``init=mpc``, finite differences) goes through it unchanged, and the
counted wrapper the algorithm keeps around it counts the transitions where they are asked for,
as for a local simulator.

**Results equal the local simulator's bit for bit** wherever ``step_state`` treats its rows
independently, which every gpslab simulator does (numpy elementwise steps, one MuJoCo data per
row): the random numbers are drawn on the driver as before, the policy is evaluated there on
the whole batch, and a row's transition does not depend on which process computes it (tested
against the local sampler on a whole MDGPS run).

The driver talks to the workers once per control step; each worker's share is
``B / workers`` rows of physics. With SUPERball's 120 rows of 0.1 s (20 MuJoCo steps each)
the physics dominates the round trip (docs/benchmarks.md has the measured throughput and the
cost model).

``address``: None starts a new local Ray instance with ``workers`` CPUs (unless this process
has one already); a Ray address
(``"auto"``, ``"ray://host:10001"``) joins that cluster. Ray is an optional dependency
(``pip install gpslab[ray]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["RaySimulator", "env_recipe", "use_ray"]


def env_recipe(env: Any) -> tuple[str, dict[str, Any]]:
    """(Gymnasium id, keyword arguments) that remake ``env`` in another process: its
    ``spec``'s. ``ValueError`` for an env that was not made by ``gymnasium.make``."""
    spec = getattr(env, "spec", None)
    if spec is None or getattr(spec, "id", None) is None:
        raise ValueError("sampler='ray' rebuilds the env in each worker from its Gymnasium id: "
                         f"pass an env made by gymnasium.make (got {type(env).__name__} without "
                         "a spec)")
    return spec.id, dict(spec.kwargs or {})


def _ray():
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - ray is in the dev install
        raise ImportError("sampler='ray' needs Ray: pip install 'gpslab[ray]'") from exc
    return ray


class _Worker:
    """A Ray actor's state: the env's simulator, stepping the rows it is sent."""

    def __init__(self, env_id: str, kwargs: dict[str, Any], threads: int):
        import gymnasium

        import gpslab  # noqa: F401  (registers the gpslab/ ids)
        from gpslab.simulator import as_simulator
        from gpslab.threads import set_thread_limits

        set_thread_limits(threads)
        if "nthread" in kwargs:  # MuJoCo rollout pools: the worker's share of the cores
            kwargs = {**kwargs, "nthread": threads}
        self.sim = as_simulator(gymnasium.make(env_id, **kwargs))

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.sim.step_state(x, u)


class RaySimulator:
    """``sim`` with its ``step_state`` on ``workers`` Ray actors (module docstring).

    Parameters
    ----------
    sim : the local simulator (its other methods serve the driver).
    env : the Gymnasium env ``sim`` belongs to (its id and kwargs remake it in the workers).
    workers : int >= 1, actors (each ``threads`` threads, 1 CPU of Ray's accounting).
    address : None (a local instance) or a Ray cluster address.
    """

    def __init__(self, sim: Any, env: Any, *, workers: int = 2, address: str | None = None,
                 threads: int = 1):
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) \
                or workers < 1:
            raise ValueError(f"ray_workers must be an integer >= 1, got {workers!r}")
        env_id, kwargs = env_recipe(env)
        ray = _ray()
        if not ray.is_initialized():
            if address is None:
                ray.init(address="local", num_cpus=int(workers), include_dashboard=False,
                         log_to_driver=False, configure_logging=False)
            else:
                ray.init(address=address, log_to_driver=False, configure_logging=False)
        actor = ray.remote(num_cpus=1)(_Worker)
        object.__setattr__(self, "sim", sim)
        object.__setattr__(self, "workers", int(workers))
        object.__setattr__(self, "_actors", [actor.remote(env_id, kwargs, int(threads))
                                             for _ in range(int(workers))])

    #: no compiled rollout: every rollout steps through :meth:`step_state`, i.e. the workers
    native_step = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.sim, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self.sim, name, value)

    def step_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The batched transition, rows split over the workers (equal to ``sim.step_state``)."""
        x, u = np.atleast_2d(np.asarray(x, dtype=float)), np.atleast_2d(np.asarray(u, dtype=float))
        if x.shape[0] != u.shape[0]:
            raise ValueError(f"x and u must have the same rows, got {x.shape} and {u.shape}")
        k = min(self.workers, x.shape[0])  # contiguous chunks, in row order
        futures = [a.step.remote(xc, uc) for a, xc, uc in
                   zip(self._actors, np.array_split(x, k), np.array_split(u, k))]
        return np.concatenate(_ray().get(futures), axis=0)

    def close(self) -> None:
        """Stop the actors (the Ray instance stays up for others)."""
        ray = _ray()
        for a in self._actors:
            ray.kill(a)
        object.__setattr__(self, "_actors", [])

    def __repr__(self) -> str:
        return f"RaySimulator({self.sim!r}, workers={self.workers})"


def use_ray(counted_sim: Any, env: Any, *, workers: int, address: str | None = None) -> None:
    """Put a counted simulator's simulator on Ray workers, in place (its count goes on);
    nothing happens when it is there already."""
    if not isinstance(counted_sim.sim, RaySimulator):
        object.__setattr__(counted_sim, "sim", RaySimulator(counted_sim.sim, env,
                                                            workers=workers, address=address))
