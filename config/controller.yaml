# ROS parameters of the `controller` node, every one with its declared default, but for the
# gain policy (min_decay_rate, max_spectral_radius), which it shares with the gain service and
# which is in config/gain_policy.yaml only:
#   ros2 run ipc_lmi controller --ros-args --params-file config/gain_policy.yaml \
#       --params-file config/controller.yaml
# Units: m, rad, s, Hz, V. Read-only parameters take effect at start-up only; x_ref is live
# (ros2 param set /controller x_ref 0.1). See docs/controller.md.
# The one declaration of each parameter is PARAMETER_TABLE in ipc_control/nodes/controller.py;
# test/test_params_files.py fails when a value here differs from it, unless its line says why
# with `# override: <reason>`.
/**:  # any namespace, any node name (-r __ns:=/robot2, -r __node:=ctl2)
  ros__parameters:
    gain_file: ''               # '' = share/ipc_lmi/config/gain.yaml (written by `design`)
    physical_params_file: ''    # model incoming gains are checked against; '' = config/physical.yaml
    rate_hz: 200.0              # loop rate; also the rate of the sampled stability check
    v_max: 10.0                 # |V| <= v_max (saturation), read-only
    lockstep: false             # answer each joint_states with one command (plant lockstep mode)
    theta_limit: 0.5            # |theta| beyond this -> 0 V, latched fault (> 0)
    x_limit: 1.0                # |x| beyond this -> 0 V, latched fault
    x_ref: 0.0                  # cart set-point (live), |x_ref| < x_limit
    stale_timeout: 0.01         # newest state older than this -> 0 V (first 0 V within 20 ms)
    stale_latch_timeout: 0.1    # use_sim_time: plant time this long without a state -> latched fault
    gain_source_node: gain_service  # the only node (in this namespace) whose gains are applied
    state_source_node: plant    # any other joint_states publisher is a diagnostics warning
    watchdog_timeout: 1.0       # wall s without joint_states -> latched fault (>= 0.01)
    diagnostics_period: 1.0     # /diagnostics period (wall s)
    stats_window: 2000          # cycles in the timing statistics (10 s at 200 Hz)
    realtime_priority: 50       # SCHED_FIFO of the loop thread only (0 = normal scheduling)
    publish_command_info: false # also publish ~/command_info with each command
    executor: events            # events (rclpy EventsExecutor) or single_threaded; read-only
