"""
The own vehicle's tracking error against its declared bound (docs/safety.md §6).

A vehicle that lags (velocity time constant τ_i) is at x_i = p_i − τ_i v_i from the lead
point p_i the filter holds: |x_i − p_i| = τ_i |v_i| must stay within the lag_i the rows
allow for. A tracked (MuJoCo) vehicle's error is |x_i − q_i| from its reference q_i.
"""

from __future__ import annotations

import numpy as np

TRACKING_SLACK = 0.05
"""/diagnostics WARNs when the vehicle's tracking error exceeds its bound by this share
(and 1e-6 plan units): measurement noise is not a vehicle leaving its declared behaviour."""


class TrackingWatch:
    """
    The own vehicle's tracking error |x_i − p_i| = τ_i |v_i| against its bound (§6, eq T).

    ``bound`` the lag_i the filter allows for [plan units]; ``tau`` τ_i [plan time]. A
    measurement beyond bound·(1 + TRACKING_SLACK) + 1e-6 counts as the vehicle leaving
    its declared behaviour (/diagnostics WARN).
    """

    def __init__(self, bound: float = 0.0, tau: float = 0.0) -> None:
        """Watch a vehicle of lag ``tau`` [plan time] held to ``bound`` [plan units]."""
        self.bound, self.tau = float(bound), float(tau)
        self.max_error = 0.0
        self.outside = 0

    def note(self, v: np.ndarray) -> None:
        """Take one velocity measurement v_i [plan units / plan time]: |x − p| = τ|v|."""
        self.note_error(self.tau * float(np.sqrt(v @ v)))

    def note_error(self, error: float) -> None:
        """Take one tracking error [plan units] (a tracked vehicle: |x − q|)."""
        self.max_error = max(self.max_error, error)
        if error > self.bound * (1.0 + TRACKING_SLACK) + 1e-6:
            self.outside += 1

    def values(self) -> dict[str, object]:
        """Return what /diagnostics shows of the vehicle (plan units)."""
        return {'vehicle.tracking_error': self.max_error, 'vehicle.tracking_bound': self.bound,
                'vehicle.outside_bound': self.outside}
