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


def test_a_run_still_training_is_collected_from_its_checkpoint(tmp_path):
    """``--collect`` on a sweep whose run has only a checkpoint: its learning curve counts
    towards the thresholds and the IQM curve; it has no final score, and says so."""
    import gymnasium
    import torch

    from gpslab.algos import SAC
    from gpslab.reports import stats
    from gpslab.scripts.compare import unfinished

    torch.set_num_threads(1)
    run = tmp_path / "sac" / "0"
    model = SAC(gymnasium.make("Pendulum-v1"), seed=4, net_arch=(8, 8), batch_size=16,
                learning_starts=20, checkpoint=run / "checkpoint.zip", eval_freq=0,
                checkpoint_freq=0).learn(30)
    model.results["learning_curve"] = [{"transitions": 10, "wall_s": 1.0, "return_mean": -900.0},
                                       {"transitions": 30, "wall_s": 2.0, "return_mean": -140.0}]
    model.save_checkpoint()
    going = unfinished(tmp_path / "sac")
    assert going == [{"seed": 4, "transitions": 30, "curve": model.results["learning_curve"]}]
    task = Task("pendulum_v1", "return_mean", "held_out_return_mean", "mean return", None,
                {"sac": []}, thresholds=((-150.0, "-150"),))
    text = stats.markdown("t", task, {"sac": {"runs": [], "command": "c", "unfinished": going}},
                          tmp_path / "fig", tmp_path)
    row = next(line for line in text.splitlines() if line.startswith("| SAC"))
    assert "in progress: seed 0" not in row and "in progress: seed 4 at 30" in row
    assert "| - | - |" in row and row.rstrip(" |").endswith("30, 1 of 1")
    assert (tmp_path / "fig" / "t_iqm.png").is_file() and "](fig/t_iqm.png)" in text
    (run / "summary.json").write_text("{}")  # finished: collected as a run, not from here
    assert unfinished(tmp_path / "sac") == []
