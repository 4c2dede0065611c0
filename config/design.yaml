# Offline LMI design of the `design` executable (ros2 run ipc_lmi design). These values
# reproduce the paper: its numeric A, B (Section IV), Q = diag(100, 1, 2000, 1), R = 1, and the
# gamma bound taken from a 0.1 rad tilt. See docs/maths.md for the formulation.
plant:
  preset: paper                  # or physical_params_file: physical.yaml (next to this file)
q: [100.0, 1.0, 2000.0, 1.0]     # diagonal of Q over [x, xdot, theta, thetadot]; or a 4x4 matrix
r: 1.0                           # R (> 0), weight on the motor voltage squared
x0: [0.0, 0.0, 0.1, 0.0]         # initial state of the bound gamma >= x0^T P x0 (m, m/s, rad, rad/s)
rate_hz: 200.0                   # control rate of the sampled-loop check (Hz)
options:
  decay_rate: 0.0                # 1/s: every closed-loop pole left of -decay_rate (0 = off)
  v_max_bound: 0.0               # V: |V| <= v_max_bound from the ellipsoid through x0 (0 = off)
  # robust_<field>: [low, high] factors on a physical parameter ([] = nominal), for cart_mass,
  # rod_mass, rod_half_length, motor_alpha, motor_beta (the plant must then be physical), e.g.
  # robust_rod_mass: [0.8, 1.2]
