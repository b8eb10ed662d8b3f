"""An estimator of your own, flown by ``estimator-plugin.toml``.

The simplest honest one: each star-tracker attitude is taken as it is (with its covariance);
between them the gyro propagates it, its bias taken as the datasheet's turn-on value (zero)
and the covariance grown by the angle random walk and the bias uncertainty. No bias is
estimated, so the knowledge error is the gyro's drift between frames: compare with the MEKF.
"""

import math

import numpy as np

from citlalli.messages import AttitudeEstimate
from citlalli.rotations import quat_exp, quat_multiply, quat_normalize


class GyroResetEstimator:
    def __init__(self, context):
        g = context.gyro
        self.arw2 = g.arw_rad_per_rt_s**2
        self.bias2 = (max(g.turn_on_bias_deg_per_h, 1e-3) * math.pi / 180 / 3600) ** 2
        self.t, self.q, self.P, self.since = 0.0, np.array([1.0, 0, 0, 0]), np.eye(3), 0.0
        self.ok = False

    def propagate(self, w_meas_b, dt):
        self.t += dt
        if self.ok:
            self.q = quat_normalize(quat_multiply(self.q, quat_exp(np.asarray(w_meas_b) * dt)))
            grown = (self.since + dt) ** 2 - self.since**2  # bias error grows the angle linearly
            self.P = self.P + np.eye(3) * (self.arw2 * dt + self.bias2 * grown)
            self.since += dt

    def update_attitude(self, q_meas_ib, R_b):
        self.q, self.P, self.since, self.ok = np.asarray(q_meas_ib, float), R_b.copy(), 0.0, True

    def estimate(self):
        return AttitudeEstimate(self.t, self.ok, self.q.copy(), np.zeros(3), self.P.copy())

    def snapshot(self):
        return (self.t, self.q.copy(), self.P.copy(), self.since, self.ok)

    def restore(self, state):
        self.t, q, P, self.since, self.ok = state
        self.q, self.P = q.copy(), P.copy()
