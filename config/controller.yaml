# ROS parameters of the `controller` node, with their defaults:
#   ros2 run ipc_lmi controller --ros-args --params-file config/controller.yaml
# Units: m, rad, s, Hz, V. Read-only parameters take effect at start-up only; x_ref is live
# (ros2 param set /controller x_ref 0.1). See docs/controller.md.
/**:  # any namespace, any node name (-r __ns:=/robot2, -r __node:=ctl2)
  ros__parameters:
    gain_file: ''               # '' = share/ipc_lmi/config/gain.yaml (written by `design`)
    physical_params_file: ''    # model incoming gains are checked against; '' = config/physical.yaml
    rate_hz: 200.0              # loop rate; also the rate of the sampled stability check
    v_max: 10.0                 # |V| <= v_max (saturation), read-only
    x_ref: 0.0                  # cart set-point (live), |x_ref| < x_limit
    lockstep: false             # answer each joint_states with one command (plant lockstep mode)
    theta_limit: 0.5            # |theta| beyond this -> 0 V, latched fault (> 0)
    x_limit: 1.0                # |x| beyond this -> 0 V, latched fault
    stale_timeout: 0.1          # newest state older than this -> 0 V for the cycle
    watchdog_timeout: 1.0       # wall s without joint_states -> latched fault (>= 0.01)
    realtime_priority: 50       # SCHED_FIFO of the loop thread only (0 = normal scheduling)
    diagnostics_period: 1.0     # /diagnostics period (wall s)
    stats_window: 2000          # cycles in the timing statistics (10 s at 200 Hz)
    publish_command_info: false # also publish ~/command_info with each command
