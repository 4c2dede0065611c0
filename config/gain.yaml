# State-feedback gain u = K x, state [x, xdot, theta, thetadot] (m, m/s, rad, rad/s),
# u in volts. Written by `ros2 run ipc_lmi design`; read by the controller.
# eigenvalues are [real, imaginary] pairs of A + B K.
K: [9.99999999999969, 16.557420531366454, 64.56625368188944, 9.276071351522722]
state: [x, xdot, theta, thetadot]
gamma: 2.902782153134235
Q:
- [100.0, 0.0, 0.0, 0.0]
- [0.0, 1.0, 0.0, 0.0]
- [0.0, 0.0, 2000.0, 0.0]
- [0.0, 0.0, 0.0, 1.0]
R:
- [1.0]
x0: [0.0, 0.0, 0.1, 0.0]
eigenvalues:
- [-16.970247647907975, 10.097877508912262]
- [-16.970247647907975, -10.097877508912262]
- [-1.169761730518029, 0.8545276780311111]
- [-1.169761730518029, -0.8545276780311111]
sampled_spectral_radius: 0.9941299410497548
solver: CLARABEL
status: optimal
solve_time_s: 0.00687234800011538
options: {decay_rate: 0.0, v_max: null, n_vertices: 0}
P:
- [120.18598433659061, 61.859687048420525, 92.76071351522766, 26.375070719585292]
- [61.859687048420525, 63.510031354170025, 85.44196243239989, 27.833904780552565]
- [92.76071351522766, 85.44196243239989, 290.27821531342346, 42.52274985927073]
- [26.375070719585292, 27.833904780552565, 42.52274985927073, 12.440937401872262]
plant: preset paper
config: share/ipc_lmi/config/design.yaml (default)
rate_hz: 200.0
robust_ranges: {}
lqr_K: [10.000000000000208, 16.557420531366734, 64.5662536818897, 9.27607135152287]
lqr_max_relative_difference: 5.186961971048623e-14
certificate:
  loop: continuous linear loop (no sampling, no delay)
  holds: true
  worst_lmi: (15) at nominal
  worst_relative_min_eigenvalue: -3.822899111027851e-16
  notes: [polished by Newton steps on the Riccati equation (the plain problem's exact optimum)]
created: '2026-12-14T23:54:02+00:00'
