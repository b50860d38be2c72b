"""The vehicles' clocks: the only clock the ground station measures a vehicle's durations on.

Each vehicle reports its own time (``time_boot_ms``); a wait for one vehicle (a resend, its arrival,
its dwell) is measured on that vehicle's reported time, so it holds whatever speed a simulator runs
at, however late the ground station reads. Silence, and the budgets of waits for many vehicles,
are measured on the *fleet clock*: how far the vehicles' own clocks have moved since a mark. Each
vehicle's progress is counted separately (no offsets between vehicles to estimate, a reboot adds
nothing), and of those the second largest is taken once three or more count, so a single vehicle
with a wild clock cannot move it. Nothing here reads a clock or extrapolates at an estimated rate:
the fleet clock moves only when vehicles report time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

REBOOT_S = 1.0
"""A vehicle's time going back by more than this is a reboot: its progress carries on from there."""
MAX_STEP_S = 2.0
"""A vehicle's time moving more than this between two of its reports counts as this much: frames
were lost on the way (a ground station held up while its full sockets dropped them, a link dropping
a burst). Its telemetry reports time several times a second, so this never bites a flowing link;
without it the first vehicles read after a ground station stall leapt the fleet clock by minutes
and every vehicle not yet read was "silent" for that long."""

Mark = np.ndarray
"""Every vehicle's progress at one moment, to measure from (``FleetClock.mark``)."""


class FleetClock:
    def __init__(self, sysids: Sequence[int]) -> None:
        self._index = {s: k for k, s in enumerate(sysids)}
        self._progress = np.zeros(len(sysids))
        """Seconds each vehicle's own clock has moved since first heard (reboots skipped)."""
        self._latest: list[float | None] = [None] * len(sysids)
        self._columns_of: tuple[int, ...] | None = None
        self._columns: list[int] = []
        self._start = self.mark()
        self._start_wall: float | None = None
        self._last_wall: float | None = None

    def report(self, sysid: int, time_s: float, wall_s: float) -> None:
        """Vehicle ``sysid`` says its clock reads ``time_s`` (received at wall time ``wall_s``)."""
        k = self._index.get(sysid)
        if k is None or not math.isfinite(time_s):
            return
        latest = self._latest[k]
        if latest is None or time_s < latest - REBOOT_S:
            self._latest[k] = time_s
            if self._start_wall is None:
                self._start_wall = wall_s
        elif time_s > latest:
            self._progress[k] += min(time_s - latest, MAX_STEP_S)
            self._latest[k] = time_s
            self._last_wall = wall_s

    def mark(self) -> Mark:
        return self._progress.copy()

    def columns(self, among: Iterable[int]) -> list[int]:
        """The columns of ``among`` (the last answer kept: each poll asks for the same vehicles)."""
        key = tuple(among)
        if key != self._columns_of:
            self._columns = [self._index[s] for s in key if s in self._index]
            self._columns_of = key
        return self._columns

    def since(self, mark: Mark, among: Iterable[int]) -> float:
        """How far the clocks of ``among`` moved since ``mark``: the second largest of their moves
        with three or more of them, else the largest; 0 with none."""
        return float(_robust_max((self._progress - mark)[None, self.columns(among)])[0])

    def table(self) -> MarkTable:
        """One mark per vehicle (when each was last heard from, say), all measured at once."""
        return MarkTable(self)

    def elapsed(self, among: Iterable[int]) -> float:
        """The fleet clock since the first vehicle was heard."""
        return self.since(self._start, among)

    def achieved_speedup(self, among: Iterable[int]) -> float | None:
        """Fleet-clock seconds per wall second since the first vehicle was heard (None before)."""
        if self._start_wall is None or self._last_wall is None or self._last_wall <= self._start_wall:
            return None
        return self.elapsed(among) / (self._last_wall - self._start_wall)


class MarkTable:
    """A mark per vehicle: how far the fleet clock moved since each vehicle's own mark, vectorised
    (the watchdog asks it for every vehicle after every read of the links).

    The vehicles noted together share one mark, so it is kept once: a poll measures the marks still
    in use (a few dozen: the polls of the last heartbeat interval) rather than one per vehicle."""

    def __init__(self, clock: FleetClock) -> None:
        self.clock = clock
        n = len(clock._index)
        self._marks: dict[int, np.ndarray] = {}
        """The fleet's progress at each note still some vehicle's mark, by the note's number."""
        self._mark_of = np.full(n, -1)
        """The number of each vehicle's mark (-1: never noted)."""
        self._notes = 0
        self.noted = np.zeros(n, dtype=bool)

    def note(self, sysids: Iterable[int]) -> None:
        index = self.clock._index
        rows = [index[s] for s in sysids if s in index]
        if not rows:
            return
        self._marks[self._notes] = self.clock._progress.copy()
        self._mark_of[rows] = self._notes
        self._notes += 1
        self.noted[rows] = True

    def moved(self, among: Iterable[int]) -> dict[int, float]:
        """For every noted vehicle, how far the clocks of ``among`` moved since its mark."""
        moved = self.moved_array(among)
        sysids = list(self.clock._index)
        noted = np.flatnonzero(self.noted).tolist()
        return {sysids[k]: v for k, v in zip(noted, moved[noted].tolist(), strict=True)}

    def moved_array(self, among: Iterable[int]) -> np.ndarray:
        """``moved`` as an array in the clock's order of vehicles (0 for those never noted)."""
        out = np.zeros(len(self.noted))
        noted = np.flatnonzero(self.noted)
        if noted.size == 0:
            return out
        used, which = np.unique(self._mark_of[noted], return_inverse=True)
        live = used.tolist()
        if len(self._marks) > len(live):
            self._marks = {k: self._marks[k] for k in live}
        marks = np.stack([self._marks[k] for k in live])
        per_mark = _robust_max((self.clock._progress[None, :] - marks)[:, self.clock.columns(among)])
        out[noted] = per_mark[which]
        return out


def _robust_max(moves: np.ndarray) -> np.ndarray:
    """Per row, the second largest entry with three or more columns, else the largest (0 with none)."""
    count = moves.shape[1]
    if count == 0:
        return np.zeros(moves.shape[0])
    if count < 3:
        return moves.max(axis=1)
    return np.partition(moves, count - 2, axis=1)[:, count - 2]
