# ROS parameters of the `gain_service` node, every one with its declared default (the paper's
# design), but for the gain policy (min_decay_rate, max_spectral_radius), which it shares with
# the controller and which is in config/gain_policy.yaml only:
#   ros2 run ipc_lmi gain_service --ros-args --params-file config/gain_policy.yaml \
#       --params-file config/gain_service.yaml
# Every design parameter is live: `ros2 param set /gain_service q "[400.0, 1.0, 2000.0, 1.0]"`
# re-solves, and only a valid, feasible design is accepted and published. Write doubles as
# 1.0, not 1. See docs/controller.md.
# The one declaration of each parameter is PARAMETER_TABLE in ipc_control/nodes/gain_service.py;
# test/test_params_files.py fails when a value here differs from it, unless its line says why
# with `# override: <reason>`.
/**:  # any namespace, any node name (-r __ns:=/robot2, -r __node:=gs2)
  ros__parameters:
    q: [100.0, 1.0, 2000.0, 1.0]  # diagonal of Q for [x, xdot, theta, thetadot]
    q_full: []                    # 16 doubles (row-major Q) replace q when not empty
    r: 1.0                        # R > 0 (1/V^2), 1e-9..1e9
    x0: [0.0, 0.0, 0.1, 0.0]      # start of the bound gamma >= x0^T P x0 (and of the input bound)
    decay_rate: 0.0               # every pole Re < -decay_rate (1/s), 0..1000; 0 = none
    v_max_bound: 0.0              # |V| <= v_max_bound from the ellipsoid through x0; 0 = none
    robust_cart_mass: []          # [low, high] factors, 0 < low <= 1 <= high; [] = nominal
    robust_rod_mass: []
    robust_rod_half_length: []
    robust_motor_alpha: []
    robust_motor_beta: []
    gain_file: ''                 # publish this gain file's K instead of the design; '' = the design
    physical_params_file: ''      # '' = share/ipc_lmi/config/physical.yaml (read-only)
    rate_hz: 200.0                # controller loop rate the design is checked at (read-only)
    persist_file: ''              # '' = off; a path saves accepted retunes, one file per node (read-only)
    diagnostics_period: 1.0       # /diagnostics period (wall s)
    executor: events              # events (rclpy EventsExecutor) or single_threaded (read-only)
