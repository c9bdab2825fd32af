"""algo=distill: DAgger from the shipped state network into a network on the robot's sensors."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import gpslab.envs  # noqa: F401
from gpslab.algos.distill import Distill, DistillSettings
from gpslab.serialization import PolicyFileError

ID = "gpslab/SUPERball-MJCF-v0"


class Steps(gym.Wrapper):
    """An independent count of the env's steps, with the state each step starts from."""

    def __init__(self, env):
        super().__init__(env)
        self.n, self.states = 0, []

    def step(self, action):
        self.n += 1
        self.states.append(self.env.unwrapped.get_state())
        return self.env.step(action)


def small(**kw):
    base = dict(iterations=1, episodes=2, horizon=20, policy_iterations=200, batch_size=64,
                hidden=(32, 32))
    base.update(kw)
    return base


@pytest.mark.parametrize("bad, match", [
    ({"beta_decay": 1.5}, "beta_decay"), ({"faces": ()}, "faces"),
    ({"activation": "gelu"}, "activation"), ({"expert": ""}, "expert"),
    ({"episodes": 0}, "episodes"), ({"learning_rate": 0.0}, "learning_rate")])
def test_bad_settings_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        DistillSettings(**bad)


def test_an_env_without_a_privileged_observation_is_refused():
    with pytest.raises(ValueError, match="privileged_observation"):
        Distill("Pendulum-v1")


def test_a_round_counts_its_steps_and_imitates_the_teacher(tmp_path):
    env = Steps(gym.make(ID, obs="robot", horizon=10_000))
    model = Distill(env, seed=0, **small(beta_decay=1.0, action_noise=0.0, goal_offset=0.0,
                                         goal_relative=False))
    model.learn()
    assert env.n == 40 == model.num_timesteps == model.history[-1]["env_steps"]
    O, A = model._rows_obs[0], model._rows_act[0]
    assert O.shape == (40, 48) and A.shape == (40, 12)
    # the labels are the teacher's actions on the "state" observation of each visited state
    # (goal along +x here), computed afresh in a plain state env
    from gpslab.algos import load_policy

    teacher, plain = load_policy("superball_mdgps"), gym.make(ID).unwrapped
    for x, label in zip(env.states, A):
        plain.set_state(x)
        np.testing.assert_allclose(label, teacher.predict(plain.current_observation())[0],
                                   atol=1e-6)
    # the student fits its labels far better than their spread
    err = np.mean((model.predict(O)[0] - A) ** 2)
    assert err < 0.3 * A.var(axis=0).mean(), (err, A.var(axis=0).mean())
    path = model.save(tmp_path / "student")
    loaded = Distill.load(path)
    np.testing.assert_array_equal(loaded.predict(O)[0], model.predict(O)[0])
    assert loaded.env.unwrapped.obs_mode == "robot"
    with pytest.raises(PolicyFileError):
        from gpslab.algos.mdgps import MDGPS

        MDGPS.load(path)


def test_same_seed_same_run():
    runs = []
    for _ in range(2):
        m = Distill(gym.make(ID, obs="robot", horizon=10_000), seed=3, **small())
        m.learn()
        runs.append((np.concatenate(m._rows_act), m.policy.to_arrays()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    for k in runs[0][1]:
        np.testing.assert_array_equal(runs[0][1][k], runs[1][1][k])


def test_predict_before_learning_and_wrong_shapes_are_refused():
    m = Distill(gym.make(ID, obs="robot"), seed=0)
    with pytest.raises(ValueError, match="no policy"):
        m.predict(np.zeros(48))
    m2 = Distill(gym.make(ID, obs="robot", horizon=10_000), seed=0, **small())
    m2.learn()
    with pytest.raises(ValueError, match="shape"):
        m2.predict(np.zeros(47))


@pytest.mark.slow
def test_gps_train_superball_robot_end_to_end(tmp_path):
    """The experiment through gps-train with tiny settings: trains, saves, evaluates every
    part of the robot report and writes its CSV and course figure; then mode=eval on the
    saved file."""
    run = tmp_path / "run"
    common = ["robot.seconds=2", "robot.course_seconds=2", "robot.models=1",
              "robot.faces=[0]", "robot.grounds=[{bumps: 0.05}]", "progress_bar=false"]
    cmd = [sys.executable, "-m", "gpslab.scripts.train", "experiment=superball_robot",
           "algo.iterations=1", "algo.episodes=1", "algo.horizon=10",
           "algo.policy_iterations=20", f"hydra.run.dir={run}", *common]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    import json

    summary = json.loads((run / "summary.json").read_text())
    assert summary["course_starts"] == 1 and summary["models_n"] == 1
    assert (run / "robot.csv").is_file() and (run / "course.png").stat().st_size > 10_000
    assert "ground_speed_min[bumps 0.05]" in summary
    ev = tmp_path / "eval"
    res = subprocess.run([sys.executable, "-m", "gpslab.scripts.train",
                          "experiment=superball_robot", "mode=eval",
                          f"eval.policy={run / 'policy.safetensors'}", f"hydra.run.dir={ev}",
                          *common], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((ev / "summary.json").read_text())["course_starts"] == 1
