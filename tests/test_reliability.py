"""The ground station against faulty links and failing vehicles: sitl_mock over real UDP on 127.0.0.1.

Every mission here is cut to a few generations (``stop.max_generations``) to keep the file near
half a minute; what is checked is that it completes, what was lost, retried or rejected, and that
every vehicle that can be reached is home at the end.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import threading
from pathlib import Path

import numpy as np
import pytest

from planner.engine.geometry import Rect
from planner.field import fly
from planner.log import records as r
from planner.log.process import LogProcess
from planner.log.reader import iter_frames, read_log
from planner.loop import StopReason
from planner.mavlink.protocol import mav
from planner.mission import load_mission
from planner.mission.geo import to_local
from planner.mission.schema import VehicleLink
from sitl_mock.autopilot import AutopilotConfig
from sitl_mock.endpoint import Faults
from sitl_mock.fleet import Fleet, FleetConfig, VehicleSpec, fleet_from_mission

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "tests" / "data" / "gs-two-sources.toml"
QUICK = AutopilotConfig(boot_s=1.0, position_estimate_s=2.0)


def short(mission, generations):
    return dataclasses.replace(
        mission, stop=dataclasses.replace(mission.stop, max_generations=generations, stall_generations=None)
    )


@pytest.fixture
def mission():
    return load_mission(SITE)


def start_mock(mission, count, speedup=100.0, seed=1, connect="udpin:127.0.0.1:0"):
    config = FleetConfig(speedup=speedup, seed=seed, autopilot=QUICK)
    return fleet_from_mission(mission, count, config, connect=connect).start()


def links_to(mock, count):
    return [VehicleLink(f"udpout:127.0.0.1:{mock.address(s)[1]}", s) for s in range(1, count + 1)]


def fly_logged(mission, links, path, observer=None, seed=1):
    events: list[str] = []
    info = r.RunInfo(seed, tuple(v.sysid for v in links), "test", str(SITE), "2026-01-01T00:00:00Z")
    # the writer in a child process, as `planner run` has it: the mock's speed-up leaves the ground
    # station no time to spare between arming and takeoff on a loaded machine
    with LogProcess(path, mission, SITE.read_text(), info) as log:
        result = fly(mission, links, seed, events=events.append, observer=observer, log=log)
    return result, events


def all_home(mock, sysids):
    """Every one of ``sysids`` on the ground, disarmed (RTL ends that way), waited for on the mock."""
    return mock.wait_until(
        lambda fleet: all(fleet.state(s).landed and not fleet.state(s).armed for s in sysids), 10.0
    )


def test_lossy_duplicating_reordering_links_and_a_cut_link_complete_with_every_target_confirmed(
    mission, tmp_path
):
    mission = short(mission, 3)
    # deployed near the launch point: short flights, so the slow speed-up costs little wall time
    mission = dataclasses.replace(
        mission, swarm=dataclasses.replace(mission.swarm, start=Rect(10, 20, 10, 20))
    )
    # speed-up 10: the 20 s cut is 2 wall seconds, longer than the lost-vehicle floor of 1 wall second
    # (the governor subtracts the reordering holds from its round trips, so it keeps 10x here)
    mock = start_mock(mission, 8, speedup=10.0)
    faults = Faults(drop_in=0.3, drop_out=0.3, duplicate=0.1, reorder=0.1, reorder_s=0.5)
    for sysid in range(1, 9):
        mock.set_faults(sysid, faults)

    def observer(generation):
        if generation.targets.generation == 1:
            mock.cut_link(5, 20.0)

    try:
        path = tmp_path / "lossy.mcap"
        result, events = fly_logged(mission, links_to(mock, 8), path, observer)
        assert all_home(mock, range(1, 9))
        stats = [mock.vehicles[s].link.stats for s in range(1, 9)]
    finally:
        mock.stop()
    data = result.to_dict(mission)
    assert data["stopped_by"] == StopReason.MAX_GENERATIONS.value, events[-10:]
    counts = data["ground_station"]
    # every target was confirmed by the vehicle's own POSITION_TARGET_GLOBAL_INT, except those of a
    # vehicle lost before it could confirm (the cut one); none was given up while the vehicle was heard
    assert counts["targets_unconfirmed"] == 0, (counts, events)
    assert counts["targets_confirmed"] + counts["targets_abandoned"] == counts["targets_sent"]
    assert counts["targets_resent"] > 0  # the loss was real and the retries did the work
    assert not [e for e in events if "left out of generation" in e]
    assert sum(s.dropped_in for s in stats) > 0 and sum(s.reordered for s in stats) > 0
    assert sum(s.duplicated for s in stats) > 0
    assert any("vehicle 5: lost" in e for e in events) and any("vehicle 5: heard again" in e for e in events)
    assert data["vehicles_lost"] == []  # the cut vehicle is back
    # every SET_POSITION_TARGET_GLOBAL_INT actually sent (from the log: the bytes on the wire) is in the fence
    parser = mav.MAVLink(None)
    origin, flight, sent = mission.site.origin, mission.flight, 0
    for frame in iter_frames(path, ("out",)):
        msg = parser.decode(bytearray(frame.data))
        if msg.get_type() != "SET_POSITION_TARGET_GLOBAL_INT":
            continue
        sent += 1
        e, n, _ = to_local(origin, msg.lat_int / 1e7, msg.lon_int / 1e7, origin.altitude)
        assert mission.area.contains([float(e), float(n)]), (frame.sysid, e, n)
        assert flight.min_altitude <= msg.alt <= flight.max_altitude
        assert msg.coordinate_frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert sent == counts["targets_sent"] + counts["targets_resent"]


def test_killed_vehicles_are_logged_lost_and_a_low_battery_is_sent_home(mission, tmp_path):
    mission = short(mission, 10)
    killed = [2, 6, 11, 15]  # a quarter of the fleet
    mock = start_mock(mission, 16)

    def observer(generation):
        if generation.targets.generation == 2:
            for sysid in killed:
                mock.kill(sysid)
            mock.force_low_battery(9, 0.155)  # ArduPilot truncates battery_remaining: 15 %

    try:
        path = tmp_path / "losses.mcap"
        result, events = fly_logged(mission, links_to(mock, 16), path, observer)
        survivors = [s for s in range(1, 17) if s not in killed]
        assert all_home(mock, survivors)
    finally:
        mock.stop()
    data = result.to_dict(mission)
    assert data["stopped_by"] == StopReason.MAX_GENERATIONS.value, events[-10:]
    assert data["vehicles_lost"] == killed and data["vehicles_sent_home"] == [9]
    assert set(result.engine.active_ids) == set(survivors) - {9}
    assert any("vehicle 9: battery at 15%, sent home (RTL)" in e for e in events), events
    # the log says so too, read back with the MCAP reader
    log = read_log(path)
    assert not log.truncated and log.result is not None
    for sysid in killed:
        assert any(e.startswith(f"vehicle {sysid}: lost") for e in log.events), sysid
    assert any(e.startswith("vehicle 9: battery at") for e in log.events)
    assert log.result["vehicles_lost"] == killed and log.result["ground_station"]["targets_sent"] > 0


def test_a_vehicle_out_of_reach_while_the_others_land_is_waited_for_and_brought_home(mission):
    """Its link cut as the homing begins and given back only once every other vehicle is on the
    ground: the ground station must not end the mission (and call it lost) the moment the others
    disarm, but listen on, hear it again, send it home and wait for it to land."""
    mission = short(mission, 2)
    mock = start_mock(mission, 4, speedup=10.0)
    out_of_reach = 3
    homing = threading.Event()

    def event(line):
        events.append(line)
        if line.startswith("returning"):
            mock.cut_link(out_of_reach, 1e9)
            homing.set()

    def give_back_when_the_others_landed():
        others = [s for s in range(1, 5) if s != out_of_reach]
        if homing.wait(120.0) and mock.wait_until(
            lambda f: all(f.state(s).landed and not f.state(s).armed for s in others), 60.0
        ):
            mock.cut_link(out_of_reach, 0.0)

    events: list[str] = []
    restorer = threading.Thread(target=give_back_when_the_others_landed, daemon=True)
    try:
        restorer.start()
        result = fly(mission, links_to(mock, 4), 1, events=event)
        restorer.join(60.0)
        assert all_home(mock, range(1, 5)), events[-20:]
    finally:
        mock.stop()
    data = result.to_dict(mission)
    assert any(f"vehicle {out_of_reach}: lost" in e for e in events), events
    # (usually after "vehicle(s) [3] lost while airborne: listening 15 s more"; a ground station
    # reading late may hear it again before it has seen the others disarm, and need no grace)
    assert data["vehicles_lost"] == [] and data["vehicles_lost_and_back"] == [out_of_reach]


@pytest.mark.parametrize(
    ("killed", "ending"),
    [
        ([1, 2, 3], StopReason.TOO_FEW.value),  # 3 of 6 left, n_hat is 4: a clean end
        ([1, 2, 3, 4], "error: lost the link to 4 of 6 vehicles"),  # most links lost: a clean end too
    ],
)
def test_too_few_vehicles_left_ends_the_mission_with_every_reachable_vehicle_home(mission, killed, ending):
    mission = short(mission, 30)
    mock = start_mock(mission, 6)

    def observer(generation):
        if generation.targets.generation == 1:
            for sysid in killed:
                mock.kill(sysid)

    try:
        events: list[str] = []
        result = fly(mission, links_to(mock, 6), 1, events=events.append, observer=observer)
        survivors = [s for s in range(1, 7) if s not in killed]
        assert all_home(mock, survivors)
    finally:
        mock.stop()
    assert result.stopped_by.startswith(ending), (result.stopped_by, events[-5:])
    assert any(f"returning {len(survivors)} vehicle(s) to launch" in e for e in events)


def test_an_exception_in_the_loop_brings_every_vehicle_home(mission):
    mock = start_mock(mission, 4)

    def observer(generation):
        if generation.targets.generation == 1:
            raise ZeroDivisionError("a bug in an observer")

    try:
        events: list[str] = []
        result = fly(mission, links_to(mock, 4), 1, events=events.append, observer=observer)
        assert all_home(mock, range(1, 5))
    finally:
        mock.stop()
    assert result.stopped_by == "error: ZeroDivisionError: a bug in an observer"
    assert any(e.startswith("fatal error, bringing the vehicles home") for e in events)


def _free_udp_ports(count):
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def mock_sending_to(mission, ports):
    """Mock vehicles that send to the ground station's ``ports`` (udpout), one port each."""
    config = FleetConfig(speedup=100, seed=1, autopilot=QUICK)
    template = fleet_from_mission(mission, len(ports), config, connect="udpout:127.0.0.1:9")
    template.stop()  # only its vehicle specs are wanted: it never ran
    specs = [
        VehicleSpec(spec.sysid, dataclasses.replace(spec.link, port=port), spec.home, spec.home_enu)
        for spec, port in zip(template.specs, ports, strict=True)
    ]
    return Fleet(specs, template.config, template.plume, template.sensor_model).start()


