"""The asynchronous schedule (planner/fleets/schedule.py) on hand-made legs: who is told next."""

from __future__ import annotations

import numpy as np

from planner.engine.cuckoo import Targets
from planner.fleets.schedule import Pending, Schedule, distance_m, leg_s, next_report, station_s
from planner.fleets.sim import SimFleet
from planner.mission.schema import Flight
from planner.world.plume import Plume, Source
from planner.world.sensor import SensorModel

SLACK = 2.0


def test_the_earliest_due_leg_is_told_first_even_when_a_later_one_finished_before_it():
    pending = {1: Pending(5.0, done=False), 2: Pending(7.0, done=True, waited_s=1.5)}
    assert next_report(pending, SLACK) == ()
    pending[1] = Pending(5.0, done=True)
    assert next_report(pending, SLACK) == (1,)


def test_legs_due_at_the_same_time_are_told_together_once_all_are_done():
    pending = {3: Pending(0.0, True, 30.0), 1: Pending(0.0, True, 0.0), 2: Pending(0.0, False)}
    assert next_report(pending, SLACK) == ()  # a tie waits for itself, however long: the deployment
    pending[2] = Pending(0.0, True)
    assert next_report(pending, SLACK) == (1, 2, 3)


def test_a_leg_far_behind_its_schedule_holds_the_others_up_by_the_slack_only():
    pending = {
        1: Pending(5.0, done=False),
        2: Pending(6.0, done=True, waited_s=SLACK - 0.01),
        3: Pending(8.0, done=True, waited_s=SLACK + 3),
    }
    assert next_report(pending, SLACK) == (2,)  # 3 waited out the slack: the finished go on, in order
    pending[3] = Pending(8.0, done=True, waited_s=SLACK - 0.5)
    assert next_report(pending, SLACK) == ()
    pending[2] = Pending(6.0, done=True, waited_s=SLACK)
    assert next_report(pending, SLACK) == (2,)
    assert next_report({1: Pending(5.0, False), 2: Pending(6.0, True)}, 0.0) == (2,)
    assert next_report({}, SLACK) == ()


def test_a_leg_is_due_its_distance_at_the_search_speed_and_its_time_on_station_after_the_last():
    flight = Flight(dwell_s=1.0, samples_per_nest=3)
    assert station_s(flight) == 1.0
    assert station_s(Flight(dwell_s=0.5, samples_per_nest=4)) == 1.0  # 4 samples at 4 Hz
    schedule = Schedule(speed_m_s=2.0, on_station_s=station_s(flight))
    assert schedule.start(7, (3.0, 4.0)) == 0.0  # the deployment: placed at 0, as the simulation
    schedule.tell(7, (3.0, 4.0))
    assert schedule.start(7, (6.0, 8.0)) == 0.0 + 5.0 / 2.0 + 1.0
    schedule.drop(7)  # no reading: the next leg is timed from the last one told
    assert schedule.start(7, (3.0, 4.0)) == leg_s(0.0, 2.0, 1.0)
    schedule.tell(7, (3.5, 4.0))
    assert schedule.told[7] == (1.0, (3.5, 4.0)) and 7 not in schedule.due
    assert distance_m((0.0, 0.0), np.array([3.0, 4.0])) == 5.0


def test_the_simulation_times_its_asynchronous_legs_by_the_same_schedule():
    plume = Plume((Source(10.0, 10.0, 5.0),))
    flight = Flight()
    fleet = SimFleet(plume, SensorModel(), 1.0, np.random.default_rng(1), flight=flight, asynchronous=True)
    schedule = Schedule(1.0, station_s(flight))
    start = np.array([[0.0, 0.0], [5.0, 0.0]])
    fleet.fly_to(Targets(-1, (1, 2), start))
    for rid, p in zip((1, 2), start, strict=True):
        schedule.start(rid, tuple(p))
        schedule.tell(rid, tuple(p))
    goals = np.array([[3.0, 4.0], [5.0, 1.0]])
    due = {rid: schedule.start(rid, tuple(g)) for rid, g in zip((1, 2), goals, strict=True)}
    report = fleet.fly_to(Targets(0, (1, 2), goals))
    assert report.robot_ids == (2,) and fleet.time_s == due[2]
