"""Imports the built-in reports so that they register (:data:`gpslab.reports.REPORTS`), in
the order their hooks run: the experiment's measure, then the trajectory, then analyses."""

from gpslab.reports import held_out, pendulum, returns, robot, rolling, trajectory  # noqa: F401
