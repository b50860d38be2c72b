"""The mock's pace, without sockets: the speed-up governor and the simulated clock."""

from __future__ import annotations

import pytest

from sitl_mock.endpoint import SimClock
from sitl_mock.pace import Governor


def feed(gov: Governor, rtt_s: float, n: int, t0: float, period: float = 1.0) -> float:
    """``n`` requests sent every ``period`` from ``t0``, each answered ``rtt_s`` later."""
    for k in range(n):
        sent = t0 + k * period
        gov.add(sent, sent + rtt_s)
    return t0 + n * period


# ------------------------------------------------------------------------------------- governor
def test_governor_lowers_the_speedup_on_long_round_trips_and_never_below_one() -> None:
    gov = Governor(100.0)
    t = feed(gov, 0.5, 1, 0.0)
    assert gov.speedup == 100.0  # one late answer may be a reordering link
    t = feed(gov, 0.5, 1, t)
    assert gov.speedup == pytest.approx(50.0)  # by the overshoot: 0.25 s / 0.5 s
    t = feed(gov, 0.5, 1, t)
    assert gov.speedup == pytest.approx(50.0)  # a new decision needs new samples
    for _ in range(100):
        t = feed(gov, 0.5, 2, t)
    assert gov.speedup == 1.0
    assert Governor(0.5).floor == 0.5  # a requested slow-down is never governed below itself


def test_governor_sees_the_ground_station_think_between_generations_that_a_median_would_miss() -> None:
    """Nine of ten answers at once, one in ten 1 s late (the requests that came in while the ground
    station worked out the next targets): the speed-up comes down until those are 0.25 s."""
    gov = Governor(50.0)
    t = 0.0
    for k in range(60):
        gov.add(t, t + (0.02 * gov.speedup if k % 10 == 9 else 0.01))
        t += 0.5
    assert gov.speedup == pytest.approx(12.5)


def test_governor_ignores_round_trips_of_requests_sent_before_its_last_change() -> None:
    gov = Governor(100.0)
    t = feed(gov, 2.0, 2, 0.0)
    assert gov.speedup == pytest.approx(25.0)  # 8x over the bound: down by the deepest step, 1/4
    changed_at = t - 1 + 2.0  # the second answer's arrival
    feed(gov, 3.0, 3, 0.0)  # late answers to requests sent before the change
    assert gov.speedup == pytest.approx(25.0)
    feed(gov, 0.3, 2, changed_at)
    assert gov.speedup == pytest.approx(20.0)  # just over the bound: the gentle step, 0.8


def test_governor_raises_back_only_after_a_quiet_spell_and_holds_in_the_band() -> None:
    gov = Governor(100.0)
    t = 0.0
    for _ in range(3):
        t = feed(gov, 1.0, 2, t) + 1.0
    low = gov.speedup
    assert 1 < low < 20
    t = feed(gov, 0.01, 9, t)  # enough answers, but not yet 10 s since the last change
    assert gov.speedup == low
    t = feed(gov, 0.01, 2, t)
    assert gov.speedup == pytest.approx(low * 1.25)
    for _ in range(100):
        t = feed(gov, 0.01, 11, t)
    assert gov.speedup == 100.0  # capped at the request
    before = gov.changes
    for rtt in (0.1, 0.15, 0.2, 0.25):  # inside the band: no change at all
        t = feed(gov, rtt, 20, t)
    assert gov.changes == before


def test_governor_against_a_ground_station_with_a_fixed_wall_latency_settles_without_oscillating() -> None:
    """A ground station that answers 5 ms of wall time late: the round trip in simulated seconds
    is 5 ms x speed-up, so the governor must settle where that is within [0.1, 0.25] s."""
    gov = Governor(200.0)
    t, history = 0.0, []
    for _ in range(200):
        rtt = 0.005 * gov.speedup
        gov.add(t, t + rtt)
        t += 1.0
        history.append(gov.speedup)
    settled = history[-100:]
    assert min(settled) >= 20.0 and max(settled) <= 50.0
    assert len(set(settled)) == 1  # steady: no oscillation at all once in the band


def test_governor_rejects_nonsense() -> None:
    with pytest.raises(ValueError, match="speed-up"):
        Governor(0.0)
    with pytest.raises(ValueError, match="low_s"):
        Governor(10.0, high_s=0.1, low_s=0.2)
    with pytest.raises(ValueError, match="up <"):
        Governor(10.0, up=3.0)
    with pytest.raises(ValueError, match="min_samples"):
        Governor(10.0, min_samples=1)
    gov = Governor(10.0)
    assert gov.add(5.0, 4.0) == 10.0 and gov.second_longest_s is None  # answered before sent: ignored


# ---------------------------------------------------------------------------------------- clock
def test_sim_clock_rebases_instead_of_jumping_when_the_loop_stalls() -> None:
    wall = [0.0]
    clock = SimClock(100.0, wall=lambda: wall[0])
    wall[0] = 0.04
    assert clock.target() == pytest.approx(4.0)
    clock.reach(4.0)
    wall[0] = 1.04  # a one-second stall: 100 simulated seconds owed
    assert clock.target() == pytest.approx(104.0)
    clock.reach(5.0)  # the loop's budget computed only one more second
    assert clock.rebase() == pytest.approx(99.0) and clock.slipped_s == pytest.approx(99.0)
    assert clock.now_s == 5.0 and clock.target() == pytest.approx(5.0)  # nothing skipped
    wall[0] = 1.05
    assert clock.target() == pytest.approx(6.0)  # and on at 100x from what was computed
    clock.reach(6.0)
    assert clock.achieved_speedup == pytest.approx(6.0 / 1.05)
    clock.set_speedup(50.0)  # the governor: no jump either way
    assert clock.target() == pytest.approx(6.0)
    wall[0] = 1.07
    assert clock.target() == pytest.approx(7.0)
    clock.reach(7.0)
    clock.freeze()
    wall[0] = 100.0
    assert clock.achieved_speedup == pytest.approx(7.0 / 1.07)
    with pytest.raises(ValueError, match="speed-up"):
        SimClock(0.0)
    with pytest.raises(ValueError, match="speed-up"):
        clock.set_speedup(float("inf"))


def test_sim_clock_recent_speedup_follows_the_last_seconds() -> None:
    wall = [0.0]
    clock = SimClock(100.0, wall=lambda: wall[0])
    for k in range(1, 41):  # 4 wall seconds at 100x
        wall[0] = k * 0.1
        clock.reach(k * 10.0)
        clock.mark()
    assert clock.recent_speedup == pytest.approx(100.0)
    for k in range(41, 81):  # then 4 at 10x
        wall[0] = k * 0.1
        clock.reach(400.0 + (k - 40) * 1.0)
        clock.mark()
    assert clock.recent_speedup == pytest.approx(10.0)
    assert clock.achieved_speedup == pytest.approx(440.0 / 8.0)
    assert 1.5 <= clock.recent_wall_s <= 2.5
