"""gps-train with algo=ppo: same experiment, same measure, mode=eval for PPO and MDGPS policies
alike, files that would run code refused; the comparison command end to end (tiny settings)."""

import csv
import json
import os
import pickle
import subprocess
import sys
import zipfile

import pytest
from killing import kill, progress_rows, wait_for  # tests/ is on sys.path

PPO_TINY = ["algo=ppo", "algo.total_timesteps=2048", "algo.n_envs=2", "algo.n_steps=512",
            "algo.batch_size=256", "algo.eval_freq=1024", "algo.checkpoint_freq=1024"]


def gps_train(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "gpslab.scripts.train", *args, "verbose=0"],
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("ppo") / "run"
    res = gps_train("experiment=pendulum_mdgps_modelfree", *PPO_TINY, f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    return run, res


def test_ppo_run_writes_policy_curve_and_the_experiments_measure(ppo_run):
    run, res = ppo_run
    s = json.loads((run / "summary.json").read_text())
    assert s["algo"] == "ppo" and s["env_steps"] == 2048
    assert s["held_out_starts"] == 20  # the experiment's held-out starts, as for MDGPS
    assert (run / "policy.zip").is_file() and (run / "checkpoint.zip").is_file()
    with (run / "learning_curve.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    # before training, every eval_freq steps and after the last update
    assert [int(r["transitions"]) for r in rows] == [0, 1024, 2048]
    assert float(rows[-1]["success_rate"]) == s["held_out_success"]
    # the experiment's MDGPS options are left out, and said so
    assert "belong to other algorithms" in res.stderr + res.stdout


def test_mode_eval_scores_a_ppo_zip_as_training_did(ppo_run, tmp_path):
    run, _ = ppo_run
    trained = json.loads((run / "summary.json").read_text())
    res = gps_train("experiment=pendulum_mdgps_modelfree", "algo=ppo", "mode=eval",
                    f"eval.policy={run / 'policy.zip'}", f"hydra.run.dir={tmp_path / 'eval'}")
    assert res.returncode == 0, res.stderr[-3000:]
    ev = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert ev["mode"] == "eval"
    assert ev["held_out_success"] == trained["held_out_success"]
    assert ev["held_out_mean_cost"] == pytest.approx(trained["held_out_mean_cost"], rel=1e-9)


@pytest.mark.slow
def test_mode_eval_scores_an_mdgps_policy_as_training_did(tmp_path):
    run = tmp_path / "mdgps"
    res = gps_train("experiment=pendulum_mdgps_modelfree", "algo.iterations=1",
                    "algo.samples_per_condition=2", "output.plots=false", f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    trained = json.loads((run / "summary.json").read_text())
    res = gps_train("experiment=pendulum_mdgps_modelfree", "mode=eval",
                    f"eval.policy={run / 'policy.safetensors'}",
                    f"hydra.run.dir={tmp_path / 'eval'}")
    assert res.returncode == 0, res.stderr[-3000:]
    ev = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert ev["held_out_success"] == trained["held_out_success"]
    assert ev["held_out_mean_cost"] == pytest.approx(trained["held_out_mean_cost"], rel=1e-9)


class _Payload:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_mode_eval_refuses_files_that_would_run_code(ppo_run, tmp_path):
    run, _ = ppo_run
    marker = tmp_path / "ran"
    blob = pickle.dumps(_Payload(marker))
    evil = tmp_path / "evil.zip"  # the real zip with its policy.pth replaced by the payload
    with zipfile.ZipFile(run / "policy.zip") as src, zipfile.ZipFile(evil, "w") as out:
        for name in src.namelist():
            out.writestr(name, blob if name == "policy.pth" else src.read(name))
    sb3_only = tmp_path / "sb3.zip"  # SB3's own zip: its data member would be unpickled
    with zipfile.ZipFile(run / "policy.zip") as src, zipfile.ZipFile(sb3_only, "w") as out:
        for name in src.namelist():
            if name != "gpslab.json":
                out.writestr(name, src.read(name))
    pkl = tmp_path / "policy.pkl"
    pkl.write_bytes(blob)
    for path, needle in ((evil, "not a plain tensor file"), (sb3_only, "no gpslab.json"),
                         (pkl, "not a zip file")):
        res = gps_train("experiment=pendulum_mdgps_modelfree", "algo=ppo", "mode=eval",
                        f"eval.policy={path}", f"hydra.run.dir={tmp_path / 'e'}")
        assert res.returncode == 2, res.stderr[-2000:]
        assert "config error: eval.policy" in res.stderr and needle in res.stderr
    assert not marker.exists()


def test_a_key_no_algorithm_knows_still_fails(tmp_path):
    res = gps_train("experiment=superball", "algo=ppo", "+algo.n_step=5",
                    f"hydra.run.dir={tmp_path / 'r'}")
    assert res.returncode == 2
    assert "algo.n_step" in res.stderr and "valid keys" in res.stderr


@pytest.mark.slow
def test_comparison_command_writes_tables_and_figures(tmp_path):
    table = tmp_path / "results.md"
    table.write_text("# Results\n\nkept text\n")
    res = subprocess.run([sys.executable, "-m", "gpslab.scripts.compare", "--quick",
                          "--tasks", "pendulum", "pendulum_v1", "--seeds", "0", "1",
                          "--work", str(tmp_path / "work"), "--table", str(table),
                          "--figures", str(tmp_path / "fig")],
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    text = table.read_text()
    assert "kept text" in text  # the rest of the file is kept
    for name in ("pendulum", "pendulum_v1"):
        assert (tmp_path / "fig" / f"{name}.png").stat().st_size > 10_000
        assert f"### {name}:" in text
    # one row per method, two seeds each for MDGPS and PPO
    assert text.count("deterministic, one solve per start") == 2  # iLQR / MPC per condition
    assert text.count("| MDGPS | 2 |") == 2 and text.count("| PPO | 2 |") == 2
    data = json.loads((tmp_path / "work" / "pendulum.json").read_text())
    assert [r["transitions"] for r in data["ppo"]["runs"]] == [4096, 4096]
    assert [r["transitions"] for r in data["sac"]["runs"]] == [300, 300]  # SAC beside PPO
    # rliable's statistics: an IQM row per swept method, the steps to the 90 % threshold,
    # the IQM curves with bands and the performance profiles as figures
    assert text.count("statistics (rliable)") == 2
    assert "| SAC | 2 (2) |" in text and "env steps to 90 % held-out" in text
    assert (tmp_path / "fig" / "pendulum_iqm.png").stat().st_size > 10_000
    # a second run replaces the section instead of appending another
    res = subprocess.run([sys.executable, "-m", "gpslab.scripts.compare", "--quick",
                          "--tasks", "pendulum", "--methods", "ilqr", "--work",
                          str(tmp_path / "work"), "--table", str(table), "--figures",
                          str(tmp_path / "fig")], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert table.read_text().count("<!-- compare:begin -->") == 1


def _progress_steps(run):
    return [int(float(r["time/total_timesteps"])) for r in progress_rows(run)]


@pytest.mark.slow
def test_killed_ppo_run_resumes_without_losing_work(tmp_path):
    from gpslab.algos import PPO

    run = tmp_path / "run"
    args = ["experiment=pendulum_mdgps_modelfree", "algo=ppo", "algo.total_timesteps=8192",
            "algo.n_envs=2", "algo.n_steps=512", "algo.batch_size=256", "algo.eval_freq=2048",
            "algo.checkpoint_freq=2048", "output.plots=false", "verbose=0"]
    ck = run / "checkpoint.zip"
    # killed twice (SIGKILL: no cleanup runs) at different moments, resumed after each
    cmd = [sys.executable, "-m", "gpslab.scripts.train", *args, f"hydra.run.dir={run}"]
    for kill_after_steps in (2048, 6144):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for(lambda n=kill_after_steps: ck.is_file() and _progress_steps(run)[-1:] >= [n]
                 and PPO.load(ck).num_timesteps >= n - 2048, proc, timeout=900)
        kill(proc)
        saved = PPO.load(ck)  # the checkpoint is whole (written atomically)
        assert 0 < saved.num_timesteps < 8192
        cmd = [sys.executable, "-m", "gpslab.scripts.train", f"resume={run}", "verbose=0",
               f"hydra.run.dir={tmp_path / f'resumed{kill_after_steps}'}"]  # Hydra's own files
    res = gps_train(f"resume={run}", f"hydra.run.dir={tmp_path / 'resumed'}")
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((run / "summary.json").read_text())
    assert s["env_steps"] == 8192
    with (run / "learning_curve.csv").open() as fh:
        assert [int(r["transitions"]) for r in csv.DictReader(fh)] == [0, 2048, 4096, 6144, 8192]
    # one progress row per update, none lost or repeated across the two resumes
    assert _progress_steps(run) == list(range(1024, 8193, 1024))
