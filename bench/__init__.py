"""Benchmarks of ipc_lmi: scripts that print their figures and save them as JSON."""
