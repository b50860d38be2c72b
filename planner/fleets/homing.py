"""Going home: RTL to every reachable vehicle until each has landed and disarmed."""

from __future__ import annotations

from typing import TYPE_CHECKING

from planner.fleets.leg import RESEND_S
from planner.fleets.watchdog import RETIRING_MODES
from planner.mavlink import protocol

if TYPE_CHECKING:
    from planner.fleets.mavlink import MavlinkFleet


def bring_home(fleet: MavlinkFleet, land_timeout_s: float) -> None:
    """RTL (re-sent on each vehicle's clock while it does not show RTL) and wait for every disarm.

    The wait is ``land_timeout_s`` of the fleet clock, with the wall-clock cap as last resort."""
    fleet.watchdog.homing_all = True
    airborne = [s for s in fleet.reachable if fleet.trackers[s].armed]
    if not airborne:
        return
    fleet.events(f"returning {len(airborne)} vehicle(s) to launch")
    last: dict[int, float] = {}

    def send_home() -> None:
        # every reachable vehicle, including one heard again while the others land
        for s in fleet.reachable:
            t = fleet.trackers[s]
            now = t.time_s or 0.0
            if t.armed and t.custom_mode not in RETIRING_MODES and now - last.get(s, -1e18) >= RESEND_S:
                last[s] = now
                fleet.send(s, protocol.set_mode(s, protocol.RTL))

    send_home()
    cap = fleet.wait(
        lambda: all(not fleet.trackers[s].armed for s in fleet.reachable), land_timeout_s, send_home
    )
    if cap is not None:
        still = [s for s in fleet.reachable if fleet.trackers[s].armed]
        reasons = "; ".join(f"{s}: {fleet.last_text(s)}" for s in still[:5])
        fleet.events(f"vehicle(s) {still[:10]} not landed within {land_timeout_s:g} s, {cap} ({reasons})")
