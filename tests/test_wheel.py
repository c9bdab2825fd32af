"""The built wheel: every Hydra config file inside it, and a build without setuptools warnings
about the config folders (they are package data, not packages)."""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """Build the wheel from a copy of the sources (a build in the checkout would leave build/
    there); return (wheel path, build output)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    skip = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for folder in sorted(set(setup["package-dir"].values())):
        shutil.copytree(ROOT / folder, src / folder, ignore=skip)
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    out = tmp / "dist"
    code = f"from setuptools import build_meta; print(build_meta.build_wheel({str(out)!r}))"
    res = subprocess.run([sys.executable, "-c", code], cwd=src, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    (wheel,) = out.glob("*.whl")
    return wheel, res.stdout + res.stderr


@pytest.mark.slow
def test_build_prints_no_package_would_be_ignored_warning(built):
    _, log = built
    assert "would be ignored" not in log.lower(), log[-3000:]
    assert "is absent from the `packages` configuration" not in log


@pytest.mark.slow
def test_wheel_holds_every_config_yaml_and_no_test_or_doc(built):
    wheel, _ = built
    names = set(zipfile.ZipFile(wheel).namelist())
    configs = sorted(p.relative_to(ROOT / "configs").as_posix()
                     for p in (ROOT / "configs").rglob("*.yaml"))
    assert len(configs) > 20 and "train.yaml" in configs
    missing = [c for c in configs if f"gpslab/configs/{c}" not in names]
    assert not missing, f"configs missing from the wheel: {missing}"
    extra = sorted(n for n in names if n.startswith("gpslab/configs/") and n.endswith(".yaml")
                   and n.removeprefix("gpslab/configs/") not in configs)
    assert not extra, f"the wheel holds config files the checkout does not: {extra}"
    assert not any(n.startswith(("tests/", "docs/")) or "/tests/" in n for n in names)
    # every listed package is in the wheel, under the gpslab namespace only
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    for pkg in setup["packages"]:
        assert f"{pkg.replace('.', '/')}/__init__.py" in names, pkg
    assert {n.split("/")[0] for n in names if ".dist-info/" not in n} == {"gpslab"}
