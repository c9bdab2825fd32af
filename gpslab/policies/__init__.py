"""Trained policies shipped inside the package, loadable by name after ``pip install gpslab``.

The files are package data (``gpslab/policies/<name>.safetensors``: pickle-free gpslab files,
safetensors arrays + a JSON header, see docs/file_format.md), so an installed wheel holds them
as a clone does::

    import gpslab.policies
    gpslab.policies.names()                        # ['superball_mdgps', 'superball_robot']
    from gpslab.algos import MDGPS, load_policy
    model = MDGPS.load(gpslab.policies.path("superball_mdgps"))
    model = load_policy("superball_mdgps")         # the class named in the file's header

and ``gps-train experiment=superball mode=eval eval.policy=superball_mdgps`` evaluates one.
:data:`SHIPPED` says what each one is and which command produced it (README.md beside the files
says the same for readers of the repository).

Layers: this package is core (it knows files and names, nothing of the algorithms);
loading a file with the class its header names is :func:`gpslab.algos.registry.load_policy`,
above the algorithms.
"""

from __future__ import annotations

import atexit
import contextlib
from dataclasses import dataclass
from importlib.resources import as_file, files
from pathlib import Path

__all__ = ["SHIPPED", "ShippedPolicy", "names", "path", "resolve"]

SUFFIX = ".safetensors"


@dataclass(frozen=True)
class ShippedPolicy:
    """What a shipped policy is: ``algorithm``, the class that loads it (the ``"class"`` field
    of its header; ``algo.name`` of gps-train is its lower-case registry name); ``env_id``, the
    env it acts on; ``what``, the policy in a line; ``produced_by``, the command and seed that
    trained it and which of that run's files it is."""

    algorithm: str
    env_id: str
    what: str
    produced_by: str


#: name -> description of every shipped policy (tests/test_packaging.py checks that the table and
#: the files agree, and that each file's header names the class given here)
SHIPPED: dict[str, ShippedPolicy] = {
    "superball_mdgps": ShippedPolicy(
        algorithm="MDGPS",
        env_id="gpslab/SUPERball-MJCF-v0",
        what='MDGPS network (3 x 64 ReLU, obs="state") rolling SUPERball along +x, on its own '
             "observation, with no planner or controller (thesis 4.4.2)",
        produced_by="gps-train experiment=superball seed=0, its best_policy.safetensors "
                    "(iteration 10 of 15: the iteration whose slowest belt face rolled fastest "
                    "over 20 s), trained on 2026-12-15",
    ),
    "superball_robot": ShippedPolicy(
        algorithm="Distill",
        env_id="gpslab/SUPERball-MJCF-v0",
        what='DAgger student (3 x 128 ReLU, obs="robot": rod IMUs through an attitude filter '
             "and motor encoders, no positions or velocities) rolling SUPERball towards the "
             "goal bearing in its frame, trained on randomised models from superball_mdgps",
        produced_by="gps-train experiment=superball_robot seed=0 (8 DAgger rounds, 28,800 env "
                    "steps), its policy.safetensors, trained on 2026-12-21",
    ),
}

# as_file() gives a real path for files inside an unzipped install (every wheel install) and a
# temporary copy otherwise (a zipped import); the copies live until the interpreter exits
_files = contextlib.ExitStack()
atexit.register(_files.close)
_paths: dict[str, Path] = {}


def names() -> list[str]:
    """The names of the shipped policies (the ``.safetensors`` files of this package, sorted),
    e.g. ``["superball_mdgps"]``."""
    return sorted(f.name.removesuffix(SUFFIX) for f in files(__name__).iterdir()
                  if f.name.endswith(SUFFIX))


def path(name: str) -> Path:
    """The file of the shipped policy ``name`` (``"superball_mdgps"``; ``"superball_mdgps
    .safetensors"`` is accepted too), found through :mod:`importlib.resources`, so it works in
    a wheel install as in a clone. ``ValueError`` listing the shipped names for any other."""
    stem = name.removesuffix(SUFFIX) if isinstance(name, str) else None
    known = names()
    if stem not in known:
        raise ValueError(f"no shipped policy named {name!r}; the shipped ones are {known}")
    if stem not in _paths:
        _paths[stem] = Path(_files.enter_context(as_file(files(__name__).joinpath(stem + SUFFIX))))
    return _paths[stem]


def resolve(policy: str | Path) -> Path:
    """The file ``policy`` means, as ``gps-train``'s ``eval.policy`` and ``algo=distill``'s
    ``expert`` read it: an existing file as given (with or without its ``.safetensors``
    suffix) first, else the shipped policy of that name (a name holds no path separator).
    ``ValueError`` naming the shipped ones otherwise."""
    import os

    p = Path(policy)
    for cand in (p, p.with_name(p.name + SUFFIX)):
        if p.name and cand.is_file():
            return cand
    text = str(policy)
    if not ({"/", os.sep, os.altsep} - {None}) & set(text):
        return path(text)
    raise ValueError(f"policy file {text!r} does not exist (nor is it the name of a shipped "
                     f"policy: one of {names()})")
