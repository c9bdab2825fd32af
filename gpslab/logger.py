"""Logger setup shared by every algorithm: stable-baselines3's logger (stdout, CSV, TensorBoard)."""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

__all__ = ["make_logger"]


def make_logger(folder: str | os.PathLike | None = None, *, verbose: int = 1,
                formats: Sequence[str] | None = None, keep_rows: int | None = None):
    """Return a :class:`stable_baselines3.common.logger.Logger`.

    With ``folder`` set, writes ``progress.csv`` and TensorBoard event files there (TensorBoard
    only if it is installed); stdout output when ``verbose >= 1``. ``formats`` overrides the
    choice (any of ``"stdout"``, ``"csv"``, ``"tensorboard"``, ``"log"``, ``"json"``).
    ``keep_rows`` (a resumed run): keep the first ``keep_rows`` rows of an existing
    ``progress.csv`` and append to them (rows logged after the checkpoint are dropped);
    None starts the file afresh, as SB3 does.
    """
    old = None
    if keep_rows is not None and folder is not None:
        path = os.path.join(str(folder), "progress.csv")
        if os.path.exists(path):
            with open(path) as fh:
                old = fh.read().splitlines()[: 1 + int(keep_rows)]
    logger = _make_logger(folder, verbose=verbose, formats=formats)
    if old:
        from stable_baselines3.common.logger import CSVOutputFormat

        for fmt in logger.output_formats:
            if isinstance(fmt, CSVOutputFormat):
                fmt.file.write("\n".join(old) + "\n")
                fmt.file.flush()
                fmt.keys = old[0].split(fmt.separator)
    return logger


def _make_logger(folder, *, verbose: int, formats):
    from stable_baselines3.common.logger import HumanOutputFormat, Logger, configure

    if folder is None:
        # SB3's configure() would create a temporary log folder for every call; without a
        # folder only stdout output makes sense
        if formats is not None and set(formats) - {"stdout"}:
            raise ValueError(f"formats {sorted(set(formats) - {'stdout'})} need a log folder")
        want_stdout = verbose >= 1 if formats is None else "stdout" in formats
        return Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if want_stdout else [])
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
