"""rosbag2 I/O without ROS: reading bags into arrays, writing, recovering a killed recording."""
