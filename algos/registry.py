"""The one registry of gpslab's algorithms: ``algo.name`` -> class.

An algorithm registers itself by naming itself in its class statement,
``class ILQR(BaseAlgorithm, name="ilqr")`` (:meth:`BaseAlgorithm.__init_subclass__`); the
built-in ones are imported on first lookup from ``gpslab.algos.<name>`` (a module, or a package
holding the class in its ``algorithm`` module), so that looking up one algorithm never imports
the others (torch, numba).
"""

from __future__ import annotations

__all__ = ["REGISTRY", "available_algorithms", "get_algorithm"]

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
