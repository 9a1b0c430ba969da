"""Constant-velocity Kalman filter on the elbow angle (optional smoothing of the tracker output)."""
from __future__ import annotations

import math

import numpy as np


class AngleKalman:
    """Constant-velocity Kalman filter on a scalar angle (deg).

    State ``[angle_deg, rate_deg_s]``; the process noise is white angular acceleration with
    standard deviation ``accel_std_deg_s2``; the measurement noise is ``meas_std_deg``
    divided by ``sqrt(confidence)`` so low-confidence frames move the estimate less.

    Parameters
    ----------
    accel_std_deg_s2 : float
        Standard deviation of the angular acceleration (deg/s^2). Larger = follows faster.
    meas_std_deg : float
        Standard deviation of one angle measurement at confidence 1 (deg).
    max_gap_s : float
        After a gap longer than this with no measurement the filter restarts from the next
        measurement instead of extrapolating.
    lo, hi : float
        The filtered angle is clipped to ``[lo, hi]`` (the interior elbow angle range).
    """

    def __init__(self, accel_std_deg_s2: float = 3000.0, meas_std_deg: float = 0.3,
                 max_gap_s: float = 0.5, lo: float = 0.0, hi: float = 180.0) -> None:
        self.q = float(accel_std_deg_s2) ** 2
        self.r = float(meas_std_deg) ** 2
        self.max_gap_s = float(max_gap_s)
        self.lo, self.hi = lo, hi
        self.reset()

    def reset(self) -> None:
        """Forget the state."""
        self.x = np.zeros(2)
        self.P = np.eye(2)
        self.t: float | None = None

    @property
    def initialised(self) -> bool:
        """True once the filter holds a state."""
        return self.t is not None

    def _predict(self, dt: float) -> None:
        F = np.array([[1.0, dt], [0.0, 1.0]])
        G = np.array([0.5 * dt * dt, dt])
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + self.q * np.outer(G, G)

    def update(self, t_s: float, angle_deg: float, confidence: float = 1.0) -> float:
        """Fuse one measurement taken at time ``t_s`` (s); return the filtered angle (deg).

        A NaN measurement (target lost) returns NaN and keeps the state for the next frame
        (up to ``max_gap_s``).
        """
        if not math.isfinite(angle_deg):
            return math.nan
        c = min(1.0, max(1e-3, float(confidence)))
        if self.t is None or t_s - self.t > self.max_gap_s or t_s < self.t:
            self.x = np.array([float(angle_deg), 0.0])
            self.P = np.diag([self.r / c, 1e4])
            self.t = t_s
            return float(np.clip(self.x[0], self.lo, self.hi))
        self._predict(t_s - self.t)
        self.t = t_s
        R = self.r / c
        S = self.P[0, 0] + R
        K = self.P[:, 0] / S
        y = float(angle_deg) - self.x[0]
        self.x = self.x + K * y
        self.P = self.P - np.outer(K, self.P[0, :])
        return float(np.clip(self.x[0], self.lo, self.hi))
