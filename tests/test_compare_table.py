"""The comparison table's transition column: rollouts and planning apart for runs that count
them apart (MPC-guided MDGPS), the rollout-only count otherwise."""

from __future__ import annotations

import json

from gpslab.scripts.compare import Task, collect, markdown

TASK = Task("pendulum_v1", "held_out_return_mean", "held_out_return_mean", "mean return", None,
            {"mdgps": []})


def _sweep(tmp_path, name, summaries):
    for i, s in enumerate(summaries):
        d = tmp_path / name / str(i)
        d.mkdir(parents=True)
        (d / "summary.json").write_text(json.dumps(s))
    return collect(TASK, tmp_path / name)


def _row(runs):
    table = markdown("t", TASK, {"mdgps": {"runs": runs, "command": "c"}}, None)
    return table.splitlines()[-1]


def test_planning_and_rollouts_are_shown_apart(tmp_path):
    runs = _sweep(tmp_path, "guided", [
        {"seed": s, "held_out_return_mean": -160.0 - s, "transitions": 1000 + p,
         "sampled_transitions": 300, "rollout_transitions": 400, "planning_transitions": p}
        for s, p in ((0, 600), (1, 700))])
    row = _row(runs)
    assert "rollouts 400, planning 650 (600 - 700)" in row
    assert "rollouts only" not in row


def test_runs_without_planning_keep_the_rollout_only_count(tmp_path):
    runs = _sweep(tmp_path, "plain", [
        {"seed": 0, "held_out_return_mean": -1200.0, "transitions": 90600,
         "sampled_transitions": 90000, "rollout_transitions": 90600, "planning_transitions": 0}])
    row = _row(runs)
    assert "90,600; rollouts only 90,000" in row and "planning" not in row
