"""Algorithms of gpslab: the LQR family (``gpslab.algos.lqr``), iLQR/DDP, planners, MDGPS."""
