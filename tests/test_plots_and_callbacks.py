"""Plot helpers write real figures; the sweep summary collects job results."""

import csv
import json

import numpy as np
from omegaconf import OmegaConf

from gpslab.plots import break_at_wrap, control_plot, cost_plot, phase_plot
from gpslab.scripts.callbacks import SweepSummary


def test_break_at_wrap_inserts_gap_only_at_jumps():
    th = np.array([3.0, 3.1, -3.1, -3.0, -2.9])
    a, b = break_at_wrap(th, np.arange(5.0))
    assert np.isnan(a).sum() == 1 and np.isnan(a[2])
    assert np.nanmax(np.abs(np.diff(a[~np.isnan(a)][:2]))) < 0.2
    a, _ = break_at_wrap(np.linspace(-1, 1, 10), np.zeros(10))
    assert not np.isnan(a).any()


def test_plots_write_png(tmp_path):
    x = np.column_stack([np.linspace(1.5, 3.5, 50), np.sin(np.linspace(0, 3, 50))])
    for fn, args, kw in [
        (phase_plot, (x, x * 0.9), {"goal": (np.pi, 0.0)}),
        (control_plot, (np.ones((49, 1)), np.zeros((49, 1))), {"dt": 0.01, "limits": (-5, 5)}),
        (cost_plot, ([10.0, 3.0, 1.0],), {}),
    ]:
        path = fn(*args, path=tmp_path / f"{fn.__name__}.png", **kw)
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_sweep_summary_writes_one_row_per_job(tmp_path):
    for job, cost in [("0", 1.5), ("1", 0.5), ("10", 0.1)]:
        (tmp_path / job).mkdir()
        (tmp_path / job / "summary.json").write_text(json.dumps(
            {"horizon": int(job) + 78, "final_cost": cost, "nested": {"x": 1}}))
    (tmp_path / "2").mkdir()
    (tmp_path / "2" / "summary.json").write_text("{corrupt")
    cfg = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}})
    SweepSummary().on_multirun_end(cfg)
    rows = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert [r["job"] for r in rows] == ["0", "1", "10"]
    assert [float(r["final_cost"]) for r in rows] == [1.5, 0.5, 0.1]
    assert "nested" not in rows[0]
