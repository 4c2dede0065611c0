"""The plant: the simulation loop without ROS (core, pacing, inbox, health) and its node."""
