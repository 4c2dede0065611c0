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
region_of_attraction:
  states: [x, xdot, theta, thetadot, u_prev]
  P:
  - [76.89910475, 35.03256038, 70.66337656, 17.29674975, -0.1009874194]
  - [35.03256038, 18.74382895, 36.15179746, 9.22199044, -0.07324371156]
  - [70.66337656, 36.15179746, 96.22220784, 17.95176528, -0.1651677019]
  - [17.29674975, 9.22199044, 17.95176528, 4.789075538, -0.03477248775]
  - [-0.1009874194, -0.07324371156, -0.1651677019, -0.03477248775, 0.003700839847]
  level: 1.0
  theta_max: 0.2
  thetadot_max: 2.0
  x_max: 0.999
  tilt_from_rest: 0.101
  contraction_per_sample: 0.9990943547
  saturation_H: [26.75951052, 20.66824663, 44.3220642, 9.928653155, -0.04420382396]
  P_hold:
    states: [x, xdot, theta, thetadot, u_applied, u_pending]
    tau_0:
    - [78.47778527, 36.77920355, 74.46461814, 18.11362057, -0.1168028191, -0.1037230383]
    - [36.77920355, 20.21349444, 39.44808542, 9.912927583, -0.08220723873, -0.07692453847]
    - [74.46461814, 39.44808542, 103.5649507, 19.50219631, -0.1859436596, -0.1751595571]
    - [18.11362057, 9.912927583, 19.50219631, 5.113733375, -0.03907148926, -0.03628916729]
    - [-0.1168028191, -0.08220723873, -0.1859436596, -0.03907148926, 0.003689381699, 0.0003356338093]
    - [-0.1037230383, -0.07692453847, -0.1751595571, -0.03628916729, 0.0003356338093, 0.003719200588]
    tau_T:
    - [76.97049898, 35.06245969, 70.72062517, 17.31332639, 0.0004813754741, -0.1010576533]
    - [35.06245969, 18.76306293, 36.19268878, 9.229315121, -0.0005666972654, -0.07333699504]
    - [70.72062517, 36.19268878, 96.33909901, 17.96425569, -0.002066016101, -0.16541466]
    - [17.31332639, 9.229315121, 17.96425569, 4.793912081, 0.0002662604167, -0.03479192434]
    - [0.0004813754741, -0.0005666972654, -0.002066016101, 0.0002662604167, 0.0001449095544, 6.719321426e-06]
    - [-0.1010576533, -0.07333699504, -0.16541466, -0.03479192434, 6.719321426e-06, 0.003704629386]
  limited_by: 'the slab of the polytopic model: theta <= 0.2, thetadot <= 2'
  method: quasi-LPV polytope of the nonlinear equations over |theta| <= theta_max, |thetadot| <= thetadot_max
    (2^6 vertices); Hu-Lin saturation polytope; time-varying quadratic Lyapunov function over the hold
    period with one sample of delay; contraction rho per sample chosen by bisection
  model: nonlinear cart-pendulum equations (config/physical.yaml), sampled at the control rate, zero-order
    hold, one sample of delay, saturation
  boundary_check:
    runs: 10000
    seconds: 10.0
    seed: 0
    failures: {euler: 0, rk4: 0}
    max_lyapunov_ratio: {euler: 1.0, rk4: 1.0}
    linear_certificate: {tilt_from_rest: 0.2096, model: 'linear (paper A, B) sampled loop', failures_on_nonlinear: 462}
