"""The one place a mission's [simulation] block becomes a gas field, for every user of the field.

The simulated fleet, the mock vehicles and the trial harness all call :func:`gas_field`, so a
mission's ``[simulation.plume] kind`` means the same everywhere; :func:`mean_plume` is the steady
model used for ground truth and maps. A time-varying field draws from its own generator,
:func:`field_rng`, a child of the trial's world stream, so drawing it never shifts the world's other
draws and a trial is reproducible from its seed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from planner.engine.geometry import Rect
from planner.world.field import GasField
from planner.world.intermittent import IntermittentField, IntermittentModel
from planner.world.plume import Plume
from planner.world.puff import PuffField, PuffModel

if TYPE_CHECKING:
    from planner.mission.schema import Simulation


def gas_field(simulation: Simulation, rng: np.random.Generator, area: Rect | None = None) -> GasField:
    """The field the vehicles sample: the steady GDM (draws nothing), the puff plume or the GDM's hits.

    ``area`` lets the puff plume drop puffs that have left it; without one they age out.
    """
    model = simulation.plume
    if isinstance(model, PuffModel):
        return PuffField(simulation.sources, model, rng, area)
    if isinstance(model, IntermittentModel):
        return IntermittentField(simulation.sources, model, rng)
    return Plume(simulation.sources, model)


def mean_plume(simulation: Simulation) -> Plume:
    """The steady equation-(2) field of the simulation: the GDM, the hits' mean or the puffs' mean."""
    model = simulation.plume
    if isinstance(model, PuffModel):
        return Plume(simulation.sources, model.equivalent_gdm())
    return Plume(simulation.sources, model)


def field_rng(seed: int, trial: int) -> np.random.Generator:
    """The gas field's generator of trial ``trial`` of ``seed``: a child of the trial's world stream.

    The world stream is the second child of ``SeedSequence([seed, trial])``, as in
    ``planner.experiments.montecarlo.trial_streams``; the mock vehicles of ``planner run --seed S``
    use trial 0, the same realisation of the plume as trial 0 of ``planner simulate --seed S``.
    """
    world = np.random.SeedSequence([seed, trial]).spawn(2)[1]
    return np.random.default_rng(world.spawn(1)[0])
