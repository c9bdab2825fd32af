"""How well the robot observation knows the rods' attitude: the angle between each rod axis the
``obs="robot"`` observation gives and the true one, over the scripted gait's rolling, for the
attitude filter and for a single accelerometer + magnetometer reading (TRIAD), with and without
the sensor noise.

Run ``python -m gpslab.scripts.robot_sensors --seconds 30 --seed 0``; prints one line per case
(median and worst error over the rods and steps, deg) and, with ``--json``, the same as JSON.
docs/superball_robot.md quotes it.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

__all__ = ["attitude_errors", "main"]


def attitude_errors(*, seconds: float = 30.0, seed: int = 0, face: int = 0, noise: float = 1.0,
                    estimator: str = "filter") -> np.ndarray:
    """Rod-axis errors (steps, 6) in degrees over ``seconds`` of the scripted gait from
    ``face``; ``estimator`` "filter" (the observation's) or "triad" (the latest reading alone)."""
    import gymnasium as gym

    import gpslab.envs  # noqa: F401
    from gpslab.envs.superball import ScriptedGait
    from gpslab.envs.superball.sensors import triad_attitude

    env = gym.make("gpslab/SUPERball-MJCF-v0", obs="robot", sensor_noise={"scale": noise},
                   horizon=10**6).unwrapped
    obs, _ = env.reset(seed=seed, options={"face": face})
    gait, out = ScriptedGait(env), []
    for _ in range(int(round(seconds / env.dt))):
        obs, *_ = env.step(gait.predict(obs)[0])
        r = env._readings
        est = (obs[:18].reshape(6, 3) @ env._heading_frame if estimator == "filter"
               else triad_attitude(r.accel, r.mag)[:, :, 2])
        cos = np.clip(np.sum(est * env._zax, axis=1), -1.0, 1.0)
        out.append(np.degrees(np.arccos(cos)))
    return np.asarray(out)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--face", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    res = {}
    for est in ("filter", "triad"):
        for noise in (0.0, 1.0):
            e = attitude_errors(seconds=a.seconds, seed=a.seed, face=a.face, noise=noise,
                                estimator=est)
            res[f"{est}, noise x{noise:g}"] = {"median_deg": float(np.median(e)),
                                              "p95_deg": float(np.percentile(e, 95)),
                                              "max_deg": float(e.max())}
    for k, v in res.items():
        print(f"{k:18s} median {v['median_deg']:5.1f}  95% {v['p95_deg']:5.1f}  "
              f"max {v['max_deg']:5.1f} deg")
    if a.json:
        print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
