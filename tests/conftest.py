"""Shared test helpers, and a session-end check that the tests wrote nothing into the checkout."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
#: folders that tools (pytest, Python, hypothesis, pytest-benchmark, ruff, pip) keep in a checkout
CACHES = frozenset({".git", ".pytest_cache", "__pycache__", ".hypothesis", ".benchmarks", ".venv",
                    ".ruff_cache"})
#: untracked files people edit in a checkout (new modules, docs, configs): never test output
SOURCE_SUFFIXES = frozenset({".py", ".md", ".yaml", ".toml"})
_BEFORE = pytest.StashKey["set[str] | None"]()  # stray_paths() at the start of the session


def _is_cache(rel: str) -> bool:
    return any(part in CACHES or part.endswith(".egg-info") for part in Path(rel).parts)


def stray_paths(root: Path = ROOT) -> set[str] | None:
    """The untracked and git-ignored files and folders under ``root`` (paths relative to it,
    folders with a trailing ``/``), the contents of ignored folders listed too, tool caches left
    out; None when ``root`` is not a git checkout (or git is missing)."""
    try:
        out = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "-z",
                              "--ignored=matching", "--untracked-files=all"],
                             capture_output=True, check=True, timeout=120,
                             env=dict(os.environ, GIT_OPTIONAL_LOCKS="0")).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    paths = set()
    for entry in out.decode(errors="surrogateescape").split("\0"):
        code, rel = entry[:3], entry[3:]
        if code not in ("?? ", "!! ") or _is_cache(rel):
            continue
        if code == "?? " and Path(rel).suffix in SOURCE_SUFFIXES:
            continue
        paths.add(rel)
        if rel.endswith("/"):  # an ignored folder (git lists only its name): what is in it
            for dirpath, dirnames, filenames in os.walk(root / rel):
                dirnames[:] = [d for d in dirnames if not _is_cache(d)]
                base = Path(dirpath).relative_to(root).as_posix()
                paths.update(f"{base}/{d}/" for d in dirnames)
                paths.update(f"{base}/{f}" for f in filenames)
    return paths


#: MuJoCo's warnings during the tests (its default handler appends them to MUJOCO_LOG.TXT in
#: the working directory, i.e. the checkout: Gymnasium's HalfCheetah-v5 XML warns on every
#: compile, an unstable simulation warns once per data). Kept here instead; the simulators
#: detect instability from MuJoCo's warning counters and NaNs, never from this text.
MUJOCO_WARNINGS: list[str] = []


def _install_mujoco_warning_handler() -> None:
    try:
        import mujoco
    except ImportError:  # pragma: no cover - mujoco is a core dependency
        return
    mujoco.set_mju_user_warning(MUJOCO_WARNINGS.append)


_install_mujoco_warning_handler()


class CheckoutWriteWarning(UserWarning):
    """A file or folder appeared at the top of the checkout while a test ran."""


@pytest.fixture(autouse=True)
def _name_the_test_that_writes_into_the_checkout():
    """Warn, attributed to the test, when a new entry appears at the top of the checkout while
    it runs (outputs/, multirun/, MUJOCO_LOG.TXT, a figure): the session-end check below fails
    the run, this says which test to fix. A directory listing: cheap enough for every test."""
    before = set(os.listdir(ROOT))
    yield
    new = sorted(n for n in set(os.listdir(ROOT)) - before if not _is_cache(n))
    if new:
        import warnings

        warnings.warn(CheckoutWriteWarning(f"{new} appeared in {ROOT} while this test ran: "
                                           "tests write to tmp_path"), stacklevel=1)


@pytest.fixture
def in_tmp_dir(tmp_path, monkeypatch):
    """Run the test with ``tmp_path`` as its working directory, for code that writes there by
    itself (MuJoCo logs an unstable simulation to MUJOCO_LOG.TXT in the working directory)."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def pytest_sessionstart(session):
    if not hasattr(session.config, "workerinput"):  # the xdist controller (or a plain run) only
        session.config.stash[_BEFORE] = stray_paths()


def pytest_sessionfinish(session, exitstatus):
    """Fail the run when the checkout gained files or folders while it ran (run folders in
    outputs/ or multirun/, figures, policies, MUJOCO_LOG.TXT, ...): tests write to tmp_path."""
    before = session.config.stash.get(_BEFORE, None)
    if before is None:
        return
    new = sorted((stray_paths() or set()) - before)
    if not new:
        return
    shown = "\n".join(f"  {ROOT / p}" for p in new[:30])
    more = f"\n  ... and {len(new) - 30} more" if len(new) > 30 else ""
    message = (f"the tests wrote {len(new)} new path(s) into the checkout (tests must write only "
               f"to tmp_path):\n{shown}{more}")
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write("\n")
        reporter.write_sep("=", "files left in the checkout", red=True)
        reporter.write_line(message)
    else:
        print(message)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED


def count_rows(sim):
    """Wrap ``sim.step_state`` (the raw simulator's own, as an instance attribute) so that
    every row it evaluates is counted in ``sim.rows_evaluated`` (resettable): an independent
    count to check the library's transition accounting against. Returns ``sim``."""
    raw = sim.step_state
    sim.rows_evaluated = 0

    def step_state(x, u):
        sim.rows_evaluated += np.atleast_2d(x).shape[0]
        return raw(x, u)

    sim.step_state = step_state
    return sim


@pytest.fixture
def step_state_counter():
    """:func:`count_rows`, as a fixture."""
    return count_rows


def edit_header(src, dst, key, **changes):
    """Copy a safetensors file, changing one tensor's header entry (dtype or shape) in place:
    the bytes stay, only what they are said to be changes."""
    import json
    import struct

    raw = src.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    header[key].update(changes)
    blob = json.dumps(header).encode()
    dst.write_bytes(struct.pack("<Q", len(blob)) + blob + raw[8 + n:])
