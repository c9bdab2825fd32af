"""Rendering helpers shared by the environments: mp4 export of a rollout."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

__all__ = ["record_video", "write_mp4"]


def write_mp4(frames: Iterable[np.ndarray], path: str | os.PathLike, *, fps: float = 30.0) -> Path:
    """Write RGB frames (H, W, 3) uint8 to an mp4 file (H.264 via imageio-ffmpeg); return the path."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with imageio.get_writer(str(path), fps=fps, codec="libx264", macro_block_size=1) as writer:
        n = 0
        for frame in frames:
            writer.append_data(np.asarray(frame, dtype=np.uint8))
            n += 1
    if n == 0:
        raise ValueError("record_video/write_mp4 got no frames")
    return path


def record_video(env, policy, path: str | os.PathLike, *, steps: int | None = None,
                 seconds: float | None = None, seed: int | None = None,
                 options: dict | None = None, fps: float | None = None,
                 deterministic: bool = True) -> Path:
    """Roll ``policy`` out in ``env`` (made with ``render_mode="rgb_array"``) and write an mp4.

    ``policy`` is anything with SB3's ``predict(obs, state, episode_start, deterministic)``, a
    callable ``obs -> action``, or a sequence of actions (open loop). The rollout starts with
    ``env.reset(seed=seed, options=options)`` and runs until the episode ends, ``steps``
    actions were taken, or ``seconds`` of simulated time passed (``env.unwrapped.dt`` per
    action); one frame per action plus the first. ``fps`` defaults to the env's
    ``metadata["render_fps"]``, else real time. Returns the path written.
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("record_video needs an env made with render_mode='rgb_array', "
                         f"got render_mode={getattr(env, 'render_mode', None)!r}")
    dt = float(getattr(env.unwrapped, "dt", 0.0) or 0.0)
    if seconds is not None:
        if dt <= 0:
            raise ValueError("seconds= needs an env with a positive dt; pass steps= instead")
        steps = max(1, round(seconds / dt))
    actions = None
    if not hasattr(policy, "predict") and not callable(policy):
        actions = np.asarray(policy, dtype=np.float32)
    limit = steps if steps is not None else (len(actions) if actions is not None else 10**9)

    def frames():
        obs, _ = env.reset(seed=seed, options=options)
        yield env.render()
        state, start = None, np.ones((1,), dtype=bool)
        for i in range(limit):
            if actions is not None:
                if i >= len(actions):
                    return
                action = actions[i]
            elif hasattr(policy, "predict"):
                action, state = policy.predict(obs, state=state, episode_start=start,
                                               deterministic=deterministic)
                start = np.zeros((1,), dtype=bool)
            else:
                action = policy(obs)
            obs, _, terminated, truncated, _ = env.step(action)
            yield env.render()
            if terminated or truncated:
                return

    fps = fps or env.metadata.get("render_fps") or (1.0 / dt if dt > 0 else 30.0)
    return write_mp4(frames(), path, fps=fps)
