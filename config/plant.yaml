# ROS parameters of the `plant` node (the simulated robot), every one with its declared default:
#   ros2 run ipc_lmi plant --ros-args --params-file config/plant.yaml
# Units: m, m/s, rad, rad/s, s (sim time unless said), Hz, V. See docs/plant.md.
# The one declaration of each parameter is PARAMETER_TABLE in ipc_sim/plant/node.py;
# test/test_params_files.py fails when a value here differs from it, unless its line says why
# with `# override: <reason>`.
/**:  # any namespace, any node name (-r __ns:=/robot2, -r __node:=plant2)
  ros__parameters:
    initial_state: [0.0, 0.0, 0.0, 0.0]  # [x, xdot, theta, thetadot]; theta > 0 tilts toward +x
    real_time_factor: 1.0      # [-1000, 1000]: 1.0 = wall clock, larger = faster, <= 0 = fastest
    wait_for_command: true     # hold initial_state until the first motor_voltage (and after reset)
    hold_until_subscribers: 0  # with wait_for_command: hold until joint_states has this many readers
    lockstep: false            # deterministic: one publish period per command received
    pause_at: -1.0             # lockstep: stop before the state of this plant time (s); < 0 = never
    lockstep_timeout: 1.0      # wall s lockstep waits for a command before counting a miss
    publish_rate_hz: 200.0     # joint_states and /clock rate; must divide physics_rate_hz
    physics_rate_hz: 1000.0    # pybullet steps per sim second (read-only)
    supply_voltage: 12.0       # commands beyond +-supply_voltage are clipped and counted
    command_timeout: 0.05      # no good motor_voltage for this long -> 0 V (counted)
    disturbance_duration: 0.1  # a disturbance force acts this long
    travel_limit: 1.0          # cart stops at +-travel_limit (read-only)
    physical_params_file: ''   # '' = share/ipc_lmi/config/physical.yaml (read-only)
    publish_clock: true        # sim time on /clock; false on all but one plant per domain (read-only)
    gui: false                 # pybullet GUI window (read-only; needs a display)
    executor: events           # events or single_threaded: what runs the callbacks in the loop's waits (read-only)
