"""Packaging: every package folder is listed in pyproject.toml and the namespace is `gpslab`."""

from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]


def _pyproject():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_package_folder_is_listed():
    setup = _pyproject()["tool"]["setuptools"]
    mapping = setup["package-dir"]
    listed = set(setup["packages"])
    for pkg, folder in mapping.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            name = ".".join([pkg, *rel.parts]) if rel.parts else pkg
            assert name in listed, f"{name} ({init.parent}) is missing from pyproject packages"


def test_no_generic_top_level_names_are_claimed():
    setup = _pyproject()["tool"]["setuptools"]
    assert all(p == "gpslab" or p.startswith("gpslab.") for p in setup["packages"])


def test_torch_requirement_admits_the_reference_build():
    deps = _pyproject()["project"]["dependencies"]
    torch = [d for d in deps if d.startswith("torch")]
    assert torch and "==" not in torch[0], "users elsewhere must get their platform's torch wheel"
    constraints = (ROOT / "constraints.txt").read_text()
    assert "torch==2.13.0" in constraints


@pytest.mark.parametrize("module", ["gpslab.envs", "gpslab.algos", "gpslab.scripts", "gpslab.configs"])
def test_subpackages_import_from_their_folders(module):
    import importlib

    mod = importlib.import_module(module)
    folder = _pyproject()["tool"]["setuptools"]["package-dir"][module]
    assert Path(mod.__file__).parent == ROOT / folder
