"""The ideal in-process fleet: straight flights at one speed, sampling the world model directly.

This is what makes the paper's 100-trial experiments cheap; it shares the mission loop with
the MAVLink and replay fleets.
"""

from __future__ import annotations

import numpy as np

from planner.engine.cuckoo import Targets
from planner.engine.geometry import FloatArray
from planner.fleets.base import FlightReport
from planner.fleets.path import straight_path_samples
from planner.world.plume import Plume
from planner.world.sensor import SensorModel


class SimFleet:
    """Robots that arrive exactly at their targets; a flight takes distance / speed seconds.

    Before the first flight the robots have no position: the first (deployment) flight places
    them where they are asked, in zero time, as the paper's initial distribution does, unless
    a ``launch`` point is given, from which they fly out.
    """

    def __init__(
        self,
        plume: Plume,
        sensor: SensorModel,
        speed: float,
        rng: np.random.Generator,
        launch: FloatArray | None = None,
    ) -> None:
        self.plume = plume
        self.sensor = sensor
        self.speed = speed
        self.rng = rng
        self.launch = None if launch is None else np.asarray(launch, dtype=float)
        self._ids: tuple[int, ...] = ()
        self._positions = np.empty((0, 2))
        self._path_rng = rng.spawn(1)[0]  # path readings draw apart: the nest readings' stream is unchanged

    @property
    def positions(self) -> dict[int, FloatArray]:
        return dict(zip(self._ids, self._positions, strict=True))

    def _origins(self, ids: tuple[int, ...], goal: FloatArray) -> FloatArray:
        if ids == self._ids:
            return self._positions
        known = self.positions
        fallback = goal if self.launch is None else np.broadcast_to(self.launch, goal.shape)
        return np.array([known.get(rid, fallback[k]) for k, rid in enumerate(ids)]).reshape(-1, 2)

    def fly_to(self, targets: Targets) -> FlightReport:
        goal = np.asarray(targets.positions, dtype=float)
        origin = self._origins(targets.robot_ids, goal)
        distances = np.sqrt(((goal - origin) ** 2).sum(axis=1))
        self._ids, self._positions = targets.robot_ids, goal
        readings = self.sensor.read(self.plume(goal), self.rng)
        elapsed = float(distances.max(initial=0.0)) / self.speed
        path = straight_path_samples(
            targets.robot_ids, origin, goal, self.plume, self.sensor, self._path_rng, self.speed / 4.0
        )
        return FlightReport(targets.robot_ids, goal, readings, distances, elapsed, path=path)

    def close(self) -> None:
        self._ids, self._positions = (), np.empty((0, 2))
