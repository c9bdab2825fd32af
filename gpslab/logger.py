"""Logger setup shared by every algorithm: stable-baselines3's logger (stdout, CSV, TensorBoard)."""

from __future__ import annotations

import os
from collections.abc import Sequence

__all__ = ["make_logger"]


def make_logger(folder: str | os.PathLike | None = None, *, verbose: int = 1,
                formats: Sequence[str] | None = None):
    """Return a :class:`stable_baselines3.common.logger.Logger`.

    With ``folder`` set, writes ``progress.csv`` and TensorBoard event files there (TensorBoard
    only if it is installed); stdout output when ``verbose >= 1``. ``formats`` overrides the
    choice (any of ``"stdout"``, ``"csv"``, ``"tensorboard"``, ``"log"``, ``"json"``).
    """
    from stable_baselines3.common.logger import configure

    if formats is None:
        formats = ["stdout"] if verbose >= 1 else []
        if folder is not None:
            formats.append("csv")
            try:
                import tensorboard  # noqa: F401

                formats.append("tensorboard")
            except ImportError:
                pass
    return configure(None if folder is None else str(folder), list(formats))
