"""Random and mutated MAVLink thrown at both ends: the ground station's Link.receive + VehicleTracker
and sitl_mock's endpoint Link.receive + Autopilot.handle, over real UDP sockets on 127.0.0.1.

Valid frames of every message type with random field values (NaN and infinities included), frames
with flipped bytes, a wrong CRC, a wrong length, cut short, several in one datagram, random bytes.
Nothing may raise or hang (every wait has a deadline); afterwards a sane message still works: the
ground station tracks its vehicle, the vehicle flies to a new target. Seeded, so a failure repeats.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import math
import select
import socket
import time
from collections.abc import Callable

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_sitl_autopilot import Sim, global_target, make

from planner.mavlink.link import Link, wait_readable
from planner.mavlink.vehicle import VehicleTracker
from sitl_mock import endpoint

R = mavlink2
INTS = {
    "uint8_t": (0, 2**8),
    "int8_t": (-(2**7), 2**7),
    "uint16_t": (0, 2**16),
    "int16_t": (-(2**15), 2**15),
    "uint32_t": (0, 2**32),
    "int32_t": (-(2**31), 2**31),
    "uint64_t": (0, 2**63),
    "int64_t": (-(2**63), 2**63),
}
SPECIAL_FLOATS = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -3.4e38, 1e-45]
GS_TYPES = [0, 2, 33, 77, 87, 251, 253]
"""What VehicleTracker reads: HEARTBEAT, SYSTEM_TIME, GLOBAL_POSITION_INT, COMMAND_ACK, ..."""
VEHICLE_TYPES = [0, 11, 20, 21, 23, 39, 43, 44, 45, 51, 66, 75, 76, 84, 86, 110, 111]
"""What the autopilot handles: SET_MODE, PARAM_*, MISSION_*, COMMAND_INT/LONG, targets, FTP, ..."""
ALL_TYPES = sorted(R.mavlink_map)
DEADLINE_S = 10.0


def _value(rng: np.random.Generator, kind: str, length: int) -> object:
    if kind == "char":
        return bytes(rng.integers(0, 256, max(length, 1), dtype=np.uint8))
    if length:
        return [_value(rng, kind, 0) for _ in range(length)]
    if kind in ("float", "double"):
        if rng.random() < 0.3:
            return SPECIAL_FLOATS[int(rng.integers(len(SPECIAL_FLOATS)))]
        return float(rng.normal(0.0, 10.0 ** rng.integers(0, 8)))
    lo, hi = INTS[kind]
    return int(rng.integers(lo, hi, dtype=np.int64)) if hi <= 2**63 else int(rng.integers(0, 2**63))


def random_message(rng: np.random.Generator, types: list[int]) -> R.MAVLink_message:
    """A message of one of ``types`` with random fields, addressed to vehicle 1 most of the time."""
    cls = R.mavlink_map[int(rng.choice(types))]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # in wire order
    args = [_value(rng, t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]
    msg = cls(*args)
    if hasattr(msg, "target_system"):
        msg.target_system = int(rng.choice([0, 1, 1, 1, 9]))
    return msg


def random_frame(rng: np.random.Generator, types: list[int], sysid: int) -> bytes:
    msg = random_message(rng, types)
    src = sysid if rng.random() < 0.7 else int(rng.integers(1, 256))
    mav = R.MAVLink(None, srcSystem=src, srcComponent=int(rng.choice([1, 1, 190, 0])))
    mav.seq = int(rng.integers(256))
    v1 = msg.get_msgId() < 256 and rng.random() < 0.2  # MAVLink 1 carries only ids below 256
    return bytes(msg.pack(mav, force_mavlink1=bool(v1)))


def fuzz_datagram(rng: np.random.Generator, types: list[int], sysid: int) -> bytes:
    """One datagram: a valid frame, a mutated one, several at once, or noise."""
    frame = random_frame(rng, types, sysid)
    kind = int(rng.integers(8))
    data = bytearray(frame)
    if kind == 1:  # flipped bytes
        for at in rng.integers(0, len(data), int(rng.integers(1, 4))):
            data[at] ^= int(rng.integers(1, 256))
    elif kind == 2:  # wrong CRC
        data[-1] ^= 0xFF
    elif kind == 3:  # wrong length byte
        data[1] = int(rng.integers(256))
    elif kind == 4:  # cut short
        data = data[: int(rng.integers(0, len(data)))]
    elif kind == 5:  # several frames and noise in one datagram
        data += random_frame(rng, types, sysid) + bytes(rng.integers(0, 256, 20, dtype=np.uint8))
    elif kind == 6:  # noise, sometimes starting like a frame
        data = bytearray(rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8))
        if data and rng.random() < 0.5:
            data[0] = int(rng.choice([0xFD, 0xFE]))
    elif kind == 7:  # ALL message types, not only the ones this end reads
        data = bytearray(random_frame(rng, ALL_TYPES, sysid))
    return bytes(data)


def _sender(port: int) -> socket.socket:
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.setblocking(False)
    tx.connect(("127.0.0.1", port))
    return tx


def _send(tx: socket.socket, data: bytes) -> None:
    # a full buffer or an ICMP from an earlier send: UDP may lose it, the loops resend what matters
    with contextlib.suppress(BlockingIOError, ConnectionRefusedError):
        tx.send(data)


def _deliver(tx: socket.socket, sane: bytes, arrived: Callable[[], bool], what: str) -> None:
    """Resend ``sane`` until ``arrived()`` (which polls the receiving end) sees it, within the deadline."""
    deadline = time.monotonic() + DEADLINE_S
    while not arrived():
        assert time.monotonic() < deadline, f"{what}: the sane message never got through"
        _send(tx, sane)


def _fuzz(
    tx: socket.socket,
    rng: np.random.Generator,
    types: list[int],
    sysid: int,
    sane: Callable[[int], bytes],
    arrived: Callable[[int], bool],
    between: Callable[[], None] = lambda: None,
) -> None:
    """25 batches of 40 fuzzed datagrams; after each, batch k's sane message must get through."""
    for batch in range(25):
        for _ in range(40):
            _send(tx, fuzz_datagram(rng, types, sysid))
        _deliver(tx, sane(batch), functools.partial(arrived, batch), f"batch {batch}")
        between()


