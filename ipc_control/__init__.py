"""Control side of ipc_lmi: model, LMI synthesis, control law, metrics and their ROS nodes."""