def _frame(sysid, msg):
    return msg.pack(mav.MAVLink(None, srcSystem=sysid, srcComponent=1))


def test_foreign_ids_spoofed_addresses_floods_and_implausible_gas_are_ignored_and_counted(mission, tmp_path):
    """Ground-station links are udpin here (the vehicles send to it), the case where pymavlink would
    answer any address that writes to the port."""
    mission = short(mission, 8)
    ports = _free_udp_ports(6)
    mock = mock_sending_to(mission, ports)
    rng = np.random.default_rng(7)
    rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rogue.bind(("127.0.0.1", 0))
    rogue.setblocking(False)
    gs_links = [VehicleLink(f"udpin:127.0.0.1:{port}", s) for s, port in zip(range(1, 7), ports, strict=True)]
    gas = [math.nan, math.inf, -1.0, 1e9]

    def observer(generation):
        if generation.targets.generation not in (1, 2, 3):
            return
        for port in ports:
            # a rogue vehicle claiming system id 1 from another address, and random bytes
            rogue.sendto(_frame(1, mav.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3)), ("127.0.0.1", port))
            rogue.sendto(rng.bytes(int(rng.integers(1, 300))), ("127.0.0.1", port))
        vehicle = mock.vehicles[2].link
        to_gs = ("127.0.0.1", ports[1])
        # from the vehicle's own address: a stranger's system id, garbage, and absurd gas readings
        vehicle.sock.sendto(_frame(77, mav.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3)), to_gs)
        vehicle.sock.sendto(b"\xfd" + rng.bytes(40), to_gs)
        value = gas[generation.targets.generation - 1]
        nvf = mav.MAVLink_named_value_float_message(int(mock.sim_time * 1000), b"GAS", value)
        vehicle.sock.sendto(_frame(2, nvf), to_gs)
        if generation.targets.generation == 3:
            nvf = mav.MAVLink_named_value_float_message(int(mock.sim_time * 1000), b"GAS", gas[3])
            vehicle.sock.sendto(_frame(2, nvf), to_gs)

    try:
        path = tmp_path / "hostile.mcap"
        result, events = fly_logged(mission, gs_links, path, observer)
        assert all_home(mock, range(1, 7))
    finally:
        mock.stop()
    replies = []
    while True:
        try:
            replies.append(rogue.recv(65536))
        except BlockingIOError:
            break
    rogue.close()
    data = result.to_dict(mission)
    counts = data["ground_station"]
    assert data["stopped_by"] == StopReason.MAX_GENERATIONS.value, events[-10:]
    assert data["vehicles_lost"] == []
    assert replies == []  # nothing the ground station sent went to the rogue address
    assert counts["other_address"] >= 2 * 6 * 3 - 6  # a datagram may be lost on a loaded loopback
    assert counts["foreign_system_ids"] >= 2 and counts["bad_data"] >= 1
    assert counts["rejected_gas_readings"] >= 3
    assert result.engine.rejected_readings == 0  # none of them reached the engine
    log = read_log(path)
    assert log.result["ground_station"] == counts
    assert any(e.startswith("ground station counters:") for e in log.events)


