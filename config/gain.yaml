# State-feedback gain u = K x, state [x, xdot, theta, thetadot] (m, m/s, rad, rad/s),
# u in volts. Written by `ros2 run ipc_lmi design`; read by the controller.
# eigenvalues are [real, imaginary] pairs of A + B K.
K: [10.0, 16.55742053, 64.56625368, 9.276071352]
state: [x, xdot, theta, thetadot]
gamma: 2.902782153
Q:
- [100.0, 0.0, 0.0, 0.0]
- [0.0, 1.0, 0.0, 0.0]
- [0.0, 0.0, 2000.0, 0.0]
- [0.0, 0.0, 0.0, 1.0]
R:
- [1.0]
x0: [0.0, 0.0, 0.1, 0.0]
eigenvalues:
- [-16.97024765, 10.09787751]
- [-16.97024765, -10.09787751]
- [-1.169761731, 0.854527678]
- [-1.169761731, -0.854527678]
sampled_spectral_radius: 0.994129941
solver: CLARABEL
status: optimal
options: {decay_rate: 0.0, v_max: null, n_vertices: 0}
P:
- [120.1859843, 61.85968705, 92.76071352, 26.37507072]
- [61.85968705, 63.51003135, 85.44196243, 27.83390478]
- [92.76071352, 85.44196243, 290.2782153, 42.52274986]
- [26.37507072, 27.83390478, 42.52274986, 12.4409374]
plant: preset paper
config: share/ipc_lmi/config/design.yaml (default)
rate_hz: 200.0
robust_ranges: {}
lqr_K: [10.0, 16.55742053, 64.56625368, 9.276071352]
lqr_max_relative_difference: 1.1901590823981667e-14
certificate:
  loop: continuous linear loop (no sampling, no delay)
  holds: true
  worst_lmi: (15) at nominal
  worst_relative_min_eigenvalue: -3.281957743509301e-16
  notes: [polished by Newton steps on the Riccati equation (the plain problem's exact optimum)]
sampled_loop_certificate: {loop: 'linear loop sampled at 200 Hz, zero-order hold, one sample of delay',
  gamma: 3.194050616636441, spectral_radius: 0.9941299410497546, peak_input_v: 6.634863636798481, input_bound_loop: continuous,
  continuous_bound_used_v: null, worst_relative_residual: -1.736012444908397e-09}
accuracy: 'K, gamma, P, the poles and lqr_K are given to 10 significant digits (the plain design is polished
  to the Riccati solution, 1e-12): the same on any machine. A constrained design (options) is the solver''s
  answer, checked: its K is accurate to about 1e-5 relative. Residuals, lqr_max_relative_difference and
  the sampled-loop figures are computed to round-off: their last digits differ between machines.'
region_of_attraction:
  states: [x, xdot, theta, thetadot, u_prev]
  P:
  - [1.746188533, 0.6740947429, 3.532376842, 0.351429713, -0.002858772372]
  - [0.6740947429, 1.170972687, 3.267165749, 0.6047755793, -0.006550985421]
  - [3.532376842, 3.267165749, 17.96799785, 1.846216041, -0.02143438038]
  - [0.351429713, 0.6047755793, 1.846216041, 0.3536935719, -0.004198958097]
  - [-0.002858772372, -0.006550985421, -0.02143438038, -0.004198958097, 0.0004637372027]
  level: 1.0
  theta_max: 0.4
  thetadot_max: 8.0
  x_max: 0.999
  tilt_from_rest: 0.235
  contraction_per_sample: 0.999737379
  saturation_H: [5.557652121, 9.205917364, 35.89073786, 5.156345256, -0.0003955500887]
  P_hold:
    states: [x, xdot, theta, thetadot, u_applied, u_pending]
    tau_0:
    - [1.790875903, 0.748167349, 3.821193137, 0.392923281, -0.002860365279, -0.006260313022]
    - [0.748167349, 1.293633671, 3.745471874, 0.6734927095, -0.006553622016, -0.010367026]
    - [3.821193137, 3.745471874, 19.8328489, 2.114150829, -0.02144466325, -0.04042334]
    - [0.392923281, 0.6734927095, 2.114150829, 0.3921846406, -0.004200435188, -0.00580752546]
    - [-0.002860365279, -0.006553622016, -0.02144466325, -0.004200435188, 0.0004636371269, 1.593346767e-07]
    - [-0.006260313022, -0.010367026, -0.04042334, -0.00580752546, 1.593346767e-07, 0.0008047888847]
    tau_T:
    - [1.777601095, 0.7054525758, 3.699049716, 0.3635797927, 0.0005678192867, -0.00609455403]
    - [0.7054525758, 1.202740261, 3.435199995, 0.6170963173, 0.0005727218166, -0.009815668187]
    - [3.699049716, 3.435199995, 18.86147257, 1.911348865, 0.003044369876, -0.03878466702]
    - [0.3635797927, 0.6170963173, 1.911348865, 0.3584920437, 0.0002214745804, -0.005461865772]
    - [0.0005678192867, 0.0005727218166, 0.003044369876, 0.0002214745804, 1.052962617e-05, -5.94203996e-05]
    - [-0.00609455403, -0.009815668187, -0.03878466702, -0.005461865772, -5.94203996e-05, 0.000802494214]
  limited_by: 'the slab of the polytopic model: theta <= 0.4, x <= 0.999'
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
    linear_certificate: {tilt_from_rest: 0.5247, model: 'linear (paper A, B) sampled loop', failures_on_nonlinear: 4555}