def _track(link: Link, tracker: VehicleTracker) -> VehicleTracker:
    """One poll of the ground station's link, every message handed to the tracker."""
    wait_readable([link], 0.05)
    for msg in link.receive():
        tracker.handle(msg, time.time())
    return tracker


def test_the_ground_station_parser_and_tracker_survive_fuzzed_frames():
    link = Link("udpin:127.0.0.1:0", 255)
    tx = _sender(link.conn.port.getsockname()[1])
    tracker = VehicleTracker(1)
    rng = np.random.default_rng(71)
    vehicle = R.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        # a sane heartbeat with the batch's number as its mode marks each batch's end
        _fuzz(
            tx,
            rng,
            GS_TYPES,
            1,
            lambda k: bytes(R.MAVLink_heartbeat_message(2, 3, 89, 0xC0DE0000 + k, 4, 3).pack(vehicle)),
            lambda k: _track(link, tracker).custom_mode == 0xC0DE0000 + k,
        )
        assert link.bad > 0 and tracker.foreign > 0 and tracker.received > 25
        position = R.MAVLink_global_position_int_message(1234, 514545000, -25879000, 20000, 8000, 0, 0, 0, 0)
        _deliver(tx, bytes(position.pack(vehicle)), lambda: _track(link, tracker).time_s == 1.234, "position")
        assert (tracker.lat, tracker.lon, tracker.relative_alt) == (51.4545, -2.5879, 8.0)
    finally:
        tx.close()
        link.close()


