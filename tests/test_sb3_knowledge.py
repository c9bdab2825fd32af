"""The knowledge MDGPS starts from, given to the SB3 baselines: SUPERball's gait-residual env
(a zero action is the gait), the behaviour-cloning warm start from the gait (its env steps
counted, SAC's replay buffer holding them), the pendulum's time feature."""

import gymnasium
import numpy as np
import pytest
import torch

import gpslab  # noqa: F401
from gpslab.algos import PPO, SAC
from gpslab.envs.superball import ScriptedGait
from gpslab.envs.superball.residual import GaitResidual, without_residual

BELT = [{"face": f} for f in (0, 1, 2, 5, 6, 7)]


def test_a_zero_residual_rolls_exactly_as_the_gait():
    res = gymnasium.make("gpslab/SUPERball-gait-residual-v0", horizon=60)
    plain = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=60)
    o1, _ = res.reset(options={"face": 5})
    o2, _ = plain.reset(options={"face": 5})
    gait = ScriptedGait(plain)
    for _ in range(60):
        o1, r1, *_ = res.step(np.zeros(12))
        o2, r2, *_ = plain.step(gait(o2))
        assert r1 == r2
    np.testing.assert_array_equal(o1, o2)
    assert res.unwrapped.get_state()[0] > plain.unwrapped.get_state()[0] - 1e-12  # same place
    assert isinstance(without_residual(res), gymnasium.Env)
    assert not isinstance(without_residual(res), GaitResidual)
    with pytest.raises(ValueError, match="residual_scale"):
        gymnasium.make("gpslab/SUPERball-gait-residual-v0", residual_scale=0.0)
    with pytest.raises(ValueError, match="shape"):
        res.step(np.zeros(3))


def test_warm_start_clones_the_gait_and_counts_its_steps():
    """PPO warm-started from 6 gait episodes of 40 steps: its mean action matches the gait's
    on states of a noisy reset no episode started from, and the 240 steps are counted."""
    torch.set_num_threads(1)
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=40)
    model = PPO(env, reset_options=BELT, seed=0, horizon=40, n_envs=1, n_steps=64,
                batch_size=64, bc_episodes=6, bc_steps=1500, eval_freq=0, checkpoint_freq=0)
    model._warm_start()
    ws = model.results["warm_start"]
    assert ws["env_steps"] == 240 == model.num_timesteps
    assert ws["loss_after"] < ws["loss_before"] / 50
    held = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=40, reset_noise_scale=0.01)
    obs, _ = held.reset(seed=123, options={"face": 1})
    gait, err = ScriptedGait(held), []
    for _ in range(30):
        a = gait(obs)
        err.append(np.abs(model.predict(obs)[0] - a).mean())
        obs, *_ = held.step(a)
    assert np.mean(err) < 0.15, np.mean(err)  # the gait's actions are 0 or -1 per cable


def test_sac_warm_start_fills_the_replay_buffer_and_skips_random_actions():
    torch.set_num_threads(1)
    env = gymnasium.make("gpslab/SUPERball-MJCF-v0", horizon=20)
    model = SAC(env, reset_options=BELT, seed=1, horizon=20, bc_episodes=3, bc_steps=50,
                learning_starts=50,  # the 60 teacher steps count: no random actions after
                net_arch=(32, 32), batch_size=32, eval_freq=0, checkpoint_freq=0)
    model.learn(70)
    assert model.results["warm_start"]["env_steps"] == 60
    assert model.num_timesteps == 70 and model.model.replay_buffer.pos == 70
    rb = model.model.replay_buffer
    assert rb.actions[:60].min() >= -1.0 and rb.dones[:60].sum() == 3  # 3 episode ends
    assert model.model._n_updates == 10  # past learning_starts: trained from the first step


def test_warm_start_needs_a_teacher_that_fits_the_env():
    with pytest.raises(ValueError, match="bc_teacher"):
        PPO(gymnasium.make("gpslab/SUPERball-MJCF-v0"), bc_teacher="mpc")
    pend = gymnasium.make("gpslab/Pendulum-track-state-v0", horizon=20)
    with pytest.raises(ValueError, match="needs the SUPERball env"):  # at construction
        PPO(pend, n_envs=1, n_steps=64, batch_size=64, bc_episodes=1)
    res = gymnasium.make("gpslab/SUPERball-gait-residual-v0", horizon=20)
    with pytest.raises(ValueError, match="already the gait"):
        SAC(res, bc_episodes=1)


def test_planners_refuse_the_gait_residual_env():
    """iLQR and MDGPS plan on the simulator inside, which has no gait: refused, naming why."""
    from gpslab.algos import ILQR, MDGPS

    res = gymnasium.make("gpslab/SUPERball-gait-residual-v0", horizon=10)
    for cls in (ILQR, MDGPS):
        with pytest.raises(ValueError, match="step\\(\\) acts differently"):
            cls(res)


def test_pendulum_time_feature_is_the_fraction_of_the_episode():
    env = gymnasium.make("gpslab/Pendulum-track-state-v0", horizon=8, time_feature=True)
    obs, _ = env.reset()
    assert obs.shape == (4,) and obs[3] == 0.0
    for t in range(1, 9):
        obs, *_ = env.step([0.0])
        assert obs[3] == pytest.approx(t / 8)
    u = env.unwrapped
    np.testing.assert_allclose(u.observation(np.zeros((3, 2)), t=4)[:, 3], 0.5)
    with pytest.raises(ValueError, match="time index"):
        u.observation(np.zeros(2))
    np.testing.assert_allclose(u.state_from_observation(obs), u.get_state(), atol=1e-6)
    with pytest.raises(ValueError, match="time_feature"):
        gymnasium.make("gpslab/Pendulum-track-state-v0", time_feature="yes")


def test_gps_train_scores_a_residual_policy_through_the_gait(tmp_path):
    """The learning curve and the final rolling evaluation of a PPO on the gait-residual env
    step the env (the gait inside): the untrained policy rolls about as the gait does, which
    the report measures on the plain env as its baseline."""
    import csv
    import json
    import subprocess
    import sys

    run = tmp_path / "run"
    res = subprocess.run(
        [sys.executable, "-m", "gpslab.scripts.train", "experiment=superball", "algo=ppo",
         "algo.horizon=20", "algo.n_envs=1", "algo.n_steps=64", "algo.batch_size=64",
         "algo.total_timesteps=64", "algo.eval_freq=64", "rolling.seconds=4",
         "rolling.curve_seconds=4", "rolling.noisy_resets=0", "rolling.video_seconds=0",
         "env.id=gpslab/SUPERball-gait-residual-v0", "verbose=0", f"hydra.run.dir={run}"],
        capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((run / "summary.json").read_text())
    with (run / "learning_curve.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[0]["eval_speed"]) == pytest.approx(s["gait_belt_speed_mean"], abs=0.02)
    assert s["gait_belt_speed_mean"] > 0.2  # the gait rolls: it was not added twice
    assert float(rows[-1]["eval_speed"]) == pytest.approx(s["belt_speed_mean"], abs=1e-9)
