"""Simulation side of ipc_lmi: the pybullet robot, its motor model and the plant node."""
