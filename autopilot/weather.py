"""The rudder order's weather adjustment: a dead band scheduled on the order's estimated noise, between
the track controller (SMC, LOS + PID or ILOS + PID alike) and the steering gear. Pure: no I/O, no clock.

Commercial track pilots (IEC 62065 type-approved) have a "weather" or sea-state setting that widens a
rudder dead band in a seaway, so the gear does not answer every wave and every sensor flicker
(pypilot's "rudder wear" concern); `RudderWeather` sets that width itself, from what the order does:

- the order's high-frequency part is the controller's order minus its first-order low-pass of time
  constant `hf_tau_s` (20 s: the ship's own response, a course change, passes; noise and wave-frequency
  motion, periods of seconds, do not);
- its mean square is averaged over `avg_tau_s` (120 s), and only while the ship runs straight (the
  estimated yaw rate below `straight_rate_degps`, the bench's settling threshold): a turn's order is
  signal, not noise;
- the dead band's half-width is `sigmas` (the NavigationConfig field `weather_deadband_sigmas`) times
  that RMS, at most `max_deg` (`weather_deadband_max_deg`): the order handed on is held until the
  controller's order leaves the band about it, then it takes the controller's order. An order at
  the rudder limit always passes (a hard-over is never held back).

The controller's own state is untouched (its increment, integral and layers run on as without the
band): what changes is only how often the gear moves. With ideal sensors in calm water the order's
high-frequency part is ~0 and so is the band; the autopilot runs it only when the `[navigation]`
table declares sensor noise (`NavigationConfig.declared`), so undeclared runs are unchanged to the
bit (docs/control.md, "Rudder weather adjustment").
"""

from __future__ import annotations

import math


class RudderWeather:
    """Controller order -> the order handed to the gear (rad), with the scheduled dead band above."""

    def __init__(self, sigmas: float, max_deg: float, rudder_limit_rad: float, hf_tau_s: float = 20.0,
                 avg_tau_s: float = 120.0, straight_rate_degps: float = 0.1):
        self.sigmas = float(sigmas)
        self.max_rad = math.radians(max_deg)
        self.rudder_limit = float(rudder_limit_rad)
        self.hf_tau_s = hf_tau_s
        self.avg_tau_s = avg_tau_s
        self.straight_rate = math.radians(straight_rate_degps)
        self.reset()

    def reset(self) -> None:
        """Forget the held order (a mode change: the next order passes); the noise estimate stays."""
        self._held = None
        if not hasattr(self, "_ms"):
            self._lf = None
            self._ms = 0.0

    def noise_rms_rad(self) -> float:
        """The estimated RMS of the order's high-frequency part (rad)."""
        return math.sqrt(self._ms)

    def width_rad(self) -> float:
        """The dead band's half-width in force (rad)."""
        return min(self.max_rad, self.sigmas * math.sqrt(self._ms))

    def step(self, order_rad: float, dt: float, yaw_rate_radps: float) -> float:
        if self._lf is None:
            self._lf = order_rad
        self._lf += dt / (self.hf_tau_s + dt) * (order_rad - self._lf)
        if abs(yaw_rate_radps) < self.straight_rate:
            dev = order_rad - self._lf
            self._ms += dt / (self.avg_tau_s + dt) * (dev * dev - self._ms)
        if (self._held is None or abs(order_rad - self._held) > self.width_rad()
                or abs(order_rad) >= self.rudder_limit - 1e-12):
            self._held = order_rad
        return self._held
