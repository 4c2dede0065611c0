# Monte Carlo of a gain on the nonlinear robot: ros2 run ipc_lmi sweep --config config/sweep.yaml
# Every key is validated (ipc_control/study/sweep_config.py); units m, m/s, rad, rad/s, s, N, V.
# Run i draws from SeedSequence(seed, spawn_key=(i,)): the same runs for any --workers or cluster.
runs: 10000
seed: 0
duration: 5.0            # s per run
chunk_size: 1250         # runs per task (fixed: the result does not depend on the workers)
worst_cases: 5           # worst runs listed, each with the command that reruns it alone
gain_file: ''            # '' = share config/gain.yaml; relative paths are beside this file
physical_params_file: '' # '' = share config/physical.yaml (the nominal plant)
x_ref: 0.0
loop:                    # the loop as it runs; a key left out is the shipped node parameter
  # (control_rate_hz, physics_rate_hz, supply_voltage, v_max, theta_limit, x_limit:
  # ipc_sim.closed_loop.LoopSettings, tied to config/plant.yaml and config/controller.yaml)
  delay_samples: 1       # the command of x_k acts from step k + 1 (the gain checks' loop)
parameters:              # uniform factors on config/physical.yaml
  cart_mass: [0.8, 1.2]
  rod_mass: [0.8, 1.2]
  rod_half_length: [0.9, 1.1]
  motor_alpha: [0.8, 1.2]
  motor_beta: [0.8, 1.2]
initial_state:           # uniform
  x: [-0.2, 0.2]
  xdot: [-0.2, 0.2]
  theta: [-0.25, 0.25]
  thetadot: [-0.5, 0.5]
push:                    # horizontal force on the rod's centre of mass
  probability: 0.5
  force: [-3.0, 3.0]
  start: [0.5, 2.0]
  duration: 0.1
noise:                   # standard deviation of the state the law sees, per sample
  x: 0.0005
  xdot: 0.005
  theta: 0.001
  thetadot: 0.01
success:                 # recovered: not fallen, not latched, and at the end within
  theta_band: 0.0087266  # rad (0.5 degree)
  x_band: 0.02           # m of x_ref
