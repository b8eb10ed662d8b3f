"""A controller of your own, flown by ``controller-plugin.toml``.

Holds the attitude of the first estimate with a PD law on the quaternion error, detumbles on
the gyro before that, and lets the loop allocate the torque to the wheels. Gains are options.
"""

import numpy as np

from citlalli.messages import TorqueCommand
from citlalli.rotations import quat_conj, quat_multiply


class HoldController:
    def __init__(self, context, bandwidth_rad_s: float = 0.1, damping: float = 1.0):
        J = np.asarray(context.inertia_b)
        self.Kp, self.Kd = bandwidth_rad_s**2 * J, 2 * damping * bandwidth_rad_s * J
        self.q_hold = None

    def command(self, t, estimate, w_meas_b, wheel_momentum_n_m_s) -> TorqueCommand:
        if not estimate.initialized:  # no attitude yet: damp the rate
            return TorqueCommand(t, -self.Kd @ np.asarray(w_meas_b))
        if self.q_hold is None:
            self.q_hold = estimate.q_ib.copy()
        dq = quat_multiply(quat_conj(self.q_hold), estimate.q_ib)  # body-frame error
        dq = dq if dq[0] >= 0 else -dq
        w = estimate.rate_b(w_meas_b)
        tau = -2.0 * self.Kp @ dq[1:] - self.Kd @ w
        return TorqueCommand(t, tau, q_ref_ib=self.q_hold)
