"""Hydra callbacks of gps-train."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

__all__ = ["SweepSummary", "collect_summaries"]

log = logging.getLogger(__name__)


def collect_summaries(sweep_dir: str | Path) -> list[dict[str, Any]]:
    """Rows of every ``summary.json`` below ``sweep_dir`` (one per job), sorted by job number.

    Each row carries the job's ``overrides`` string as well as the scalar results.
    """
    rows = []
    for path in sorted(Path(sweep_dir).glob("*/summary.json")):
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            log.warning("skipping unreadable %s: %s", path, exc)
            continue
        row = {"job": path.parent.name}
        row.update({k: v for k, v in data.items() if not isinstance(v, (dict, list))})
        rows.append(row)
    rows.sort(key=lambda r: (len(r["job"]), r["job"]))
    return rows


class SweepSummary(Callback):
    """After a multirun, write ``summary.csv`` in the sweep folder: one row per job.

    Columns: the job number, its overrides, and every scalar of the job's ``summary.json``
    (final cost, final state error, iterations, wall time, horizon, ...).
    """

    def __init__(self, filename: str = "summary.csv"):
        self.filename = filename

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        rows = collect_summaries(sweep_dir)
        if not rows:
            log.warning("no job summaries found under %s", sweep_dir)
            return
        from gpslab.reports.episodes import write_rows

        out = write_rows(sweep_dir / self.filename, rows)
        log.info("sweep summary (%d jobs) written to %s", len(rows), out)
