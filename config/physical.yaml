# Physical parameters of the robot (SI units). They reproduce the paper's numeric A and B to
# within 0.04% per entry (design notes, section 4). The model module linearises them and the
# simulator builds its URDF from the same file, so no number is typed twice.
gravity: 9.81          # g, m/s^2
cart_mass: 0.4991      # M, kg: cart body with its wheels
rod_mass: 0.23         # m, kg: uniform pendulum rod
rod_half_length: 0.305 # l, m: pivot to the rod's centre of mass (rod length 0.610 m)
motor_alpha: 1.8862    # alpha, N/V: force per volt of eq. (3)
motor_beta: 8.4271     # beta, N s/m: back-EMF and viscous force per m/s of eq. (3)
