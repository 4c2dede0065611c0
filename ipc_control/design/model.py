"""
Linearised cart-pendulum model of the paper (eqs. 1-3, 11): physical parameters to (A, B).

State ``x = [x, xdot, theta, thetadot]``, input ``u = V`` (volts). ``theta = 0`` is upright and
positive theta tilts the top of the rod toward +x, so a positive cart acceleration gives a
negative ``thetaddot``. The motor force is ``F = alpha V - beta xdot`` (eq. 3).
"""
from __future__ import annotations

from ipc_lmi.physical import PhysicalParams
import numpy as np

# The paper's numeric model (eq. 11 with the values of Section IV): the ground truth.
PAPER_A = np.array([
    [0.0, 1.0, 0.0, 0.0],
    [0.0, -15.14, -3.04, 0.0],
    [0.0, 0.0, 0.0, 1.0],
    [0.0, 37.23, 31.61, 0.0],
])
PAPER_B = np.array([[0.0], [3.39], [0.0], [-8.33]])
PAPER_Q = np.diag([100.0, 1.0, 2000.0, 1.0])
PAPER_R = np.array([[1.0]])
PAPER_K = np.array([9.9998, 16.5573, 64.5656, 9.2759])


def linearise(params: PhysicalParams) -> tuple[np.ndarray, np.ndarray]:
    """Return (A, B) of the model linearised about upright (design notes, section 4)."""
    m, l, big_m = params.rod_mass, params.rod_half_length, params.cart_mass
    alpha, beta, g = params.motor_alpha, params.motor_beta, params.gravity
    j = params.rod_inertia_about_pivot
    d = j * (big_m + m) - (m * l) ** 2
    a = np.zeros((4, 4))
    a[0, 1] = 1.0
    a[2, 3] = 1.0
    a[1, 1] = -beta * j / d
    a[1, 2] = -(m * l) ** 2 * g / d
    a[3, 1] = beta * m * l / d
    a[3, 2] = m * g * l * (big_m + m) / d
    b = np.zeros((4, 1))
    b[1, 0] = alpha * j / d
    b[3, 0] = -alpha * m * l / d
    return a, b
