"""Offline analysis of a run: segments, metrics with explicit definitions, loop timing, plots."""
