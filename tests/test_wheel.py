"""The built wheel: every Hydra config file and every shipped policy inside it, a build without
setuptools warnings about the config folders (they are package data, not packages), and, in a
fresh virtual env holding only the wheel (no clone), the shipped policy loaded by name and
rolling the robot."""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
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


@pytest.mark.slow
def test_wheel_holds_the_shipped_policies(built):
    wheel, _ = built
    shipped = sorted(p.name for p in (ROOT / "gpslab" / "policies").glob("*.safetensors"))
    assert "superball_mdgps.safetensors" in shipped
    with zipfile.ZipFile(wheel) as zf:
        for name in [*shipped, "README.md"]:
            member = f"gpslab/policies/{name}"
            assert member in zf.namelist(), f"{member} missing from the wheel"
            assert zf.read(member) == (ROOT / "gpslab" / "policies" / name).read_bytes(), member


# In the fresh env: gpslab from the wheel only, the shipped policy by name, rolled 10 s from
# belt face 0 by the network alone (about 4 m along +x; 2 m is the bar), and gps-train's eval.
FRESH_CHECK = """
import json, sys
from pathlib import Path

import gymnasium
import numpy as np

import gpslab, gpslab.policies
from gpslab.algos import MDGPS, load_policy

site = Path(sys.argv[1]).resolve()
assert site in Path(gpslab.__file__).resolve().parents, gpslab.__file__
assert site in gpslab.policies.path("superball_mdgps").resolve().parents
# the checkout's editable install (a .pth of the dependencies' site-packages) is not active
assert not any("editable" in m for m in sys.modules), [m for m in sys.modules if "editable" in m]
assert "superball_mdgps" in gpslab.policies.names()
models = [load_policy("superball_mdgps"), MDGPS.load(gpslab.policies.path("superball_mdgps"))]
moved = []
for model in models:
    assert type(model) is MDGPS
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=100)
    obs, info = env.reset(options={"face": 0})
    x0 = np.array(info["centroid"], dtype=float)
    for _ in range(100):  # 10 s at 10 Hz
        a, _ = model.predict(obs)
        obs, reward, terminated, truncated, info = env.step(a)
    moved.append(float(info["centroid"][0] - x0[0]))
# the robot policy: from its own sensors, steered along +x by Waypoints (its position fix)
from gpslab.algos import Distill
from gpslab.envs.superball import Waypoints

robot = load_policy("superball_robot")
assert type(robot) is Distill and robot.env.unwrapped.obs_mode == "robot"
env = Waypoints(gymnasium.make("gpslab/SUPERball-MJCF-v0", obs="robot", horizon=100),
                [(100.0, 0.0)], terminate=False)
obs, info = env.reset(seed=5, options={"face": 1})
x0 = np.array(info["centroid"], dtype=float)
for _ in range(100):
    a, _ = robot.predict(obs)
    obs, reward, terminated, truncated, info = env.step(a)
moved.append(float(info["centroid"][0] - x0[0]))
print(json.dumps({"file": gpslab.__file__, "moved": moved}))
"""


def _purelib(python) -> Path:
    out = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                         capture_output=True, text=True, timeout=60, check=True)
    return Path(out.stdout.strip())


@pytest.fixture(scope="module")
def fresh(built, tmp_path_factory):
    """A fresh virtual env holding the built wheel and nothing of the checkout: its
    site-packages gets the wheel (pip --target, no index, no dependencies) and one .pth line,
    the running env's site-packages, so that the dependencies (torch, mujoco, gymnasium) come
    from there without a download. Python adds that folder to sys.path but reads no .pth file
    inside it, so the checkout's editable install (a .pth and its finder there) stays off:
    ``import gpslab`` fails before the wheel is installed. Returns (python, site-packages, env)."""
    wheel, _ = built
    tmp = tmp_path_factory.mktemp("fresh")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    site = _purelib(python)
    deps = Path(sysconfig.get_paths()["purelib"])
    assert site != deps and site.is_dir()
    (site / "_gpslab_test_deps.pth").write_text(f"{deps}\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env["MUJOCO_GL"] = os.environ.get("MUJOCO_GL", "egl")
    cwd = tmp / "cwd"
    cwd.mkdir()
    probe = subprocess.run([str(python), "-c", "import gymnasium, torch, mujoco; import gpslab"],
                           cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert probe.returncode != 0 and "No module named 'gpslab'" in probe.stderr, (
        "the fresh env sees a gpslab before the wheel is installed (the checkout's editable "
        "install leaks in?), or misses a dependency:\n" + probe.stderr[-2000:])
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index",
                          "--no-compile", "--target", str(site), str(wheel)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    return python, site, env, cwd


@pytest.mark.slow
def test_fresh_env_with_only_the_wheel_loads_the_shipped_policy_by_name_and_rolls(fresh):
    python, site, env, cwd = fresh
    (cwd / "check.py").write_text(FRESH_CHECK)
    res = subprocess.run([str(python), "check.py", str(site)], cwd=cwd, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert Path(got["file"]).resolve().is_relative_to(site.resolve()), got
    assert all(m >= 2.0 for m in got["moved"]), got


@pytest.mark.slow
def test_fresh_env_evaluates_the_shipped_policy_by_name_with_gps_train(fresh):
    python, site, env, cwd = fresh
    run = cwd.parent / "run"
    res = subprocess.run([str(python), "-m", "gpslab.scripts.train", "experiment=superball",
                          "mode=eval", "eval.policy=superball_mdgps", "rolling.seconds=5",
                          "rolling.noisy_resets=0", "rolling.baseline=false",
                          "rolling.video_seconds=0", "progress_bar=false", f"hydra.run.dir={run}"],
                         cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["mode"] == "eval" and summary["policy"] == "superball_mdgps"
    assert summary["algo"] == "mdgps" and summary["belt_speed_min"] > 0.1, summary
