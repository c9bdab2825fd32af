"""Callbacks of the iterating algorithms: SB3's conversion (``None`` / list / callable /
``BaseCallback``), a progress bar over iterations, and a no-op stand-in that imports nothing
(stable-baselines3 imports torch)."""

from __future__ import annotations

import warnings
from typing import Any

__all__ = ["IterationProgressBar", "NoCallback", "init_callback"]


class IterationProgressBar:
    """Factory of the progress-bar callback (tqdm's rich bar) over optimiser iterations.

    Built lazily so that importing :mod:`gpslab.algos` never imports rich or tqdm.
    """

    def __new__(cls, total: int):
        from stable_baselines3.common.callbacks import BaseCallback

        class _Bar(BaseCallback):
            def __init__(self, total: int):
                super().__init__()
                self.total = total
                self.pbar = None

            def _on_training_start(self) -> None:
                try:
                    from tqdm.rich import tqdm
                except ImportError:  # rich missing: plain tqdm
                    from tqdm import tqdm
                with warnings.catch_warnings():  # tqdm.rich warns that it is experimental
                    warnings.simplefilter("ignore")
                    self.pbar = tqdm(total=self.total, desc="iterations")

            def _on_step(self) -> bool:
                if self.pbar is not None:
                    self.pbar.update(1)
                return True

            def _on_training_end(self) -> None:
                if self.pbar is not None:
                    self.pbar.refresh()
                    self.pbar.close()

        return _Bar(total)


class NoCallback:
    """What ``ConvertCallback(None)`` does (nothing), without importing stable-baselines3."""

    def init_callback(self, model) -> None:
        pass

    def on_training_start(self, locals_, globals_) -> None:
        pass

    def update_locals(self, locals_) -> None:
        pass

    def on_step(self) -> bool:
        return True

    def on_training_end(self) -> None:
        pass


def init_callback(model: Any, callback: Any, progress_bar: bool = False, total: int = 0):
    """Convert ``callback`` as SB3 does and call its ``init_callback(model)``.

    ``None`` and callables ``f(locals, globals) -> bool`` become ``ConvertCallback``, lists
    ``CallbackList``; ``progress_bar`` appends a bar over ``total`` iterations.
    """
    if callback is None and not progress_bar:
        return NoCallback()  # no stable-baselines3 (and torch) import when not needed
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback

    if isinstance(callback, list):
        callback = CallbackList(callback)
    if not isinstance(callback, BaseCallback):
        if callback is not None and not callable(callback):
            raise TypeError(f"callback must be a BaseCallback, a list of them, a callable or "
                            f"None, got {type(callback).__name__}")
        callback = ConvertCallback(callback)
    if progress_bar:
        callback = CallbackList([callback, IterationProgressBar(total)])
    callback.init_callback(model)
    return callback