def _pump(link: endpoint.Link, sim: Sim, timeout: float) -> list[R.MAVLink_message]:
    """What arrived at the vehicle's socket, each handed to the autopilot as sitl_mock's fleet does."""
    got: list[R.MAVLink_message] = []
    if select.select([link.sock], [], [], timeout)[0]:
        for msg in link.receive(link.sock, sim.t):
            got.append(msg)
            link.send(sim.ap.handle(msg, sim.t), sim.t)
    return got


def test_sitl_mock_endpoint_and_autopilot_survive_fuzzed_frames_and_keep_flying():
    ap = make()
    sim = Sim(ap)
    sim.guided_armed_in_air(10.0)
    link = endpoint.Link(endpoint.LinkSpec.parse("udpin:127.0.0.1:0"), 1, 1, np.random.default_rng(3))
    tx = _sender(link.local_address[1])
    rng = np.random.default_rng(72)
    gcs = R.MAVLink(None, srcSystem=255, srcComponent=190)
    try:

        def flies_on() -> None:  # between batches, and every state finite
            sim.run(sim.t + 1.0)
            state = ap.state()
            assert all(math.isfinite(v) for v in (state.east, state.north, state.up, state.battery)), state

        _fuzz(
            tx,
            rng,
            VEHICLE_TYPES,
            255,
            lambda k: bytes(R.MAVLink_timesync_message(0, 0xF00D0000 + k).pack(gcs)),
            lambda k: any(
                m.get_type() == "TIMESYNC" and m.ts1 == 0xF00D0000 + k for m in _pump(link, sim, 0.05)
            ),
            flies_on,
        )
        assert link.stats.bad > 0 and link.stats.received > 25 * 40 // 2
    finally:
        tx.close()
        link.close()
    # whatever the fuzz commanded (a random mode, a landing, a disarm), sane commands still fly it
    sim.run(sim.t + 30.0)
    assert sim.command(R.MAV_CMD_DO_SET_MODE, 1, 4) == R.MAV_RESULT_ACCEPTED  # GUIDED
    for name, value in (("WP_SPD", 5.0), ("WP_SPD_UP", 2.5), ("WP_SPD_DN", 1.5)):
        sim.send(R.MAVLink_param_set_message(1, 1, name.encode(), value, 9))
    if not ap.armed:
        assert sim.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.MAV_RESULT_ACCEPTED
    if ap.state().up < 1.0:
        assert sim.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0) == R.MAV_RESULT_ACCEPTED
        sim.run(sim.t + 15.0)
    sim.send(global_target(25.0, 30.0, 12.0, ap))
    start = sim.t
    while math.hypot(ap.state().east - 25.0, ap.state().north - 30.0) > 0.5:
        sim.run(sim.t + 0.5)
        assert sim.t - start < 120, ap.state()
    assert abs(ap.state().up - 12.0) < 0.5


FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=32)


HANDLED_COMMANDS = [
    R.MAV_CMD_COMPONENT_ARM_DISARM,
    R.MAV_CMD_DO_SET_MODE,
    R.MAV_CMD_NAV_TAKEOFF,
    R.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    R.MAV_CMD_NAV_LAND,
    R.MAV_CMD_DO_CHANGE_SPEED,
    R.MAV_CMD_DO_REPOSITION,
    R.MAV_CMD_SET_MESSAGE_INTERVAL,
    R.MAV_CMD_GET_MESSAGE_INTERVAL,
    R.MAV_CMD_REQUEST_MESSAGE,
    R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    R.MAV_CMD_GET_HOME_POSITION,
]
_FLYING: list[Sim] = []


def _flying() -> Sim:
    """A copy of one vehicle in GUIDED flight at 10 m (flown once: each example gets its own copy)."""
    if not _FLYING:
        sim = Sim(make())
        sim.guided_armed_in_air(10.0)
        _FLYING.append(sim)
    return copy.deepcopy(_FLYING[0])


