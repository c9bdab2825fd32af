"""Helpers of the kill tests: a ``gps-train`` run in a subprocess, waited on until a chosen
moment of its run, killed with SIGKILL (no cleanup code runs), and its outputs read back."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

#: SUMMARY keys that differ between two runs of the same configuration (timings, file paths)
UNSTABLE_KEYS = ("wall_time_s", "train_wall_s")


def gps_train_cmd(*args: str) -> list[str]:
    """The command line of ``gps-train`` with ``args``."""
    return [sys.executable, "-m", "gpslab.scripts.train", *args]


def gps_train(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``gps-train`` to its end (output captured)."""
    return subprocess.run(gps_train_cmd(*args), capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, MUJOCO_GL="egl"))


def start(*args: str) -> subprocess.Popen:
    """Start ``gps-train`` in the background (its output discarded)."""
    return subprocess.Popen(gps_train_cmd(*args), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=dict(os.environ, MUJOCO_GL="egl"))


def wait_for(cond, proc: subprocess.Popen, timeout: float = 300, poll: float = 0.2) -> None:
    """Poll ``cond()`` until it holds; fail if ``proc`` ends first or ``timeout`` passes."""
    t0 = time.time()
    while not cond():
        assert proc.poll() is None, "the run ended before it could be killed"
        assert time.time() - t0 < timeout, "timed out waiting for the run"
        time.sleep(poll)


def kill(proc: subprocess.Popen) -> None:
    """SIGKILL ``proc`` and reap it."""
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def progress_rows(run: Path) -> list[dict[str, str]]:
    """The rows of a run's ``progress.csv``."""
    with (run / "progress.csv").open() as fh:
        return list(csv.DictReader(fh))


def checkpoint_results(path: Path) -> dict | None:
    """The JSON ``results`` of a safetensors checkpoint (None while there is none yet)."""
    from gpslab.serialization import load_arrays

    if not path.is_file():
        return None
    return load_arrays(path)[1]["results"]


def summary(run: Path) -> dict:
    """A run's ``summary.json`` without the keys that differ between identical runs and
    without the paths (they name the run's own folder)."""
    s = json.loads((run / "summary.json").read_text())
    return {k: v for k, v in s.items() if k not in UNSTABLE_KEYS
            and not (isinstance(v, str) and str(run) in v)}


def assert_same_summary(a: dict, b: dict, rtol: float = 1e-9) -> None:
    """The same keys, the same strings and flags, numbers (nested in lists) equal to ``rtol``."""
    import numpy as np

    assert sorted(a) == sorted(b)
    for key in a:
        va, vb = a[key], b[key]
        if isinstance(va, (bool, str)) or va is None:
            assert va == vb, key
        else:
            np.testing.assert_allclose(np.asarray(va, dtype=float), np.asarray(vb, dtype=float),
                                       rtol=rtol, atol=1e-12, err_msg=key)


def assert_same_tensors(a: Path, b: Path, rtol: float = 1e-9) -> None:
    """Two safetensors files hold the same tensors, equal to ``rtol``."""
    import numpy as np

    from gpslab.serialization import load_arrays

    ta, tb = load_arrays(a)[0], load_arrays(b)[0]
    assert sorted(ta) == sorted(tb)
    for key in ta:
        np.testing.assert_allclose(ta[key], tb[key], rtol=rtol, atol=1e-12, err_msg=key)
