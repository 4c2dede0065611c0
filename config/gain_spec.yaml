# State-feedback gain u = K x, state [x, xdot, theta, thetadot] (m, m/s, rad, rad/s),
# u in volts. Written by `ros2 run ipc_lmi design`; read by the controller.
# eigenvalues are [real, imaginary] pairs of A + B K.
K: [46.6701, 26.3687, 62.6586, 12.5338]
state: [x, xdot, theta, thetadot]
gamma: 1111.597597
Q:
- [100.0, 0.0, 0.0, 0.0]
- [0.0, 1.0, 0.0, 0.0]
- [0.0, 0.0, 2000.0, 0.0]
- [0.0, 0.0, 0.0, 1.0]
R:
- [1.0]
x0: [0.0, 0.0, 0.1, 0.0]
eigenvalues:
- [-14.72436376, 0.0]
- [-5.183734493, 4.933688012]
- [-5.183734493, -4.933688012]
- [-5.064828249, 0.0]
sampled_spectral_radius: 0.9747610402
solver: CLARABEL
status: optimal
options: {decay_rate: 5.0, v_max: 12.0, n_vertices: 0}
P:
- [111159.5374, 39260.35009, 88160.0874, 17445.39617]
- [39260.35009, 14957.07985, 33723.99641, 6731.077051]
- [88160.0874, 33723.99641, 76577.93584, 15233.38009]
- [17445.39617, 6731.077051, 15233.38009, 3041.458916]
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
      1 mrad) of 0 until the end', required: < 5 s, limit: 5.0, value: 1.18877, unit: s, met: true}
  - {case: tilt recovery from 0.1 rad, metric: overshoot, definition: peak of theta on the other side
      of 0, required: < 10 deg, limit: 10.0, value: 4.455351, unit: deg, met: true}
  - {case: tilt recovery from 0.1 rad, metric: rise time, definition: theta from 0.9 theta0 to 0.1 theta0,
    required: < 0.5 s, limit: 0.5, value: 0.062973, unit: s, met: true}
  - {case: tilt recovery from 0.1 rad, metric: peak |V|, definition: largest applied voltage (supply
      limit), required: <= 12 V, limit: 12.0, value: 6.425818, unit: V, met: true}
  - {case: cart step of 0.1 m, metric: settling time, definition: 'x within max(2% of the step, 1 mm)
      of x_ref until the end', required: < 5 s, limit: 5.0, value: 0.992716, unit: s, met: true}
  - {case: cart step of 0.1 m, metric: peak tilt, definition: largest |theta| during the move, required: <
      10 deg, limit: 10.0, value: 5.41577, unit: deg, met: true}
  - {case: cart step of 0.1 m, metric: rise time, definition: x from 10% to 90% of the step, required: <
      0.5 s, limit: 0.5, value: 0.252076, unit: s, met: true}
  - {case: cart step of 0.1 m, metric: peak |V|, definition: largest applied voltage (supply limit),
    required: <= 12 V, limit: 12.0, value: 4.66701, unit: V, met: true}
  certificates:
  - {what: 'poles in the region Re < -5, damping >= 0.71, |s| < 60; J <= gamma = 1112 from each test
      state; |V| <= 12 V on an ellipsoid holding both test states (LMIs checked with the returned P and
      K, worst decay 5 1/s at nominal)', loop: 'continuous linear loop (no sampling, no delay)'}
  - {what: 'sampled loop stable with margin (200 Hz, zero-order hold, one sample of delay; gain_check)',
    loop: linear sampled loop at 200 Hz with delay}
  - {what: every spec line measured (the table), loop: 'nonlinear pybullet robot, physics 1000 Hz, control
      200 Hz, zero-order hold, 1 sample(s) of delay, saturation at 12 V within the 12 V supply, safety
      limits |theta| 0.5 rad, |x| 1 m'}
  supply_voltage: 12.0
  note: 'the verified runs peak at 6.43 V: a controller whose v_max is at least that applies them unsaturated'
accuracy: 'K is given to 6 significant digits and is the same on any machine: the polished LMI answer
  (re-centred solves that agree to better than 1e-6 relative), rounded, then certified on its own (P
  and gamma from the problem with K fixed, every LMI checked with them). P and gamma are accurate to
  about 1e-7 relative (their last digits differ between CPUs); the poles and the spectral radius are
  those of this K, to 10 digits; the spec lines are measured on the robot with this K, to 6 decimals.'
