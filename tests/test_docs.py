"""Examples in docstrings and the demo scripts run and say what they claim."""

import doctest
import re

import pytest


@pytest.mark.parametrize("module", ["gpslab.algos.lqr"])
def test_module_doctests(module):
    import importlib

    mod = importlib.import_module(module)
    result = doctest.testmod(mod, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_lqr_demo_reproduces_reference_gains(tmp_path, capsys):
    from gpslab.scripts.lqr_demo import main

    assert main(["--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    disc, cont = (re.findall(r"\[([^\]]+)\]", line)[0].split()
                  for line in out.splitlines()[:2])
    # FACTS: semi-implicit Euler DARE gain [19.363, 6.154]; CARE gain [19.671, 6.352]
    assert [round(abs(float(v)), 3) for v in disc] == [19.363, 6.154]
    assert [round(abs(float(v)), 3) for v in cont] == [19.671, 6.352]
    assert (tmp_path / "lqr_upright.png").stat().st_size > 5000
    err = float(re.search(r"\|e_theta\| = ([0-9.e+-]+)", out).group(1))
    assert err < 1e-3


def _python_blocks(doc):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / doc).read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    # API signature listings are not runnable examples
    return [b for b in blocks if not re.match(r"\s*\w+\(env, planner=", b)]


@pytest.mark.slow
@pytest.mark.parametrize("doc", ["README.md", "docs/ilqr.md", "docs/planners.md", "docs/mdgps.md",
                                 "docs/superball.md", "docs/ppo.md",
                                 "docs/superball_robot.md"])
def test_documented_examples_run(doc, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # examples write their files (policies, videos) here; they
    # read the shipped policies by name (gpslab.policies), from any folder
    blocks = _python_blocks(doc)
    assert blocks
    for code in blocks:
        exec(compile(code, doc, "exec"), {"__name__": "__doc_example__"})
