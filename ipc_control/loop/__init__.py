"""The 200 Hz control loop without ROS: control law, safety supervisor, deadlines, statistics."""
