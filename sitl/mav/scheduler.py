"""Stream rates in simulated time: which messages are due this period.

Rates start at protocol.DEFAULT_STREAM_RATES_HZ and change with SET_MESSAGE_INTERVAL, one message
at a time (REQUEST_DATA_STREAM is ignored, as PX4 ignores it: sitl/mav/services.py). A message is
due when its next due time has come; after a long gap it resynchronises instead of sending a burst.
"""

from __future__ import annotations

import math

from sitl.mav import protocol

class StreamScheduler:
    """Per message: a rate in Hz (0 = off) and the next simulated time it is due."""

    def __init__(self, rates_hz: dict[str, float] | None = None, phase_s: float = 0.0):
        """phase_s: simulated time (s) at which every message is first due (a fleet spreads its
        vehicles' streams over the periods so that not all are due in the same one)."""
        self.defaults = dict(protocol.DEFAULT_STREAM_RATES_HZ if rates_hz is None else rates_hz)
        self.rates_hz = dict(self.defaults)
        self.next_due = {name: phase_s for name in self.rates_hz}
        self._earliest = 0.0
        """No message is due before this simulated time (s): most periods end at this test."""
        self._active: list[tuple[str, float]] = []
        """(name, interval s) of every message whose rate is not 0, in rates_hz's order."""
        self._activate()

    def _activate(self) -> None:
        self._active = [(name, 1.0 / rate) for name, rate in self.rates_hz.items() if rate > 0.0]
        self._earliest = 0.0  # looked at again at the next period

    @property
    def next_due_s(self) -> float:
        """No message is due before this simulated time (s) unless a rate changes."""
        return self._earliest

    def due(self, t: float) -> list[str]:
        """The messages to send at simulated time t (s), advancing their due times."""
        now = t + 1e-9
        if now < self._earliest:
            return []
        out = []
        next_due = self.next_due
        earliest = math.inf
        for name, interval in self._active:
            due_s = next_due[name]
            if now >= due_s:
                out.append(name)
                nxt = due_s + interval
                due_s = next_due[name] = nxt if nxt > t - interval else t + interval
            if due_s < earliest:
                earliest = due_s
        self._earliest = earliest
        return out

    def set_rate(self, name: str, rate_hz: float) -> None:
        self.rates_hz[name] = max(0.0, rate_hz)
        self._activate()

    def reset(self, name: str) -> None:
        self.set_rate(name, self.defaults[name])
