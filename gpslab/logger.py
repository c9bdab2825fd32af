"""Logger setup shared by every algorithm: stable-baselines3's logger (stdout, CSV, TensorBoard)."""

from __future__ import annotations

import csv
import os
import sys
from collections.abc import Sequence

from stable_baselines3.common.logger import KVWriter

__all__ = ["AtomicCSVOutputFormat", "make_logger"]


def make_logger(folder: str | os.PathLike | None = None, *, verbose: int = 1,
                formats: Sequence[str] | None = None, keep_rows: int | None = None):
    """Return a :class:`stable_baselines3.common.logger.Logger`.

    With ``folder`` set, writes ``progress.csv`` and TensorBoard event files there (TensorBoard
    only if it is installed); stdout output when ``verbose >= 1``. ``formats`` overrides the
    choice (any of ``"stdout"``, ``"csv"``, ``"tensorboard"``, ``"log"``, ``"json"``).
    ``progress.csv`` is rewritten atomically at every dump (:class:`AtomicCSVOutputFormat`):
    a run killed at any moment leaves the file as it was after a whole dump.
    ``keep_rows`` (a resumed run): keep the first ``keep_rows`` rows of an existing
    ``progress.csv`` and append to them (rows logged after the checkpoint are dropped);
    None starts the file afresh, as SB3 does.
    """
    from stable_baselines3.common.logger import HumanOutputFormat, Logger, make_output_format

    if folder is None:
        # SB3's configure() would create a temporary log folder for every call; without a
        # folder only stdout output makes sense
        if formats is not None and set(formats) - {"stdout"}:
            raise ValueError(f"formats {sorted(set(formats) - {'stdout'})} need a log folder")
        want_stdout = verbose >= 1 if formats is None else "stdout" in formats
        return Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if want_stdout else [])
    if formats is None:
        formats = ["stdout"] if verbose >= 1 else []
        formats.append("csv")
        try:
            import tensorboard  # noqa: F401

            formats.append("tensorboard")
        except ImportError:
            pass
    folder = str(folder)
    os.makedirs(folder, exist_ok=True)
    outputs = [AtomicCSVOutputFormat(os.path.join(folder, "progress.csv"), keep_rows=keep_rows)
               if f == "csv" else make_output_format(f, folder) for f in formats]
    return Logger(folder=folder, output_formats=outputs)


class AtomicCSVOutputFormat(KVWriter):
    """SB3's CSV output (the same columns, quoting and growing header), written whole and
    atomically at each dump (:func:`gpslab.serialization.atomic_write`): SB3's own writer
    rewrites the file in place when a new key appears, and truncates it when it opens, so a
    kill at the wrong moment loses rows. ``keep_rows``: start from the first rows of an
    existing file (a resumed run); None: start empty (a temporary file a killed write left
    beside the file is removed at the first write)."""

    separator, quotechar = ",", '"'

    def __init__(self, filename: str, keep_rows: int | None = None):
        self.filename = filename
        self.keys: list[str] = []
        self.rows: list[dict[str, str]] = []
        if keep_rows is not None and os.path.exists(filename):
            with open(filename, newline="") as fh:
                reader = csv.DictReader(fh)
                self.keys = list(reader.fieldnames or [])
                for row, _ in zip(reader, range(int(keep_rows))):
                    self.rows.append({k: v for k, v in row.items() if k is not None})
        self._flush()

    def write(self, key_values: dict, key_excluded: dict, step: int = 0) -> None:
        from stable_baselines3.common.logger import (
            Figure,
            FormatUnsupportedError,
            HParam,
            Image,
            Video,
            filter_excluded_keys,
        )

        key_values = filter_excluded_keys(key_values, key_excluded, "csv")
        row = {}
        for key, value in key_values.items():
            for kind, name in ((Video, "video"), (Figure, "figure"), (Image, "image"),
                               (HParam, "hparam")):
                if isinstance(value, kind):
                    raise FormatUnsupportedError(["csv"], name)
            if key not in self.keys:
                self.keys.append(key)
            row[key] = "" if value is None else str(value)
        self.rows.append(row)
        self._flush()

    def _flush(self) -> None:
        from gpslab.serialization import atomic_write

        with atomic_write(self.filename) as tmp, open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=self.keys, quotechar=self.quotechar,
                               lineterminator="\n")
            if self.keys:
                w.writeheader()
            w.writerows(self.rows)

    def close(self) -> None:
        """Nothing is held open."""
