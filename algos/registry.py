"""The one registry of gpslab's algorithms: ``algo.name`` -> class.

An algorithm registers itself by naming itself in its class statement,
``class ILQR(BaseAlgorithm, name="ilqr")`` (:meth:`BaseAlgorithm.__init_subclass__`); the
built-in ones are imported on first lookup from ``gpslab.algos.<name>`` (a module, or a package
holding the class in its ``algorithm`` module), so that looking up one algorithm never imports
the others (torch, numba).
"""

from __future__ import annotations

__all__ = ["REGISTRY", "algorithm_of_file", "available_algorithms", "get_algorithm", "load_policy"]

REGISTRY: dict[str, type] = {}


def _builtin_names() -> list[str]:
    """The algorithm names of gps-train's ``algo`` config group (``configs/algo/*.yaml``)."""
    from importlib.resources import files

    return sorted(f.name.removesuffix(".yaml") for f in files("gpslab.configs").joinpath("algo")
                  .iterdir() if f.name.endswith(".yaml"))


def get_algorithm(name: str) -> type:
    """The algorithm class registered as ``name``, importing ``gpslab.algos.<name>`` when it
    is not registered yet; ``ValueError`` naming the known ones otherwise."""
    # a module gpslab.algos.<name>, or a package whose algorithm is in its ``algorithm`` module
    for module in (f"gpslab.algos.{name}", f"gpslab.algos.{name}.algorithm"):
        if name in REGISTRY or not (isinstance(name, str) and name.isidentifier()):
            break
        import importlib

        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name not in (module, module.rpartition(".")[0]):  # a missing dependency
                raise
    if name not in REGISTRY:
        raise ValueError(f"algo.name must be one of {available_algorithms()}, got {name!r}")
    return REGISTRY[name]


def available_algorithms() -> list[str]:
    """The algorithm names gps-train knows: those registered and those of its config group
    (nothing is imported to list them)."""
    return sorted(set(REGISTRY) | set(_builtin_names()))


def load_policy(policy, env=None, **kwargs):
    """A gpslab policy file as a model of the algorithm class its header names (``"class"``,
    e.g. ``MDGPS``), loaded with that class's ``load(path, env, **kwargs)`` (``env`` None
    re-makes the env the file was trained on). ``policy``: a shipped name
    (:func:`gpslab.policies.names`) or a file (:func:`gpslab.policies.resolve`). The class is
    looked up here among gps-train's own algorithms (:func:`algorithm_of_file`), never
    imported from a name the file gives, and no code from the file runs."""
    from gpslab.policies import resolve

    file = resolve(policy)
    return algorithm_of_file(file).load(file, env=env, **kwargs)


def algorithm_of_file(file) -> type:
    """The algorithm class that reads the gpslab file ``file``: its header's ``"class"``
    (``"MDGPS"``) mapped onto its registry name (``"mdgps"``) among :func:`available_algorithms`
    (the names of gps-train's ``algo`` group: a name outside it is refused before anything is
    imported), the class found required to carry that exact name.
    :class:`gpslab.serialization.PolicyFileError` otherwise."""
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
