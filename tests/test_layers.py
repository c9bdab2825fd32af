"""The layers of the design: the core (every module under the repository's gpslab/ folder:
simulator protocol, adapters, LQ records, backward pass, sampler, costs, serialization,
state-feedback policies) imports neither the algorithms, the environments, the reports nor the
scripts; an algorithm imports no other algorithm's private names; ``import gpslab.algos`` stays
cheap; ``import gpslab`` registers the env ids without importing an env module.

The static checks read the source with :mod:`ast` (imports inside functions and
``TYPE_CHECKING`` blocks count, and so do ``importlib.import_module("...")`` calls with a literal
name); the runtime checks import in a fresh interpreter and look at ``sys.modules``.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import gpslab

ROOT = Path(__file__).resolve().parents[1]
CORE = (ROOT / "gpslab").resolve()
ALGOS = (ROOT / "algos").resolve()
FORBIDDEN_IN_CORE = ("gpslab.algos", "gpslab.envs", "gpslab.reports", "gpslab.scripts")
#: modules of gpslab.algos that belong to no algorithm (the shared contract)
SHARED_ALGOS = {"__init__", "base", "config"}


def _modules(folder: Path, package: str) -> list[tuple[str, Path]]:
    """(dotted module name, file) of every .py file under ``folder`` (package ``package``)."""
    out = []
    for path in sorted(folder.rglob("*.py")):
        parts = list(path.relative_to(folder).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append((".".join([package, *parts]), path))
    return out


def _is_module(folder: Path, name: str) -> bool:
    """Whether ``gpslab.algos``-relative dotted ``name`` is a module file under ``folder``."""
    rel = Path(*name.split(".")[2:]) if name.count(".") >= 2 else None
    return rel is not None and ((folder / rel).with_suffix(".py").exists()
                                or (folder / rel / "__init__.py").exists())


def _imports(module: str, path: Path) -> list[tuple[int, str, list[str]]]:
    """(line, imported module, names taken from it) of every import in the file: ``import a.b``
    gives ("a.b", []), ``from a import b, _c`` gives ("a", ["b", "_c"]), relative imports are
    resolved against ``module``, and ``importlib.import_module("a.b")`` / ``__import__`` with
    a literal name give ("a.b", [])."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            found.append((node.lineno, target, [a.name for a in node.names]))
        elif isinstance(node, ast.Call) and node.args:
            fn = node.func
            fname = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", None)
            arg = node.args[0]
            if fname in ("import_module", "__import__") and isinstance(arg, ast.Constant) \
                    and isinstance(arg.value, str):
                found.append((node.lineno, arg.value, []))
    return found