def _receive_until(link, predicate, timeout_s=5.0):
    """Read the link (select-driven) until ``predicate(messages so far)`` or the timeout."""
    import time

    from planner.mavlink.link import wait_readable

    got, deadline = [], time.monotonic() + timeout_s
    while not predicate(got) and time.monotonic() < deadline:
        wait_readable([link], 0.05)
        got.extend(link.receive())
    return got


def test_a_udpin_link_is_pinned_to_the_vehicle_not_to_whoever_writes_first():
    from planner.mavlink import protocol
    from planner.mavlink.link import Link

    link = Link("udpin:127.0.0.1:0", 255)
    link.peer.sysid = 3
    gs = ("127.0.0.1", link.conn.port.getsockname()[1])
    rogue, vehicle = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    try:
        for s in (rogue, vehicle):
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.5)
        heartbeat = mav.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3)
        # before the vehicle is heard: random bytes and a valid frame from another system id
        rogue.sendto(np.random.default_rng(1).bytes(200), gs)
        rogue.sendto(_frame(9, heartbeat), gs)
        got = _receive_until(link, lambda m: any(x.get_srcSystem() == 9 for x in m))
        assert link.peer.peer is None and link.bad >= 1 and got
        vehicle.sendto(_frame(3, heartbeat), gs)
        _receive_until(link, lambda m: any(x.get_srcSystem() == 3 for x in m))
        assert link.peer.peer == vehicle.getsockname()
        # now a second sender claiming system id 3: dropped before parsing, counted
        rogue.sendto(_frame(3, heartbeat), gs)
        vehicle.sendto(_frame(3, heartbeat), gs)
        _receive_until(link, lambda m: len(m) >= 1)
        assert link.peer.rejected == 1
        # ArduPilot packs several frames into one datagram: all of them arrive, garbage or not around them
        vehicle.sendto(b"\xfd\x40" + bytes(20), gs)  # a frame that claims 64 bytes and stops at 22
        vehicle.sendto(
            b"".join(_frame(3, mav.MAVLink_heartbeat_message(2, 3, 81, k, 4, 3)) for k in range(3)), gs
        )
        got = _receive_until(link, lambda m: len([x for x in m if x.get_type() == "HEARTBEAT"]) >= 3)
        assert [x.custom_mode for x in got if x.get_type() == "HEARTBEAT"] == [0, 1, 2]
        link.send(protocol.heartbeat())
        assert vehicle.recv(1024)  # the vehicle gets the reply ...
        with pytest.raises(TimeoutError):
            rogue.recv(1024)  # ... and the rogue does not
    finally:
        link.close()
        rogue.close()
        vehicle.close()
