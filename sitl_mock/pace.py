"""How fast the mock runs: the speed-up governor fed by ground-station round trips.

Pure: no sockets, no clocks. The fleet feeds it each TIMESYNC round trip a ground station answered
(in simulated seconds) and sets its clock's speed-up to what it returns. A ground station that
reads slower than the mock sends falls behind: its socket buffer fills, the answers to TIMESYNC
come back later and later, and the governor lowers the speed-up until the round trips are short
again; when they have all been well under the bound for a while it raises the speed-up back
toward the requested one.

It watches the late answers, not the typical one: a ground station that thinks for 20 ms of wall
time between one generation's readings and the next targets answers the requests that came in
meanwhile 20 ms late, and at speed-up 50 that is a second of the vehicles' time hovering. A
median never sees such a spell (most answers come back at once), so the mission's time on the
vehicles' clock grew with the speed-up; the second-latest answer of the recent ones does.
"""

from __future__ import annotations

from collections import deque


class Governor:
    """The speed-up a fleet should run at, from the recent TIMESYNC round trips.

    Only round trips of requests sent after the last change count (those in flight measure the old
    speed-up). Down: as soon as two of the last ``window`` round trips are over ``high_s`` (two, so
    one answer held back by a reordering link is not taken for the ground station), the speed-up
    is multiplied by ``high_s`` / the second-longest, at most ``down`` and at least ``deep`` (a mock
    asked for 200x beside a starved ground station comes down in a few decisions, not in minutes
    of the vehicles' time and battery), never below ``floor`` (1, or the requested speed-up if that
    is lower). Up: by ``up``, never above the requested speed-up, once ``quiet_s`` of simulated time
    has passed since the last change with at least ``min_samples`` round trips all under
    ``low_s``. One step up cannot cross the band (``up`` is smaller than ``high_s / low_s``), so a
    ground station with a steady latency does not make it oscillate.
    """

    def __init__(
        self,
        requested: float,
        high_s: float = 0.25,
        low_s: float = 0.1,
        down: float = 0.8,
        up: float = 1.25,
        deep: float = 0.25,
        window: int = 20,
        min_samples: int = 8,
        quiet_s: float = 10.0,
    ) -> None:
        if not requested > 0:
            raise ValueError(f"speed-up must be above 0, got {requested}")
        if not 0 < low_s < high_s or not 0 < down < 1 < up or up >= high_s / low_s:
            raise ValueError("need 0 < low_s < high_s, 0 < down < 1 < up < high_s / low_s")
        if not 2 <= min_samples <= window:
            raise ValueError("need 2 <= min_samples <= window")
        if not 0 < deep <= down:
            raise ValueError("need 0 < deep <= down")
        if not quiet_s >= 0:
            raise ValueError("need quiet_s >= 0")
        self.requested = requested
        self.speedup = requested
        self.floor = min(1.0, requested)
        self.high_s, self.low_s, self.down, self.up, self.deep = high_s, low_s, down, up, deep
        self.min_samples, self.quiet_s = min_samples, quiet_s
        self._samples: deque[float] = deque(maxlen=window)
        self._since: float | None = None
        """Simulated time of the last change (None: none yet; the first request counts from then)."""
        self.changes = 0

    def add(self, sent_s: float, received_s: float) -> float:
        """One round trip: a request sent at ``sent_s`` answered at ``received_s`` (simulated s)."""
        if received_s < sent_s or (self._since is not None and sent_s < self._since):
            return self.speedup
        if self._since is None:
            self._since = sent_s
        self._samples.append(received_s - sent_s)
        late = self.second_longest_s
        if late is not None and late > self.high_s and self.speedup > self.floor:
            factor = min(self.down, max(self.deep, self.high_s / late))
            return self._change(max(self.floor, self.speedup * factor), received_s)
        if (
            self.speedup < self.requested
            and len(self._samples) >= self.min_samples
            and received_s - self._since >= self.quiet_s
            and max(self._samples) < self.low_s
        ):
            return self._change(min(self.requested, self.speedup * self.up), received_s)
        return self.speedup

    def _change(self, speedup: float, now_s: float) -> float:
        self.speedup = speedup
        self.changes += 1
        self._samples.clear()
        self._since = now_s
        return speedup

    @property
    def second_longest_s(self) -> float | None:
        """The second-longest round trip counted since the last change (None with fewer than two)."""
        if len(self._samples) < 2:
            return None
        return sorted(self._samples)[-2]
