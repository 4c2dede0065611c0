# Design to the paper's specification (`ros2 run ipc_lmi design --config config/design_spec.yaml`).
# The LMI (regional pole placement, |V| <= supply on an ellipsoid holding both test states,
# the gamma cost with Q, R below) is solved for every pole region of the search grid; each
# certified gain is run on the nonlinear pybullet robot (200 Hz, zero-order hold, one sample
# of delay, saturation at the supply) and measured against every line below. The gain file is
# written, and the exit status is 0, only when every line is met. See docs/maths.md section 7.
plant:
  preset: paper                  # design on the paper's A, B; verified on config/physical.yaml
q: [100.0, 1.0, 2000.0, 1.0]     # the gamma cost (as the paper's design)
r: 1.0
x0: [0.0, 0.0, 0.1, 0.0]         # unused by the spec design (its test states are below)
rate_hz: 200.0
spec:
  supply_voltage: 12.0           # V: peak applied |V| on every test case (<=)
  tilt_rad: 0.1                  # test case 1: recovery from rest at this tilt
  step_m: 0.1                    # test case 2: cart set-point step from rest
  duration_s: 10.0               # each verification run
  delay_samples: 1               # control periods of delay in the verified loop
  tilt_recovery:                 # the paper: settling < 5 s, overshoot < 10 deg, rise < 0.5 s
    settling_time_s: 5.0         # theta within the band until the end
    band_fraction: 0.02          # band: max(2 % of theta0, 1 mrad)
    peak_deg: 10.0               # overshoot: theta's peak on the other side of 0
    rise_time_s: 0.5             # theta from 0.9 theta0 to 0.1 theta0
  cart_step:
    settling_time_s: 5.0         # x within max(2 % of the step, 1 mm) of x_ref until the end
    band_fraction: 0.02
    peak_deg: 10.0               # the largest |theta| during the move
    rise_time_s: 0.5             # x from 10 % to 90 % of the step
  search:                        # pole regions tried: decay rate x damping sector, in a disk
    decay_rates: [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0]   # 1/s: Re(s) < -rate
    sector_degs: [45.0, 60.0, 75.0]                              # damping >= cos(angle)
    max_pole_magnitude: 60.0                                     # 1/s: |s| < this
