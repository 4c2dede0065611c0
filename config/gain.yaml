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
