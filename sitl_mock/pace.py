"""How fast the mock runs: the speed-up governor fed by ground-station round trips.

Pure: no sockets, no clocks. The fleet feeds it each TIMESYNC round trip a ground station answered
(in simulated seconds) and sets its clock's speed-up to what it returns. A ground station that
reads slower than the mock sends falls behind: its socket buffer fills, the answers to TIMESYNC
come back later and later, and the governor lowers the speed-up until the round trips are short
again; when they are well under the bound it raises the speed-up back toward the requested one.
"""

from __future__ import annotations

import statistics
from collections import deque


class Governor:
    """The speed-up a fleet should run at, from the recent TIMESYNC round trips.

    Only round trips of requests sent after the last change count (those in flight measure the old
    speed-up); a decision needs ``min_samples`` of them and looks at the median of the last
    ``window``. Above ``high_s`` the speed-up is multiplied by ``high_s / median`` (at most
    ``down``, at least ``deep``: a mock asked for 200x beside a starved ground station comes down
    in a few decisions, not in minutes of the vehicles' time and battery; never below ``floor``,
    1 or the requested speed-up if that is lower); under ``low_s`` by ``up`` (never above the
    requested one). Between the two bounds nothing changes: one step either way cannot cross the
    band (``up`` is smaller than ``high_s / low_s``), so a steady ground station does not make it
    oscillate.
    """

    def __init__(
        self,
        requested: float,
        high_s: float = 0.25,
        low_s: float = 0.1,
        down: float = 0.8,
        up: float = 1.1,
        deep: float = 0.25,
        window: int = 10,
        min_samples: int = 5,
    ) -> None:
        if not requested > 0:
            raise ValueError(f"speed-up must be above 0, got {requested}")
        if not 0 < low_s < high_s or not 0 < down < 1 < up or up >= high_s / low_s:
            raise ValueError("need 0 < low_s < high_s, 0 < down < 1 < up < high_s / low_s")
        if not 1 <= min_samples <= window:
            raise ValueError("need 1 <= min_samples <= window")
        self.requested = requested
        self.speedup = requested
        self.floor = min(1.0, requested)
        self.high_s, self.low_s, self.down, self.up = high_s, low_s, down, up
        if not 0 < deep <= down:
            raise ValueError("need 0 < deep <= down")
        self.deep = deep
        self.min_samples = min_samples
        self._samples: deque[float] = deque(maxlen=window)
        self._since = -float("inf")
        self.changes = 0

    def add(self, sent_s: float, received_s: float) -> float:
        """One round trip: a request sent at ``sent_s`` answered at ``received_s`` (simulated s)."""
        if sent_s < self._since or received_s < sent_s:
            return self.speedup
        self._samples.append(received_s - sent_s)
        if len(self._samples) < self.min_samples:
            return self.speedup
        median = statistics.median(self._samples)
        if median > self.high_s and self.speedup > self.floor:
            factor = min(self.down, max(self.deep, self.high_s / median))
            new = max(self.floor, self.speedup * factor)
        elif median < self.low_s and self.speedup < self.requested:
            new = min(self.requested, self.speedup * self.up)
        else:
            return self.speedup
        self.speedup = new
        self.changes += 1
        self._samples.clear()
        self._since = received_s
        return new

    @property
    def median_s(self) -> float | None:
        """Median of the round trips counted since the last change (None without any)."""
        return statistics.median(self._samples) if self._samples else None
