"""The fleet clock: the vehicles' own clocks, each vehicle's progress counted apart."""

import math

from planner.mavlink.clock import MAX_STEP_S, REBOOT_S, FleetClock


def reports(clock, sysid, times):
    for t in times:
        clock.report(sysid, t, wall_s=0.0)


def test_the_second_largest_progress_counts_so_one_wild_clock_cannot_move_it():
    clock = FleetClock([1, 2, 3])
    start = clock.mark()
    reports(clock, 1, [100.0, 100.5, 101.0])
    reports(clock, 2, [5.0, 5.5, 6.0])
    reports(clock, 3, [7.0] + [7.0 + 0.5 * k for k in range(1, 41)])  # moves 20 s
    assert clock.since(start, [1, 2, 3]) == 1.0
    assert clock.since(start, [3]) == 20.0


def test_a_reboot_adds_nothing_and_progress_goes_on_from_there():
    clock = FleetClock([1])
    reports(clock, 1, [50.0, 51.0, 2.0, 3.0])
    assert clock.elapsed([1]) == 2.0  # 50 -> 51, then 2 -> 3 after the reboot
    reports(clock, 1, [3.0 - REBOOT_S / 2])  # a little back: a late frame, not a reboot
    assert clock.elapsed([1]) == 2.0


def test_a_jump_between_two_reports_counts_at_most_max_step():
    """Frames lost on the way (a ground station held up, a burst dropped) do not leap the clock."""
    clock = FleetClock([1, 2, 3])
    start = clock.mark()
    for sysid in (1, 2, 3):
        reports(clock, sysid, [10.0, 10.5, 200.0, 200.5])
    assert math.isclose(clock.since(start, [1, 2, 3]), 0.5 + MAX_STEP_S + 0.5)


def test_the_mark_table_measures_each_vehicle_from_its_own_mark():
    clock = FleetClock([1, 2, 3])
    table = clock.table()
    for sysid in (1, 2, 3):
        reports(clock, sysid, [0.0])
    table.note([1, 2, 3])
    for sysid in (2, 3):
        reports(clock, sysid, [0.5 * k for k in range(1, 13)])  # 6 s of the others' time
    table.note([2, 3])
    moved = table.moved([1, 2, 3])
    assert moved[1] == 6.0 and moved[2] == 0.0 and moved[3] == 0.0
