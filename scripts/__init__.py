"""Command-line entry points of gpslab (thin: parse config, build, run, save)."""
