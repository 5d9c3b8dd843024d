"""The force before a sensor's first-order low-pass filter, from its filtered readings.

A robot game's force limit is a guarded move (:mod:`jenga_core.robot.game`): the sample stops at
the first reading above ``PushConfig.force_limit``. The filtered reading lags a stuck block's
climbing force by the filter's time constant, so the limit trips on the force with that lag undone
(:class:`LagCompensated`), the filter's cut-off from the driver
(:class:`~jenga_core.robot.interface.FilteredForceSensor`) or ``RobotGameConfig.force_filter_cutoff``.
"""

from __future__ import annotations

import numpy as np


class LagCompensated:
    """The force before a first-order low-pass filter, estimated from its filtered readings.

    The filter obeys ``tau dy/dt + y = x`` (``tau = 1 / (2 pi cutoff)``: the reading ``y`` follows the
    force ``x`` with a lag of ``tau`` while it climbs at a steady rate), so each reading ``y_k`` at
    time ``t_k`` gives ``x_k = y_k + tau (y_k - y_{k-1}) / (t_k - t_{k-1})``. It undoes the lag and
    amplifies the reading's own noise by about ``tau / (t_k - t_{k-1})`` times its step-to-step change
    (measured on the emulated rig, 5 Hz, readings 2 ms apart: the sensor's white noise again, 0.05 N a
    component). ``cutoff`` 0: no filter, the readings are the force. Forces (3,) newtons, any frame.
    """

    def __init__(self, cutoff: float) -> None:
        if not (np.isfinite(cutoff) and cutoff >= 0):
            raise ValueError(f"the force filter's cut-off must be >= 0 Hz, got {cutoff}")
        self.tau = 0.0 if cutoff == 0 else 1.0 / (2.0 * np.pi * cutoff)
        self._last: tuple[np.ndarray, float] | None = None
        self._estimate = np.zeros(3)

    def start(self, force: np.ndarray, t: float) -> np.ndarray:
        """Begin from the reading ``force`` at ``t`` seconds (taken as steady: the estimate is the
        reading); returns the estimate."""
        self._last = (np.asarray(force, dtype=float).copy(), float(t))
        self._estimate = self._last[0].copy()
        return self._estimate.copy()

    def update(self, force: np.ndarray, t: float) -> np.ndarray:
        """The estimate (3,) after the reading ``force`` at ``t``; a reading no later than the last
        (the same sample read again) leaves it as it was. Without :meth:`start`, this starts."""
        y = np.asarray(force, dtype=float)
        if self._last is None:
            return self.start(y, t)
        last, t_last = self._last
        if t <= t_last:
            return self._estimate.copy()
        self._estimate = y + self.tau * (y - last) / (t - t_last)
        self._last = (y.copy(), float(t))
        return self._estimate.copy()
