"""``planner run``: one mission over MAVLink, from connecting the vehicles to bringing them home.

With no ``[vehicles]`` in the mission, sitl_mock vehicles are started in a child process from the
mission's ``[simulation]`` block (the embedded default), so the command works on a fresh machine.
"""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING

from planner import __version__
from planner.engine import ClassicalCSA, make_engine
from planner.experiments.montecarlo import requirement_for, trial_streams
from planner.fleets.mavlink import FleetError, MavlinkFleet
from planner.loop import Generation, MissionOutcome, run_mission
from planner.mavlink.forward import Forwarder
from planner.mavlink.signing import SigningKey
from planner.mission.geo import to_geodetic
from planner.mission.schema import Mission, VehicleLink
from planner.world.build import mean_plume

if TYPE_CHECKING:
    from planner.log.process import LogProcess
    from planner.log.writer import MissionLog


@dataclass(frozen=True)
class FieldResult:
    outcome: MissionOutcome | None
    engine: ClassicalCSA
    fleet: MavlinkFleet
    stopped_by: str
    generation_end_s: dict[int, float] = field(default_factory=dict)
    """Mission time (deployment and search, the vehicles' clock) at the end of each generation."""

    @property
    def started(self) -> bool:
        """Whether any generation was flown (the deployment counts): a mission whose vehicles never
        answered has no sources table, no mission time, only its error."""
        return bool(self.generation_end_s)

    def last_declaration_s(self) -> float | None:
        """Mission time at the end of the generation that declared the last territory."""
        declared = [t.generation for t in getattr(self.engine, "territories", [])]
        return self.generation_end_s.get(max(declared)) if declared else None

    def to_dict(self, mission: Mission) -> dict:
        origin = mission.site.origin
        sources = []
        for t in getattr(self.engine, "territories", []):
            (x, y), reading = t.source, t.source_reading
            lat, lon, _ = to_geodetic(origin, x, y, 0.0)
            sources.append(
                {
                    "x": x,
                    "y": y,
                    "lat": float(lat),
                    "lon": float(lon),
                    "concentration": reading,
                    "squares": len(t.squares),
                    "generation": t.generation,
                }
            )
        outcome = self.outcome
        completion = None if outcome is None else outcome.completion
        result = {
            "planner_version": __version__,
            "site": mission.site.name,
            "algorithm": mission.algorithm.name,
            "stopped_by": self.stopped_by,
            "sources": sources,
            "vehicles": sorted(self.fleet.links),
            "vehicles_lost": sorted(self.fleet.lost),
            "vehicles_lost_and_back": sorted(self.fleet.ever_lost - self.fleet.lost),
            "generations": self.engine.generation,
            "mission_time_s": None if outcome is None else outcome.deploy_time_s + outcome.search_time_s,
            "search_time_s": None if outcome is None else outcome.search_time_s,
            "distance_m": None if outcome is None else outcome.distance_m,
            "samples": self.engine.samples,
            "rejected_readings": self.engine.rejected_readings,
            "vehicles_sent_home": sorted(self.fleet.retired),
            "vehicles_taken_by_operator": sorted(self.fleet.watchdog.ever_taken),
            "vehicles_given_back_by_operator": sorted(self.fleet.watchdog.given_back),
            "vehicles_held_by_operator": sorted(self.fleet.watchdog.taken),
            "forward": []
            if self.fleet.forwarder is None
            else [e.spec.text for e in self.fleet.forwarder.endpoints],
            "vehicles_left_out": {str(s): n for s, n in sorted(self.fleet.left_out.items())},
            "vehicles_landed": sorted(s for s, t in self.fleet.trackers.items() if not t.armed),
            "achieved_speedup": self.fleet.achieved_speedup(),
            "flight_time_s": self.fleet.flight_time_s(),
            "dispatch": mission.algorithm.dispatch,
            "hover_share": self.fleet.hover_share(),
            "hover_share_until_sent": self.fleet.hover_share_until_sent(),
            "hover_share_waiting_for_others": self.fleet.hover_share_waiting_for_others(),
            "ground_station_latency": self.fleet.latency.summary(),
            "last_declaration_s": self.last_declaration_s(),
            "coverage": None
            if completion is None
            else {
                "fraction": completion.coverage,
                "unsampled_cells": completion.unsampled_cells,
                "unexplained_gas_cells": completion.unexplained_cells,
            },
            "per_vehicle": {str(s): self._vehicle(s) for s in sorted(self.fleet.links)},
            "ground_station": self.fleet.counters(),
        }
        if mission.simulation is not None:
            plume = mean_plume(mission.simulation)
            result["success"] = bool(requirement_for(mission, plume)(self.engine))
        return result

    def landed_reason(self, sysid: int) -> str:
        """Why the vehicle came down: what took it out of the search, else how the mission ended."""
        fleet, t = self.fleet, self.fleet.trackers[sysid]
        if sysid in fleet.watchdog.reasons:
            return fleet.watchdog.reasons[sysid]
        if sysid in fleet.lost:
            return "lost"
        if t.armed:
            return "not landed"
        if t.takeoff_s is None:
            return "never took off"
        return "mission complete" if self.outcome is not None else f"brought home: {self.stopped_by}"

    def _vehicle(self, sysid: int) -> dict:
        """One vehicle's flight and battery, on its own clock and from its own reports."""
        t = self.fleet.trackers[sysid]
        first, last = t.battery_first, t.battery_at_landing
        if last is None and t.landed_s is None:
            last = t.battery_remaining  # still up, or lost: its latest report
        used_mah = None
        end_mah = t.consumed_at_landing if t.landed_s is not None else t.consumed_mah
        if t.consumed_first is not None and end_mah is not None:
            used_mah = end_mah - t.consumed_first
        flight = None if t.takeoff_s is None or t.landed_s is None else t.landed_s - t.takeoff_s
        return {
            "landed_reason": self.landed_reason(sysid),
            "battery_start_percent": first,
            "battery_at_landing_percent": t.battery_at_landing,
            "battery_used_percent": None if first is None or last is None else first - last,
            "battery_used_mah": used_mah,
            "battery_capacity_mah": t.capacity_mah,
            "takeoff_s": t.takeoff_s,
            "landed_s": t.landed_s,
            "flight_s": flight,
        }


