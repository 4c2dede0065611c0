# test/ros2cli_calls.py: `ros2 param load /controller` of this file (one live parameter at its
# default, one read-only one), answered by the real CLI and the stand-in alike.
/**:
  ros__parameters:
    x_ref: 0.0
    v_max: 10.0