def _finite_state(sim: Sim) -> bool:
    s = sim.ap.state()
    return all(math.isfinite(v) for v in (s.east, s.north, s.up, s.latitude, s.longitude, s.battery))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    command=st.one_of(st.sampled_from(HANDLED_COMMANDS), st.integers(0, 65535)),
    params=st.lists(FLOATS, min_size=7, max_size=7),
    use_int=st.booleans(),
)
def test_commands_with_arbitrary_params_never_crash_the_autopilot_or_corrupt_its_state(
    command, params, use_int
):
    sim = _flying()
    if use_int:
        ints = [int(p) if math.isfinite(p) and abs(p) < 2**31 else 0 for p in params[4:6]]
        msg = R.MAVLink_command_int_message(1, 1, 6, command, 0, 0, *params[:4], *ints, params[6])
    else:
        msg = R.MAVLink_command_long_message(1, 1, command, 0, *params)
    sim.send(msg)
    sim.run(sim.t + 3.0)
    assert _finite_state(sim), sim.ap.state()


@settings(max_examples=100, deadline=None)
@given(
    local=st.booleans(),
    frame=st.integers(0, 255),
    mask=st.integers(0, 65535),
    floats=st.lists(FLOATS, min_size=7, max_size=7),
    ints=st.lists(st.integers(-(2**31), 2**31 - 1), min_size=2, max_size=2),
)
def test_position_targets_with_arbitrary_fields_leave_the_vehicle_flying(local, frame, mask, floats, ints):
    sim = _flying()
    x, y, z, vx, vy, vz, yaw = floats
    if local:
        msg = R.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, frame, mask, x, y, z, vx, vy, vz, 0, 0, 0, yaw, 0
        )
    else:
        msg = R.MAVLink_set_position_target_global_int_message(
            0, 1, 1, frame, mask, *ints, z, vx, vy, vz, 0, 0, 0, yaw, 0
        )
    sim.send(msg)
    sim.run(sim.t + 3.0)
    assert _finite_state(sim), sim.ap.state()
    sim.send(global_target(12.0, 22.0, 10.0, sim.ap))  # a sane target afterwards is flown
    sim.run(sim.t + 120.0, step=0.25)
    state = sim.ap.state()
    assert math.hypot(state.east - 12.0, state.north - 22.0) < 0.5 and abs(state.up - 10.0) < 0.5, state


@settings(max_examples=150, deadline=None)
@given(
    kind=st.sampled_from(["position", "target", "gas", "ack", "text", "time"]),
    floats=st.lists(FLOATS, min_size=2, max_size=2),
    ints=st.lists(st.integers(-(2**31), 2**31 - 1), min_size=4, max_size=4),
)
def test_the_tracker_takes_any_field_values_without_raising(kind, floats, ints):
    tracker = VehicleTracker(1)
    a, b, c, d = ints
    msg = {
        "position": lambda: R.MAVLink_global_position_int_message(abs(a), a, b, c, d, 0, 0, 0, 0),
        "target": lambda: R.MAVLink_position_target_global_int_message(
            abs(a), d % 256, 0, b, c, floats[0], floats[1], 0, 0, 0, 0, 0, 0, 0
        ),
        "gas": lambda: R.MAVLink_named_value_float_message(abs(a), b"GAS", floats[0]),
        "ack": lambda: R.MAVLink_command_ack_message(abs(a) % 65536, abs(b) % 256),
        "text": lambda: R.MAVLink_statustext_message(abs(a) % 256, bytes([abs(x) % 256 for x in ints]) * 12),
        "time": lambda: R.MAVLink_system_time_message(abs(a), abs(b)),
    }[kind]()
    mav = R.MAVLink(None, srcSystem=1, srcComponent=1)
    parsed = R.MAVLink(None).parse_buffer(msg.pack(mav))
    assert parsed and parsed[0].get_type() != "BAD_DATA"
    tracker.handle(parsed[0], 1.0)
    assert tracker.received == 1
