"""Packaging: every package folder is listed in pyproject.toml, the namespace is `gpslab`, the
console scripts resolve, and the installed stack is the one constraints.txt pins."""

import importlib
import importlib.metadata as md
import re
from pathlib import Path

import numpy as np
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


# -- the shipped policies (package data of gpslab.policies) -----------------------------------------
def test_shipped_policies_are_the_table_and_the_files():
    import gpslab.policies as shipped
    from gpslab.serialization import load_arrays

    assert "superball_mdgps" in shipped.names()
    assert shipped.names() == sorted(shipped.SHIPPED), "a shipped file without its row (or a row "
    "without its file) in gpslab.policies.SHIPPED"
    folder = Path(shipped.__file__).parent
    for name, row in shipped.SHIPPED.items():
        file = shipped.path(name)
        assert file == folder / f"{name}.safetensors" and file.is_file()
        assert shipped.path(f"{name}.safetensors") == file
        _, meta = load_arrays(file)
        assert (meta["class"], meta["env_id"]) == (row.algorithm, row.env_id), name
        assert f"`{name}`" in (folder / "README.md").read_text(), f"{name} not in README.md"


@pytest.mark.parametrize("name", ["nope", "../configs/train", "superball_mdgps.zip", "", None, 3])
def test_an_unknown_shipped_name_is_refused_with_the_known_ones(name):
    import gpslab.policies

    with pytest.raises(ValueError, match=r"shipped ones are \['superball_mdgps'"):
        gpslab.policies.path(name)


def test_load_by_name_takes_the_class_from_the_header():
    import gymnasium

    import gpslab.policies
    from gpslab.algos import MDGPS, load_policy

    model = load_policy("superball_mdgps")
    assert type(model) is MDGPS and model.env is not None  # the env re-made from the header
    obs, _ = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=5).reset(options={"face": 0})
    action, _ = model.predict(obs)
    ref, _ = MDGPS.load(gpslab.policies.path("superball_mdgps")).predict(obs)
    assert action.shape == (12,) and np.array_equal(action, ref)


@pytest.mark.parametrize("cls_name", ["os.system", "__import__", "Nope", "mdgps", "", None, ["MDGPS"]])
def test_a_header_class_that_is_no_algorithm_is_refused(tmp_path, cls_name):
    """The class a file names is looked up among gps-train's algorithms, by exact name: no
    module the file names is imported."""
    from gpslab.algos.registry import algorithm_of_file
    from gpslab.serialization import PolicyFileError, save_arrays

    file = save_arrays(tmp_path / "x", {"a": np.zeros(2)}, kind="MDGPS",
                       metadata={"class": cls_name})
    with pytest.raises(PolicyFileError, match="header names the class"):
        algorithm_of_file(file)


def test_gps_train_resolves_a_shipped_name_and_lists_them_for_an_unknown_one(tmp_path, monkeypatch):
    from omegaconf import OmegaConf

    import gpslab.policies
    from gpslab.algos import MDGPS
    from gpslab.algos.config import ConfigError
    from gpslab.scripts import train

    monkeypatch.chdir(tmp_path)
    shipped = str(gpslab.policies.path("superball_mdgps"))
    assert train._policy_file("superball_mdgps") == shipped
    assert train._policy_file("superball_mdgps.safetensors") == shipped
    assert train._policy_file("sub/superball_mdgps") == "sub/superball_mdgps"  # a path: as given
    (tmp_path / "superball_mdgps.safetensors").write_bytes(b"")  # a file of that name wins
    assert train._policy_file("superball_mdgps") == "superball_mdgps"
    cfg = OmegaConf.create({"mode": "eval", "eval": {"policy": "nope"}})
    with pytest.raises(ConfigError, match=r"eval.policy: .*nope.*\['superball_mdgps', 'superball_robot'\]"):
        train._build(cfg, MDGPS, None, tmp_path / "run")
