"""Base of the ipc_lmi package: the wire contract, errors and physical parameters."""
