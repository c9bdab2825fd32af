"""Packaging: every package folder is listed in pyproject.toml, the namespace is `gpslab`, the
console scripts resolve, and the installed stack is the one constraints.txt pins."""

import importlib
import importlib.metadata as md
import re
from pathlib import Path

import pytest
import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]


def _pyproject():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _pins() -> dict[str, str]:
    """constraints.txt as {canonical name: pinned version}."""
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            m = re.fullmatch(r"([A-Za-z0-9_.\-]+)==(\S+)", line)
            assert m, f"constraints.txt line {line!r} is not an exact pin 'name==version'"
            pins[canonicalize_name(m.group(1))] = m.group(2)
    return pins


def _declared() -> dict[str, list[Requirement]]:
    """Every requirement of pyproject.toml (dependencies and extras) by canonical name."""
    project = _pyproject()["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in project.get("optional-dependencies", {}).values():
        reqs += [Requirement(r) for r in extra]
    out: dict[str, list[Requirement]] = {}
    for r in reqs:
        out.setdefault(canonicalize_name(r.name), []).append(r)
    return out


def _folder(pkg: str, mapping: dict[str, str]) -> Path:
    """The folder setuptools takes ``pkg`` from (the longest ``package-dir`` prefix)."""
    base = max((k for k in mapping if pkg == k or pkg.startswith(k + ".")), key=len)
    rest = pkg[len(base):].lstrip(".")
    return ROOT / mapping[base] / Path(*rest.split(".")) if rest else ROOT / mapping[base]


def test_every_package_folder_is_listed():
    setup = _pyproject()["tool"]["setuptools"]
    mapping = setup["package-dir"]
    listed = set(setup["packages"])
    for pkg, folder in mapping.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            name = ".".join([pkg, *rel.parts]) if rel.parts else pkg
            assert name in listed, f"{name} ({init.parent}) is missing from pyproject packages"


def test_every_listed_package_has_its_folder():
    setup = _pyproject()["tool"]["setuptools"]
    for pkg in setup["packages"]:
        init = _folder(pkg, setup["package-dir"]) / "__init__.py"
        assert init.is_file(), f"pyproject lists {pkg} but {init} does not exist"


def test_no_generic_top_level_names_are_claimed():
    setup = _pyproject()["tool"]["setuptools"]
    assert all(p == "gpslab" or p.startswith("gpslab.") for p in setup["packages"])


def test_torch_requirement_admits_other_platforms_builds():
    deps = _pyproject()["project"]["dependencies"]
    torch = [d for d in deps if canonicalize_name(Requirement(d).name) == "torch"]
    assert torch and "==" not in torch[0], "users elsewhere must get their platform's torch wheel"


@pytest.mark.parametrize("name", sorted(_pins()))
def test_pin_is_declared_and_admitted_by_pyproject(name):
    """Each pin is a package pyproject.toml asks for, and inside every range it gives."""
    reqs = _declared().get(name)
    assert reqs, f"constraints.txt pins {name}, which pyproject.toml does not require"
    pin = Version(_pins()[name])
    for r in reqs:
        assert r.specifier.contains(pin, prereleases=True), (
            f"constraints.txt pins {name}=={pin}, outside pyproject's {r}")


@pytest.mark.parametrize("name", sorted(_pins()))
def test_installed_version_is_the_pin(name):
    """The environment the tests run in is the pinned stack (PEP 440 matching, so a local
    build tag such as torch's ``+cpu`` matches its release)."""
    try:
        installed = md.version(name)
    except md.PackageNotFoundError:
        pytest.skip(f"{name} is not installed (its extra is not part of this environment)")
    spec = Requirement(f"{name}=={_pins()[name]}").specifier
    assert spec.contains(Version(installed), prereleases=True), (
        f"{name} {installed} is installed, constraints.txt pins {_pins()[name]}")


def test_console_scripts_resolve_to_callables():
    scripts = _pyproject()["project"].get("scripts", {})
    assert scripts, "pyproject.toml declares no [project.scripts]"
    for name, target in scripts.items():
        module, _, attr = target.partition(":")
        obj = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
        assert callable(obj), f"{name} = {target!r} is not callable"


def test_installed_entry_points_match_pyproject():
    """A console script added to pyproject.toml is only on PATH after reinstalling."""
    declared = _pyproject()["project"].get("scripts", {})
    try:
        dist = md.distribution("gpslab")
    except md.PackageNotFoundError:
        pytest.skip("gpslab is not installed")
    installed = {e.name: e.value for e in dist.entry_points
                 if e.group == "console_scripts"}
    assert installed == declared, "installed metadata is stale: run `pip install -e .`"


@pytest.mark.parametrize("module", ["gpslab.envs", "gpslab.algos", "gpslab.scripts", "gpslab.configs"])
def test_subpackages_import_from_their_folders(module):
    mod = importlib.import_module(module)
    folder = _pyproject()["tool"]["setuptools"]["package-dir"][module]
    assert Path(mod.__file__).parent == ROOT / folder
