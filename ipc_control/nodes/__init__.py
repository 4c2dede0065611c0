"""The ROS 2 nodes of the controller side: thin adapters between ROS and the pure modules."""