def _in_package(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def core_violations(core: Path = CORE) -> list[str]:
    """Every import of an upper layer by a module under ``core`` (file:line: what)."""
    bad = []
    for module, path in _modules(core, "gpslab"):
        for line, target, names in _imports(module, path):
            # ``from gpslab import envs`` imports gpslab.envs as well
            targets = [target] + ([f"{target}.{n}" for n in names] if target == "gpslab" else [])
            for t in targets:
                if any(_in_package(t, f) for f in FORBIDDEN_IN_CORE):
                    bad.append((path, line, f"imports {t}"))
    return [f"{p.relative_to(core.parent)}:{n}: {what}" for p, n, what in sorted(bad)]


def _family(module: str) -> str | None:
    """The algorithm a ``gpslab.algos`` module belongs to (its first component under algos/,
    suffixes such as ``_settings``, ``_policy``, ``_checkpoint`` dropped); None for the
    shared contract (``base``, ``config``, the package itself) and for modules outside."""
    if not _in_package(module, "gpslab.algos") or module == "gpslab.algos":
        return None
    first = module.split(".")[2]
    return None if first in SHARED_ALGOS else first.split("_")[0]


def private_name_violations(algos: Path = ALGOS) -> list[str]:
    """Every private name (leading underscore) a module under ``algos`` takes from another
    algorithm's module: ``from <other> import _x``, or ``alias._x`` where ``alias`` is another
    algorithm's module imported by ``import ... as`` / ``from <pkg> import <module>``."""
    bad = []
    for module, path in _modules(algos, "gpslab.algos"):
        mine = _family(module)
        aliases: dict[str, str] = {}  # local name -> another algorithm's module
        for line, target, names in _imports(module, path):
            other = _family(target)
            for n in names:
                sub = f"{target}.{n}"
                if _in_package(target, "gpslab.algos") and _is_module(algos, sub):
                    if _family(sub) not in (None, mine):
                        aliases[n] = sub  # a module: its attributes are checked below
                elif n.startswith("_") and other not in (None, mine):
                    bad.append((path, line, f"imports {n} from {target}"))
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.asname and _family(a.name) not in (None, mine):
                        aliases[a.asname] = a.name
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr.startswith("_") \
                    and not node.attr.startswith("__") and isinstance(node.value, ast.Name) \
                    and node.value.id in aliases:
                bad.append((path, node.lineno, f"uses {aliases[node.value.id]}.{node.attr}"))
    return [f"{p.relative_to(algos.parent)}:{n}: {what}" for p, n, what in sorted(bad)]


def _fresh(code: str) -> dict:
    """The JSON the code prints last, run in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


# -- the checks themselves ---------------------------------------------------------------------------
def test_the_checks_read_the_whole_core_and_every_algorithm():
    core = {m for m, _ in _modules(CORE, "gpslab")}
    # the modules the design card names as the core, and the adapters package
    assert {"gpslab.simulator", "gpslab.lq", "gpslab.backward", "gpslab.sampling",
            "gpslab.costs", "gpslab.serialization", "gpslab.state_feedback", "gpslab.adapters",
            "gpslab.adapters.recipes", "gpslab.policies"} <= core
    assert not any(_in_package(m, "gpslab.algos") or _in_package(m, "gpslab.envs") for m in core)
    families = {_family(m) for m, _ in _modules(ALGOS, "gpslab.algos")} - {None}
    assert {"ilqr", "mpc", "mdgps", "lqr", "planners", "ppo"} <= families


def test_the_checks_catch_what_they_look_for(tmp_path):
    core = tmp_path / "gpslab"
    (core / "sub").mkdir(parents=True)
    (core / "__init__.py").write_text("from gpslab import envs\n")
    (core / "sub" / "__init__.py").write_text("")
    (core / "sub" / "a.py").write_text(
        "def f():\n    from ..algos import ilqr\n    import importlib\n"
        "    importlib.import_module('gpslab.scripts.train')\n")
    (core / "ok.py").write_text("import gpslab.lq\nENTRY = 'gpslab.envs.pendulum:Env'\n")
    found = core_violations(core)
    assert len(found) == 3, found
    assert any("gpslab/__init__.py:1: imports gpslab.envs" in f for f in found)
    assert any("a.py:2: imports gpslab.algos" in f for f in found)
    assert any("a.py:4: imports gpslab.scripts.train" in f for f in found)

    algos = tmp_path / "algos"
    for sub in ("ilqr.py", "mpc.py", "base.py", "mdgps/__init__.py", "mdgps/algorithm.py",
                "mdgps/prior.py"):
        (algos / sub).parent.mkdir(parents=True, exist_ok=True)
        (algos / sub).write_text("")
    (algos / "mpc.py").write_text(
        "from gpslab.algos.ilqr import ILQR, _secret\nfrom gpslab.algos.base import _plain\n"
        "from gpslab.algos import ilqr\nx = ilqr._hidden\n")
    (algos / "mdgps" / "algorithm.py").write_text(
        "from gpslab.algos.mdgps.prior import _limit\nimport gpslab.algos.ilqr as il\n"
        "y = il._other + il.public\n")
    found = private_name_violations(algos)
    assert sorted(f.split(": ", 1)[1] for f in found) == [
        "imports _secret from gpslab.algos.ilqr", "uses gpslab.algos.ilqr._hidden",
        "uses gpslab.algos.ilqr._other"], found


# -- the tree ---------------------------------------------------------------------------------------
def test_the_core_imports_no_upper_layer():
    assert core_violations() == []


def test_no_algorithm_imports_another_ones_private_names():
    assert private_name_violations() == []


def test_importing_the_algorithms_is_cheap():
    loaded = _fresh("import json, sys, gpslab.algos\n"
                    "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
                    "('torch', 'numba', 'mujoco') or m.startswith('gpslab.'))))")
    assert not [m for m in loaded if m.split(".")[0] in ("torch", "numba", "mujoco")], loaded
    assert "gpslab.algos.ilqr" not in loaded and "gpslab.algos.mdgps" not in loaded


def test_importing_the_core_loads_no_upper_layer():
    names = sorted(m for m, _ in _modules(CORE, "gpslab"))
    loaded = _fresh("import importlib, json, sys\n"
                    f"for m in {names!r}:\n    importlib.import_module(m)\n"
                    "print(json.dumps(sorted(sys.modules)))")
    assert [m for m in loaded if any(_in_package(m, f) for f in FORBIDDEN_IN_CORE)] == []


def test_import_gpslab_registers_the_env_ids_without_importing_them():
    got = _fresh("import json, sys, gymnasium, gpslab\n"
                 "before = sorted(m for m in sys.modules if m.startswith('gpslab.'))\n"
                 "ids = sorted(i for i in gymnasium.registry if i.startswith('gpslab/'))\n"
                 "env = gymnasium.make('gpslab/Pendulum-track-state-v0', horizon=7)\n"
                 "print(json.dumps(dict(before=before, ids=ids, horizon=env.unwrapped.horizon,"
                 " cls=type(env.unwrapped).__module__)))")
    # no env module (nor an algorithm) until an env is made
    assert [m for m in got["before"] if any(_in_package(m, f) for f in FORBIDDEN_IN_CORE)] == []
    assert got["ids"] == sorted(gpslab.ENV_IDS)
    assert got["horizon"] == 7 and got["cls"].startswith("gpslab.envs.pendulum")


def test_every_registered_entry_point_is_an_env_of_gpslab_envs():
    import gymnasium
    from gymnasium.envs.registration import load_env_creator

    import gpslab.envs

    assert gpslab.envs.ENV_IDS is gpslab.ENV_IDS  # one table
    assert len(gpslab.ENV_IDS) >= 4
    for env_id, entry in gpslab.ENV_IDS.items():
        assert gymnasium.spec(env_id).entry_point == entry
        assert entry.startswith("gpslab.envs."), (env_id, entry)
        cls = load_env_creator(entry)
        assert isinstance(cls, type) and issubclass(cls, gymnasium.Env), (env_id, cls)


def test_the_adapters_live_in_the_core_and_the_algorithms_reexport_them():
    import gpslab.adapters as core
    import gpslab.algos as algos

    for name in ("SimulatorAdapter", "MujocoAdapter", "RewardCost"):
        assert getattr(algos, name) is getattr(core, name)
        assert getattr(core, name).__module__.startswith("gpslab.adapters.")
