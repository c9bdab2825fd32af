"""Plot helpers draw their input data and write it as PNG images; the sweep summary collects job
results."""

import csv
import json

import numpy as np
from omegaconf import OmegaConf

from gpslab.plots import break_at_wrap, control_plot, cost_plot, phase_plot
from gpslab.reports.sweep import SweepSummary


def test_break_at_wrap_inserts_gap_only_at_jumps():
    th = np.array([3.0, 3.1, -3.1, -3.0, -2.9])
    a, b = break_at_wrap(th, np.arange(5.0))
    assert np.isnan(a).sum() == 1 and np.isnan(a[2])
    assert np.nanmax(np.abs(np.diff(a[~np.isnan(a)][:2]))) < 0.2
    a, _ = break_at_wrap(np.linspace(-1, 1, 10), np.zeros(10))
    assert not np.isnan(a).any()


BLUE = np.array([0x1F, 0x77, 0xB4]) / 255  # matplotlib's "tab:blue": the optimised trajectory
DPI = 120  # what gpslab.plots writes figures at


def _swing(shift=0.0, n=50):
    """A (n, 2) pendulum trajectory inside the plotted window (theta in rad, theta_dot in rad/s)."""
    return np.column_stack([np.linspace(-2.5, 2.5, n), np.sin(np.linspace(0, 3, n)) + shift])


def _phase_png(x, path):
    """``phase_plot`` of ``x`` written to ``path`` on a figure made here (kept open, so that its
    data -> pixel transform can be read); returns the image (H, W, RGB in [0, 1]) and the pixel
    (row, column) of each point of ``x``."""
    import matplotlib.pyplot as plt
    from matplotlib.image import imread

    fig, ax = plt.subplots(figsize=(6.0, 4.5), dpi=DPI, layout="constrained")
    try:
        assert phase_plot(x, goal=(np.pi, 0.0), ax=ax, path=path) == path
        img = imread(path)[..., :3]
        col, row = ax.transData.transform(x).T  # display pixels, origin at the bottom left
    finally:
        plt.close(fig)
    return img, np.column_stack([img.shape[0] - row, col]).round().astype(int)


def _is_blue(img, pixels, tol=0.12, reach=1):
    """Per pixel (row, column): whether a pixel within ``reach`` of it is the trajectory's blue."""
    out = []
    for r, c in pixels:
        patch = img[max(r - reach, 0):r + reach + 1, max(c - reach, 0):c + reach + 1]
        out.append(bool((np.abs(patch - BLUE).max(axis=-1) < tol).any()))
    return np.array(out)


def test_phase_plot_png_shows_the_trajectory_where_its_data_lie(tmp_path):
    a, b = _swing(), _swing(shift=1.5)
    img_a, px_a = _phase_png(a, tmp_path / "a.png")
    img_b, px_b = _phase_png(b, tmp_path / "b.png")
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert img_a.shape == img_b.shape and img_a.shape[:2] == (round(4.5 * DPI), round(6.0 * DPI))
    inner = slice(3, -3)  # the start '+' and the goal '*' are drawn over the ends
    # each image is blue along its own trajectory ...
    assert _is_blue(img_a, px_a[inner]).mean() > 0.95
    assert _is_blue(img_b, px_b[inner]).mean() > 0.95
    # ... and not along the other one (1.5 rad/s apart): the images show the data
    assert _is_blue(img_a, px_b[inner]).mean() < 0.2
    assert _is_blue(img_b, px_a[inner]).mean() < 0.2
    assert np.abs(img_a - img_b).max() > 0.5


def test_plots_draw_their_input_data():
    import matplotlib.pyplot as plt

    x = np.column_stack([np.linspace(1.5, 3.5, 50), np.sin(np.linspace(0, 3, 50))])
    fig, axes = plt.subplots(1, 4)
    try:
        phase_plot(x, x * 0.9, goal=(np.pi, 0.0), ax=axes[0])
        lines = {ln.get_label(): ln for ln in axes[0].get_lines()}
        th, thd = break_at_wrap(x[:, 0], x[:, 1])  # theta crosses pi: wrapped, one NaN gap
        assert np.isnan(th).sum() == 1
        np.testing.assert_array_equal(lines["optimised"].get_xdata(), th)
        np.testing.assert_array_equal(lines["optimised"].get_ydata(), thd)
        np.testing.assert_array_equal(lines["initial"].get_ydata(),
                                      break_at_wrap(0.9 * x[:, 0], 0.9 * x[:, 1])[1])
        assert lines["initial"].get_linestyle() == "--" and lines["optimised"].get_linestyle() == "-"
        # the goal theta = pi sits on the wrap: drawn at both -pi and pi
        stars = [ln for ln in axes[0].get_lines() if ln.get_marker() == "*"]
        assert sorted(float(ln.get_xdata()[0]) for ln in stars) == [-np.pi, np.pi]

        u, u0 = np.linspace(-4.0, 4.0, 49)[:, None], np.zeros((49, 1))
        control_plot(u, u0, dt=0.01, limits=(-5, 5), ax=axes[1])
        lines = {ln.get_label(): ln for ln in axes[1].get_lines()}
        np.testing.assert_allclose(lines["optimised"].get_xdata(), np.arange(49) * 0.01)
        np.testing.assert_array_equal(lines["optimised"].get_ydata(), u[:, 0])
        assert lines["optimised"].get_drawstyle() == "steps-post"  # zero-order hold
        limits = [ln for ln in axes[1].get_lines() if ln.get_linestyle() == ":"]
        assert sorted(float(ln.get_ydata()[0]) for ln in limits) == [-5.0, 5.0]
        assert axes[1].get_xlabel() == "time (s)"

        cost_plot([10.0, 3.0, 1.0], ax=axes[2])
        (line,) = axes[2].get_lines()
        np.testing.assert_array_equal(line.get_ydata(), [10.0, 3.0, 1.0])
        assert axes[2].get_yscale() == "log"
        cost_plot([1.0, 0.0], ax=axes[3])  # a zero cost: no log axis
        assert axes[3].get_yscale() == "linear"
    finally:
        plt.close(fig)


def test_plots_write_png_and_close_their_figures(tmp_path):
    import matplotlib.pyplot as plt
    from matplotlib.image import imread

    x = np.column_stack([np.linspace(1.5, 3.5, 50), np.sin(np.linspace(0, 3, 50))])
    open_before = plt.get_fignums()
    for fn, args, kw in [
        (phase_plot, (x, x * 0.9), {"goal": (np.pi, 0.0)}),
        (control_plot, (np.ones((49, 1)), np.zeros((49, 1))), {"dt": 0.01, "limits": (-5, 5)}),
        (cost_plot, ([10.0, 3.0, 1.0],), {}),
    ]:
        path = fn(*args, path=tmp_path / f"{fn.__name__}.png", **kw)
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = imread(path)[..., :3]
        assert img.shape[:2] == (round(4.5 * DPI), round(6.0 * DPI))
        assert (np.abs(img - BLUE).max(axis=-1) < 0.12).sum() > 100, fn.__name__  # data drawn
    assert plt.get_fignums() == open_before  # a figure made for a file is closed
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "control_plot.png", "cost_plot.png", "phase_plot.png"]  # no temporary file left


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