_LOCAL_PORT = re.compile(r"^vehicle (\d+): .*\(local [\d.]+:(\d+)\)")
MOCK_KEY_ENV = "SITL_MOCK_SIGNING_KEY"
"""How the mock vehicles get the mission's signing key: in their environment, never on a command line
(which any user of the machine can read in the process list)."""


@contextmanager
def mock_vehicles(
    mission_path: str,
    mission: Mission,
    seed: int,
    speedup: float,
    timeout: float = 30.0,
    signing_key: SigningKey | None = None,
) -> Iterator[list[VehicleLink]]:
    """sitl_mock vehicles in a child process, each listening on a port it chooses and prints.

    A child process, not a thread: the vehicles' physics then has a core of its own, and the
    ground station talks to them exactly as to any other MAVLink vehicles. Its stdin is a pipe that
    this process never writes to (``--exit-with-stdin``): the kernel closes it however the planner
    ends, SIGKILL included, and the vehicles stop at its end of file.
    """
    args = [
        sys.executable,
        "-m",
        "sitl_mock",
        "--mission",
        mission_path,
        "--count",
        str(mission.swarm.robots),
        "--speedup",
        f"{speedup:g}",
        "--seed",
        str(seed),
        "--connect",
        "udpin:127.0.0.1:0",
        "--gas-name",
        mission.flight.gas_message,
        "--exit-with-stdin",
    ]
    env = None
    if signing_key is not None:
        args += ["--signing-key-env", MOCK_KEY_ENV]
        env = {**os.environ, MOCK_KEY_ENV: signing_key.secret.hex()}
    # stderr goes to a file, not a pipe: a chatty child can never block on it
    with tempfile.TemporaryFile(mode="w+") as errors:
        # its own session: a Ctrl-C at the terminal must not kill the vehicles the planner brings home;
        # its stdin the lifeline: nothing is written to it, and its end of file means the planner is gone
        child = subprocess.Popen(
            args,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=errors,
            text=True,
            start_new_session=True,
            env=env,
        )
        try:
            yield _read_ports(child, errors, mission.swarm.robots, timeout)
        finally:
            child.terminate()
            try:
                child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
            finally:
                if child.stdin is not None:
                    child.stdin.close()


def _read_ports(
    child: subprocess.Popen[str], errors: IO[str], count: int, timeout: float
) -> list[VehicleLink]:
    """The links to the child's vehicles, from the "(local HOST:PORT)" lines it prints."""
    ports: dict[int, int] = {}
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=_forward_lines, args=(child.stdout, lines), daemon=True).start()
    deadline = time.monotonic() + timeout
    while len(ports) < count:
        try:
            line = lines.get(timeout=max(0.01, deadline - time.monotonic()))
        except queue.Empty:
            line = ""
        if not line or time.monotonic() > deadline:
            child.terminate()
            child.wait(timeout=10)
            errors.seek(0)
            last = (errors.read().strip().splitlines() or [""])[-1]
            raise FleetError(f"the mock vehicles did not start{': ' + last if last else ''}")
        match = _LOCAL_PORT.match(line)
        if match:
            ports[int(match.group(1))] = int(match.group(2))
    return [VehicleLink(f"udpout:127.0.0.1:{port}", sysid) for sysid, port in sorted(ports.items())]


def _forward_lines(stream: IO[str] | None, lines: queue.Queue[str]) -> None:
    """Hand the child's output to the caller line by line; "" marks its end."""
    if stream is not None:
        for line in stream:
            lines.put(line)
    lines.put("")


