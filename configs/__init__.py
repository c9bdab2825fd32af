"""Hydra configuration files of gpslab (``pkg://gpslab.configs``)."""
