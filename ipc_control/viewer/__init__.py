"""Live viewing without RViz: what the Foxglove bridge serves (no ROS in here)."""