def fly(
    mission: Mission,
    links: list[VehicleLink],
    seed: int,
    events: Callable[[str], None],
    observer: Callable[[Generation], None] | None = None,
    engine_hook: Callable[[ClassicalCSA], None] | None = None,
    log: MissionLog | LogProcess | None = None,
    signing_key: SigningKey | None = None,
    forwarder: Forwarder | None = None,
) -> FieldResult:
    """Connect, prepare, search with the mission loop, and bring everything home, whatever happens.

    ``planner run --seed S`` draws the engine's numbers exactly as trial 0 of ``planner simulate
    --seed S`` does, so a mission can be compared with its simulation. With a ``log``, every frame
    on every link, every event, every generation and the result go into it (the caller closes it).
    With a ``forwarder`` (``--forward``, opened and closed by the caller) every vehicle frame goes on
    to the operators' stations and what they send goes to the vehicles (planner/mavlink/forward.py).
    """
    engine_rng, _ = trial_streams(seed, 0)
    ids = [v.sysid for v in links]
    engine = make_engine(mission.search_config, mission.area, mission.start, ids, engine_rng)
    if engine_hook is not None:
        engine_hook(engine)
    record_only: Callable[[str], None] = (lambda text: None) if log is None else log.event
    if log is not None:
        events, observer = _logged(log, engine, events, observer)
    fleet = MavlinkFleet(
        links,
        mission.site.origin,
        mission.flight,
        mission.ground_station,
        mission.swarm.speed,
        events,
        signing_key,
        area=mission.area,
        asynchronous=mission.algorithm.dispatch == "asynchronous",
        forwarder=forwarder,
    )
    if signing_key is not None:
        events(f"MAVLink 2 signing on every link ({signing_key})")
    if forwarder is not None:
        where = ", ".join(e.spec.text for e in forwarder.endpoints)
        signed = ": operators' frames must be signed with the mission's key" if forwarder.signed else ""
        events(f"forwarding every vehicle to {where}{signed}")
    if log is not None:
        for sysid, link in fleet.links.items():
            link.sysid, link.tap = sysid, log.tap
    outcome, stopped_by = None, "error"
    ends: dict[int, float] = {}
    deploy = [0.0]

    def timed(g: Generation) -> None:
        if g.targets.generation == 0:
            deploy[0] = g.report.elapsed_s
        ends[g.targets.generation] = deploy[0] + g.search_time_s
        if observer is not None:
            observer(g)

    try:
        with _sigterm_as_interrupt():
            fleet.connect()
            fleet.prepare()
            outcome = run_mission(engine, fleet, mission.stop, observer=timed)
            stopped_by = outcome.stop_reason.value
    except Terminated:
        stopped_by = "terminated"
        events("terminated (SIGTERM): bringing the vehicles home")
    except KeyboardInterrupt:
        stopped_by = "interrupted"
        events("interrupted: bringing the vehicles home")
    except FleetError as exc:
        stopped_by = f"error: {exc}"
        # before the first generation the caller's one error line says it; the log records it here
        (events if ends else record_only)(f"error: {exc}")
    except Exception as exc:  # a fault in the planner itself must not leave vehicles in the air
        stopped_by = f"error: {type(exc).__name__}: {exc}"
        events(f"fatal error, bringing the vehicles home: {traceback.format_exc(limit=8)}")
    finally:
        fleet.close()
    for sysid, link in fleet.links.items():
        if link.rejected:
            events(f"vehicle {sysid}: {link.rejected} incoming frames refused by signing")
    held = sorted(fleet.watchdog.taken)
    if held:
        events(f"vehicle(s) {held} held by the operator at the end: not brought home by the planner")
    result = FieldResult(outcome, engine, fleet, stopped_by, ends)
    (events if result.started else record_only)(f"ground station counters: {json.dumps(fleet.counters())}")
    if log is not None:
        log.result(result.to_dict(mission))
    return result


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like a Ctrl-C so the same path brings the vehicles home."""


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """While the mission flies, SIGTERM raises Terminated (only the main thread can take signals)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _logged(
    log: MissionLog | LogProcess,
    engine: ClassicalCSA,
    events: Callable[[str], None],
    observer: Callable[[Generation], None] | None,
) -> tuple[Callable[[str], None], Callable[[Generation], None]]:
    """The events sink and observer, each also writing to the log (the log first: it is the record)."""

    def logged_event(text: str) -> None:
        log.event(text)
        events(text)

    def logged_observer(g: Generation) -> None:
        log.generation(g, engine)
        if observer is not None:
            observer(g)

    return logged_event, logged_observer


def write_result(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


def engine_summary(engine: ClassicalCSA) -> str:
    territories = getattr(engine, "territories", [])
    best = engine.best
    best_text = "-" if best is None else f"{best[1]:.3g} at ({best[0][0]:.1f}, {best[0][1]:.1f})"
    return f"{len(territories)} sources declared, best {best_text}"
