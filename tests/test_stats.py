"""The comparison's statistics (gpslab.reports.stats, rliable): the IQM and its stratified-
bootstrap interval, steps to a threshold with an interval, the IQM curve with its band, and
the figures."""

import numpy as np
import pytest

from gpslab.reports import stats


def test_iqm_is_the_trimmed_mean_and_its_interval_covers_it():
    rng = np.random.default_rng(0)
    a = rng.normal(1.0, 0.1, size=(5, 6))  # 5 runs x 6 faces
    b = rng.normal(0.5, 0.1, size=(5, 6))
    b[0, 0] = 100.0  # one outlier: the IQM ignores it, the mean would not
    est = stats.interval_estimates({"a": a, "b": b}, reps=500)
    x = np.sort(a.ravel())
    assert est["a"]["iqm"] == pytest.approx(x[7:23].mean())  # 30 scores: 7 cut at each end
    assert est["b"]["iqm"] < 0.7
    for k in ("a", "b"):
        assert est[k]["iqm_low"] < est[k]["iqm"] < est[k]["iqm_high"]
        assert est[k]["runs"] == 5 and est[k]["scores"] == 30
    assert est["a"]["iqm_low"] > est["b"]["iqm_high"]  # separated
    assert est["b"]["median"] == pytest.approx(np.median(b))  # the median of all scores
    again = stats.interval_estimates({"a": a, "b": b}, reps=500)
    assert again == est  # seeded
    with pytest.raises(ValueError, match="NaN"):
        stats.interval_estimates({"a": np.array([[np.nan]])})


def test_the_interval_resamples_whole_runs_not_correlated_columns():
    """Three networks scoring 0, 1 and 2 on each of 6 faces: 3 samples, not 18. Resampling
    runs whole, the interval reaches from 0 to 2 (all-0 and all-2 resamples occur); the
    stratified bootstrap that resamples each face apart would give about 0.4 - 1.6."""
    x = np.repeat(np.array([[0.0], [1.0], [2.0]]), 6, axis=1)
    est = stats.interval_estimates({"net": x}, reps=2000)["net"]
    assert est["iqm"] == 1.0 and est["runs"] == 3 and est["scores"] == 18
    assert est["iqm_low"] == 0.0 and est["iqm_high"] == 2.0


def _curve(points):
    return [{"transitions": t, "m": v} for t, v in points]


def test_steps_to_a_threshold_with_runs_that_never_reach_it():
    curves = [_curve([(0, 0.0), (100, 0.5), (200, 0.95)]),
              _curve([(0, 0.0), (100, 0.92), (200, 0.99)]),
              _curve([(0, 0.0), (100, 0.1), (300, 0.2)])]
    st = stats.steps_to(curves, "m", 0.9)
    assert st["steps"] == [200.0, 100.0, None]
    assert st["reached"] == 2 and st["runs"] == 3 and st["budget"] == 300
    # the run that never got there counts as never: the median of (100, 200, never) is 200,
    # and resamples drawing it twice or more put the interval's upper end at never
    assert st["median"] == 200.0 and st["low"] == 100.0 and st["high"] is None
    few = stats.steps_to(curves, "m", 0.96)  # only one of three: no median
    assert few["reached"] == 1 and "median" not in few
    none = stats.steps_to(curves, "m", 2.0)
    assert none["reached"] == 0 and "median" not in none


def test_curve_band_holds_each_run_between_its_evaluations():
    curves = [_curve([(10, 1.0), (30, 3.0)]), _curve([(20, 2.0), (30, 4.0)])]
    band = stats.curve_band(curves, "m", reps=200)
    np.testing.assert_array_equal(band["x"], [10, 20, 30])
    # at 10 only the first run has a value; at 20 the first holds 1.0, the second is 2.0
    np.testing.assert_allclose(band["iqm"], [1.0, 1.5, 3.5])
    assert band["low"][1] >= 1.0 and band["high"][1] <= 2.0


def test_figures_are_written(tmp_path):
    curves = [_curve([(10, 0.1 * i), (100, 0.5 + 0.1 * i)]) for i in range(3)]
    band = stats.curve_band(curves, "m")
    p = stats.plot_curves({"A": band}, tmp_path / "c.png", ylabel="m", title="t",
                          thresholds=[(0.6, "bar")], points={"solver": (50, 0.7)})
    assert p.stat().st_size > 10_000
    q = stats.plot_profiles({"A": np.array([[0.1, 0.5], [0.4, 0.9]]),
                             "B": np.array([[0.2, 0.3], [0.3, 0.2]])}, tmp_path / "p.png",
                            xlabel="m", reps=100)
    assert q.stat().st_size > 10_000
