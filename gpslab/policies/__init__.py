"""Trained policies shipped inside the package, loadable by name after ``pip install gpslab``.

The files are package data (``gpslab/policies/<name>.safetensors``: pickle-free gpslab files,
safetensors arrays + a JSON header, see docs/file_format.md), so an installed wheel holds them
as a clone does::

    import gpslab.policies
    gpslab.policies.names()                        # ['superball_mdgps', 'superball_robot']
    model = gpslab.policies.load("superball_mdgps")   # the class named in the file's header
    # or, with the class chosen by the caller:
    from gpslab.algos import MDGPS
    model = MDGPS.load(gpslab.policies.path("superball_mdgps"))

and ``gps-train experiment=superball mode=eval eval.policy=superball_mdgps`` evaluates one.
:data:`SHIPPED` says what each one is and which command produced it (README.md beside the files
says the same for readers of the repository).

Layers: this package lives under the core's folder so that its files install with ``gpslab``,
but :func:`load` sits above the algorithms (it looks the file's class up in their registry):
it imports :mod:`gpslab.algos` inside the function only, so importing ``gpslab.policies``
loads no algorithm, env, report or script (tests/test_layers.py checks both).
"""

from __future__ import annotations

import atexit
import contextlib
from dataclasses import dataclass
from importlib.resources import as_file, files
from pathlib import Path
from typing import Any

__all__ = ["SHIPPED", "ShippedPolicy", "load", "names", "path", "resolve"]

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


def load(name: str, env: Any = None, **kwargs):
    """The shipped policy ``name`` (see :func:`path`) as a model of the algorithm class its
    header names (``"class"``, e.g. ``MDGPS``), loaded with that class's ``load(path, env,
    **kwargs)``: ``env`` None re-makes the env the file was trained on. The class name is looked
    up in the algorithm registry (:func:`gpslab.algos.registry.get_algorithm`) among gps-train's
    own algorithms only, never imported from a name the file gives, and no code from the file
    runs. :class:`gpslab.serialization.PolicyFileError` (a ``ValueError``) for a file whose
    class is not one of them. ``name`` may also be the path of a gpslab policy file
    (:func:`resolve`), loaded the same way."""
    file = resolve(name)
    return _algorithm_of(file).load(file, env=env, **kwargs)


def _algorithm_of(file: str | Path) -> type:
    """The algorithm class that reads the gpslab file ``file``: its header's ``"class"``
    (``"MDGPS"``) mapped onto its registry name (``"mdgps"``) among :func:`available_algorithms
    <gpslab.algos.registry.available_algorithms>` (the names of gps-train's ``algo`` group: a
    name outside it is refused before anything is imported), the class found required to carry
    that exact name. :class:`gpslab.serialization.PolicyFileError` otherwise."""
    # above the algorithms (module docstring): imported here, never when this package is
    from gpslab.algos.registry import available_algorithms, get_algorithm
    from gpslab.serialization import PolicyFileError, load_arrays

    _, meta = load_arrays(file)
    cls_name = meta.get("class") if isinstance(meta, dict) else None
    known = available_algorithms()
    if not isinstance(cls_name, str) or cls_name.lower() not in known:
        raise PolicyFileError(f"{str(file)!r}: its header names the class {cls_name!r}, not one "
                              f"of gpslab's algorithms {known}")
    cls = get_algorithm(cls_name.lower())
    if cls.__name__ != cls_name:
        raise PolicyFileError(f"{str(file)!r}: its header names the class {cls_name!r}; "
                              f"algo.name={cls_name.lower()!r} is {cls.__name__}")
    return cls
