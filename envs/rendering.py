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
                 seed: int | None = None, options: dict | None = None, fps: float | None = None,
                 deterministic: bool = True) -> Path:
    """Roll ``policy`` out in ``env`` (made with ``render_mode="rgb_array"``) and write an mp4.

    ``policy`` is anything with SB3's ``predict(obs, state, episode_start, deterministic)`` or a
    sequence of actions (open loop). Runs until the episode ends or ``steps`` actions were taken.
    ``fps`` defaults to the env's ``metadata["render_fps"]``.
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("record_video needs an env made with render_mode='rgb_array', "
                         f"got render_mode={getattr(env, 'render_mode', None)!r}")
    obs, _ = env.reset(seed=seed, options=options)
    frames = [env.render()]
    state, start = None, np.ones((1,), dtype=bool)
    actions = None if hasattr(policy, "predict") else np.asarray(policy, dtype=np.float32)
    limit = steps if steps is not None else (len(actions) if actions is not None else 10**9)
    for i in range(limit):
        if actions is not None:
            if i >= len(actions):
                break
            action = actions[i]
        else:
            action, state = policy.predict(obs, state=state, episode_start=start,
                                           deterministic=deterministic)
            start = np.zeros((1,), dtype=bool)
        obs, _, terminated, truncated, _ = env.step(action)
        frames.append(env.render())
        if terminated or truncated:
            break
    fps = fps or env.metadata.get("render_fps", 30)
    return write_mp4(frames, path, fps=fps)
