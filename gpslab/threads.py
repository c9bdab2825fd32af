"""Thread counts per job: jobs of a parallel sweep must not oversubscribe the cores.

torch, the BLAS libraries under numpy/scipy and the OpenMP runtimes (torch's, scikit-learn's)
each start one thread per core by default. Two sweep jobs on two cores then run four busy
threads that preempt each other; on the small matrices of gps-train's runs that costs far
more than it gains. gps-train's ``threads`` key (configs/train.yaml) sets one limit for all
of them at the start of each job:

========================  ==================================================================
``threads``               threads per job
========================  ==================================================================
an integer >= 1           that many, in a single run or a multirun alike
``null`` in a single run  the libraries' defaults (nothing is changed)
``null`` in a multirun    the launcher's share of the cores, at least 1 (:func:`launcher_share`):
                          joblib ``cores // n_jobs``; Ray ``hydra.launcher.ray.remote.num_cpus``
                          (Ray's default request is 1 CPU per task); submitit ``cpus_per_task``
                          (default 1); Hydra's basic launcher (one job at a time): defaults
========================  ==================================================================

``cores`` is :func:`available_cores`: the CPUs this process may run on (affinity mask and
cgroup quota, as joblib counts them for ``n_jobs=-1``). The limit goes to
``torch.set_num_threads`` (when torch is loaded; otherwise torch reads ``OMP_NUM_THREADS`` when
it loads), to every BLAS/OpenMP pool already loaded (threadpoolctl) and to ``OMP_NUM_THREADS``,
``MKL_NUM_THREADS`` and ``OPENBLAS_NUM_THREADS``, which libraries loaded later and
subprocesses read. numba is left alone: gpslab's kernels are ``@njit`` without
``parallel=True`` and start no thread pool. Algorithms may still use fewer threads inside
(MDGPS runs its small fits on one thread).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from typing import Any

__all__ = ["ENV_VARS", "apply_thread_limits", "available_cores", "launcher_share",
           "resolve_threads", "rollout_threads", "set_thread_limits", "threads_in_use"]

#: environment variables set to the limit (read by libraries when they load, and inherited by
#: subprocesses)
ENV_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def available_cores() -> int:
    """CPUs this process may use (affinity mask and cgroup CPU quota), at least 1."""
    try:
        from joblib import cpu_count

        return max(1, int(cpu_count()))
    except ImportError:  # joblib comes with scikit-learn; this is a fallback only
        return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                   else (os.cpu_count() or 1))


def rollout_threads() -> int:
    """Threads for a simulator's own rollout pool (``mujoco.rollout``): the CPU count, at most 8
    and at most ``OMP_NUM_THREADS`` when that is set (as gps-train's ``threads`` does for each
    job of a parallel sweep)."""
    n = min(os.cpu_count() or 1, 8)
    try:
        return max(1, min(n, int(os.environ.get("OMP_NUM_THREADS", n))))
    except ValueError:
        return n


def _int_or_none(value: Any) -> int | None:
    if value is None or isinstance(value, bool):
        return None
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def launcher_share(launcher: Mapping[str, Any] | None, cores: int) -> int | None:
    """Threads per job that the multirun ``launcher`` (its ``hydra.launcher`` node) leaves each
    job on ``cores`` CPUs, at least 1; None for a launcher that runs one job at a time.

    joblib: ``cores // n_jobs`` (``n_jobs=-1``: all cores, one job each; ``-k``: ``cores + 1 - k``
    jobs, as joblib counts). Ray: the CPUs each task requests (``ray.remote.num_cpus``, Ray's
    default 1). submitit (local or Slurm): ``cpus_per_task`` (default 1). Any other parallel
    launcher: 1, the one share that cannot oversubscribe.
    """
    launcher = launcher or {}
    target = str(launcher.get("_target_", ""))
    kind = target.rsplit(".", 1)[-1]
    if kind == "BasicLauncher":
        return None
    if kind == "JoblibLauncher":
        n_jobs = _int_or_none(launcher.get("n_jobs"))
        if n_jobs is None or n_jobs == 0:
            jobs = 1
        elif n_jobs < 0:
            jobs = max(1, cores + 1 + n_jobs)
        else:
            jobs = n_jobs
        return max(1, cores // jobs)
    if kind == "RayLauncher":
        remote = (launcher.get("ray") or {}).get("remote") or {}
        cpus = remote.get("num_cpus", 1)
        try:  # Ray accepts fractional CPUs
            cpus = float(cpus)
        except (TypeError, ValueError):
            cpus = 1.0
        return max(1, min(cores, int(cpus)))
    if kind in ("LocalLauncher", "SlurmLauncher") and "submitit" in target:
        cpus = _int_or_none(launcher.get("cpus_per_task")) or 1
        return max(1, min(cores, cpus))
    return 1


def resolve_threads(value: Any, *, multirun: bool, launcher: Mapping[str, Any] | None = None,
                    cores: int | None = None) -> int | None:
    """The thread limit for one job: ``value`` (the ``threads`` key) if it is an integer >= 1;
    for ``None``, :func:`launcher_share` in a multirun and None (library defaults) in a single
    run. Any other value raises ValueError naming ``threads``."""
    if value is not None:
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"threads must be null (automatic) or an integer >= 1, got {value!r}")
        return int(value)
    if not multirun:
        return None
    return launcher_share(launcher, available_cores() if cores is None else int(cores))


def set_thread_limits(n: int) -> None:
    """Limit this process (and its future subprocesses) to ``n`` threads per pool: torch's
    intra-op pool, every loaded BLAS/OpenMP pool, and :data:`ENV_VARS`."""
    for var in ENV_VARS:  # first: a library that loads from here on reads them
        os.environ[var] = str(n)
    torch = sys.modules.get("torch")  # not imported here: a run that never uses torch skips it
    if torch is not None:
        torch.set_num_threads(n)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=n)  # called, not entered: the limits stay for the whole job


def apply_thread_limits(cfg: Mapping[str, Any], error: type[Exception] = ValueError) -> int | None:
    """Apply the ``threads`` key of ``cfg`` (see the module docstring) at the start of a job;
    return the limit applied, or None where the libraries keep their defaults.

    Reads the run mode and the launcher from Hydra's config when Hydra is running (a single
    run otherwise). A bad value raises ``error`` (gps-train passes its ConfigError) naming
    ``threads``, before anything is changed.
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    multirun, launcher = False, None
    if HydraConfig.initialized():
        hc = HydraConfig.get()
        multirun = hc.mode == RunMode.MULTIRUN
        launcher = hc.get("launcher")
    try:
        n = resolve_threads(cfg.get("threads"), multirun=multirun, launcher=launcher)
    except ValueError as exc:
        raise error(str(exc)) from None
    if n is not None:
        set_thread_limits(n)
    return n


def threads_in_use() -> int | None:
    """The threads this job's pools run with now: torch's intra-op count if torch is loaded,
    else the largest pool among the loaded BLAS/OpenMP libraries; None if none is loaded."""
    torch = sys.modules.get("torch")
    if torch is not None:
        return int(torch.get_num_threads())
    from threadpoolctl import threadpool_info

    counts = [int(pool["num_threads"]) for pool in threadpool_info()]
    return max(counts) if counts else None
