# The gain policy: the margins every gain must meet, the same for the `controller` (every gain
# it applies) and the `gain_service` (every design and gain file it publishes), so the service
# never publishes a gain the controller refuses for a margin. Give this file to BOTH nodes,
# before their own file:
#   ros2 run ipc_lmi gain_service --ros-args --params-file config/gain_policy.yaml \
#       --params-file config/gain_service.yaml
#   ros2 run ipc_lmi controller --ros-args --params-file config/gain_policy.yaml \
#       --params-file config/controller.yaml
# These figures are here only (not in controller.yaml or gain_service.yaml). The one declaration
# of each parameter is GAIN_POLICY_PARAMETERS in ipc_control/design/gain_check.py, declared by
# both nodes (read-only); test/test_params_files.py fails when a value here differs from it,
# unless its line says why with `# override: <reason>`. A changed margin goes here, for both.
/**:  # any namespace, any node name: both nodes, every robot
  ros__parameters:
    min_decay_rate: 0.1         # slowest closed-loop pole at most -min_decay_rate (1/s), 0..100
    max_spectral_radius: 0.9999 # spectral radius of the loop sampled at rate_hz (one sample of delay)
