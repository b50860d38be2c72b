"""A fleet that flies nothing: it answers each generation with what a flight log says came back.

Behind the same ``Fleet`` interface and run by the same ``run_mission`` loop as the vehicles, so
``planner replay --verify`` checks the engine and the loop exactly as they flew. Each ``fly_to``
first checks that the engine asked for what it asked for in the log, bit for bit.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.engine.cuckoo import Targets
from planner.fleets.base import FlightReport, PathSamples
from planner.log.records import GenerationRecord


@dataclass(frozen=True)
class Divergence:
    """The first place where the re-run engine and the log disagree."""

    generation: int
    vehicle: int | None
    what: str
    logged: object
    replayed: object

    def __str__(self) -> str:
        who = "" if self.vehicle is None else f", vehicle {self.vehicle}"
        return (
            f"generation {self.generation}{who}: {self.what}: logged {self.logged}, replayed {self.replayed}"
        )


class Diverged(Exception):
    def __init__(self, divergence: Divergence) -> None:
        super().__init__(str(divergence))
        self.divergence = divergence


class LogExhausted(Exception):
    """The engine asked for a generation the log does not have (it ended early or the run goes on)."""


def path_samples(path: dict) -> PathSamples:
    """The logged readings along the flights, as the flying fleet reported them."""
    xy = path["positions"]
    positions = np.fromiter(itertools.chain.from_iterable(xy), dtype=float, count=2 * len(xy)).reshape(-1, 2)
    readings = np.fromiter(path["readings"], dtype=float, count=len(path["readings"]))
    return PathSamples(tuple(map(int, path["robot_ids"])), positions, readings)


class ReplayFleet:
    def __init__(self, generations: Sequence[GenerationRecord]) -> None:
        self.generations = generations
        """Read one at a time, in order: a ``GenerationLog`` decodes each from the file only then."""
        self.flown = 0

    def fly_to(self, targets: Targets) -> FlightReport:
        if self.flown >= len(self.generations):
            raise LogExhausted(f"the log has no generation {targets.generation}")
        rec = self.generations[self.flown]
        check_targets(rec, targets)
        self.flown += 1
        n = len(rec.reported_ids)
        return FlightReport(
            rec.reported_ids,
            np.array(rec.positions, dtype=float).reshape(n, 2),
            np.array(rec.readings, dtype=float),
            np.array(rec.distances, dtype=float),
            rec.elapsed_s,
            rec.rejoined,
            None if rec.path is None else path_samples(rec.path),
            dropped=rec.dropped,
        )

    def close(self) -> None:
        """Nothing to bring home."""


def check_targets(rec: GenerationRecord, targets: Targets) -> None:
    """Raise ``Diverged`` at the first vehicle whose target differs from the logged one (exact floats)."""
    if targets.generation != rec.generation:
        raise Diverged(
            Divergence(targets.generation, None, "generation number", rec.generation, targets.generation)
        )
    replayed_ids = tuple(int(i) for i in targets.robot_ids)
    positions = np.asarray(targets.positions, dtype=float)
    for k, logged_id in enumerate(rec.robot_ids):
        if k >= len(replayed_ids) or replayed_ids[k] != logged_id:
            got = replayed_ids[k] if k < len(replayed_ids) else None
            raise Diverged(Divergence(rec.generation, logged_id, "robot given a target", logged_id, got))
        logged = rec.targets[k]
        got_xy = (float(positions[k, 0]), float(positions[k, 1]))
        if got_xy != logged:
            raise Diverged(Divergence(rec.generation, logged_id, "target", _xy(logged), _xy(got_xy)))
    if len(replayed_ids) > len(rec.robot_ids):
        extra = replayed_ids[len(rec.robot_ids)]
        raise Diverged(Divergence(rec.generation, extra, "robot given a target", None, extra))


def _xy(p: tuple[float, float]) -> str:
    return f"({p[0]!r}, {p[1]!r})"
