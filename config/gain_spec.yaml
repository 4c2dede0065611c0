# State-feedback gain u = K x, state [x, xdot, theta, thetadot] (m, m/s, rad, rad/s),
# u in volts. Written by `ros2 run ipc_lmi design`; read by the controller.
# eigenvalues are [real, imaginary] pairs of A + B K.
K: [46.67031068863983, 26.368758678197345, 62.658796864174995, 12.533851619260806]
state: [x, xdot, theta, thetadot]
gamma: 1155.3726042929795
Q:
- [100.0, 0.0, 0.0, 0.0]
- [0.0, 1.0, 0.0, 0.0]
- [0.0, 0.0, 2000.0, 0.0]
- [0.0, 0.0, 0.0, 1.0]
R:
- [1.0]
x0: [0.0, 0.0, 0.1, 0.0]
eigenvalues:
- [-14.724894278388625, 0.0]
- [-5.18361321940629, 4.933710172317016]
- [-5.18361321940629, -4.933710172317016]
- [-5.064771352152305, 0.0]
sampled_spectral_radius: 0.9747613692058447
solver: CLARABEL
status: optimal
solve_time_s: 0.0
options: {decay_rate: 5.0, v_max: 12.0, n_vertices: 0}
P:
- [115537.26154917681, 40860.16620441678, 91663.78591209467, 18153.959890036098]
- [40860.16620441678, 15583.047166496488, 35111.157502793896, 7012.034855236366]
- [91663.78591209467, 35111.157502793896, 79658.6904858629, 15857.609414164745]
- [18153.959890036098, 7012.034855236366, 15857.609414164745, 3167.898745527371]
plant: preset paper
config: config/design_spec.yaml
rate_hz: 200.0
spec:
  met: true
  region: {decay_rate: 5.0, sector_deg: 45.0, max_pole_magnitude: 60.0}
  verified_on: nonlinear pybullet robot, physics 1000 Hz, control 200 Hz, zero-order hold, 1 sample(s)
    of delay, saturation at 12 V within the 12 V supply, safety limits |theta| 0.5 rad, |x| 1 m
  lines:
  - {case: tilt recovery from 0.1 rad, metric: settling time, definition: 'theta within max(2% |theta0|,
      1 mrad) of 0 until the end', required: < 5 s, limit: 5.0, value: 1.1887670926115639, unit: s, met: true}
  - {case: tilt recovery from 0.1 rad, metric: overshoot, definition: peak of theta on the other side
      of 0, required: < 10 deg, limit: 10.0, value: 4.455335067329391, unit: deg, met: true}
  - {case: tilt recovery from 0.1 rad, metric: rise time, definition: theta from 0.9 theta0 to 0.1 theta0,
    required: < 0.5 s, limit: 0.5, value: 0.06297258354634983, unit: s, met: true}
  - {case: tilt recovery from 0.1 rad, metric: peak |V|, definition: largest applied voltage (supply
      limit), required: <= 12 V, limit: 12.0, value: 6.425837936187835, unit: V, met: true}
  - {case: cart step of 0.1 m, metric: settling time, definition: 'x within max(2% of the step, 1 mm)
      of x_ref until the end', required: < 5 s, limit: 5.0, value: 0.9927248669813838, unit: s, met: true}
  - {case: cart step of 0.1 m, metric: peak tilt, definition: largest |theta| during the move, required: <
      10 deg, limit: 10.0, value: 5.415763323484418, unit: deg, met: true}
  - {case: cart step of 0.1 m, metric: rise time, definition: x from 10% to 90% of the step, required: <
      0.5 s, limit: 0.5, value: 0.25207474048368994, unit: s, met: true}
  - {case: cart step of 0.1 m, metric: peak |V|, definition: largest applied voltage (supply limit),
    required: <= 12 V, limit: 12.0, value: 4.667031068863984, unit: V, met: true}
  certificates:
  - {what: 'poles in the region Re < -5, damping >= 0.71, |s| < 60; J <= gamma = 1155 from each test
      state; |V| <= 12 V on an ellipsoid holding both test states (LMIs checked with the returned P and
      K, worst test state 1 in the ellipsoid)', loop: 'continuous linear loop (no sampling, no delay)'}
  - {what: 'sampled loop stable with margin (200 Hz, zero-order hold, one sample of delay; gain_check)',
    loop: linear sampled loop at 200 Hz with delay}
  - {what: every spec line measured (the table), loop: 'nonlinear pybullet robot, physics 1000 Hz, control
      200 Hz, zero-order hold, 1 sample(s) of delay, saturation at 12 V within the 12 V supply, safety
      limits |theta| 0.5 rad, |x| 1 m'}
  supply_voltage: 12.0
  note: 'the verified runs peak at 6.43 V: a controller whose v_max is at least that applies them unsaturated'
created: '2026-12-15T00:05:06+00:00'
