"""``planner replay``: a log's mission summary, and the deterministic re-run that checks it.

The re-run builds the engine exactly as ``planner run`` did (the logged mission file, seed and
vehicle order; ``trial_streams(seed, 0)``) and flies it through ``run_mission`` with a
``ReplayFleet`` that answers with the logged positions and readings.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from dataclasses import dataclass
from typing import Any

from planner.engine import make_engine
from planner.experiments.montecarlo import trial_streams
from planner.fleets.replay import Diverged, Divergence, LogExhausted, ReplayFleet
from planner.log import records as r
from planner.log.generations import GenerationLog
from planner.log.reader import LogContents
from planner.log.writer import LogError
from planner.loop import run_mission
from planner.mission import Mission, MissionError
from planner.mission.load import parse_mission_text


def logged_mission(log: LogContents) -> Mission:
    """The mission the log was flown with, from its attachment."""
    if log.mission_text is None or log.run is None:
        raise LogError(f"{log.path}: the log holds no mission file or run record: cannot replay it")
    try:
        mission = parse_mission_text(log.mission_text, f"{log.path}:{r.MISSION_ATTACHMENT}")
    except MissionError as exc:
        raise LogError(f"{log.path}: the logged mission file does not load ({exc})") from None
    algorithm = _logged_section(log, "algorithm")
    mission = as_flown_before_evidence(mission, _logged_section(log, "stop"), algorithm)
    dispatch = algorithm.get("dispatch")
    if dispatch in ("synchronous", "asynchronous") and dispatch != mission.algorithm.dispatch:
        # flown with ``planner run --dispatch``: the mission file says otherwise
        mission = dataclasses.replace(
            mission, algorithm=dataclasses.replace(mission.algorithm, dispatch=dispatch)
        )
    return mission


def as_flown_before_evidence(mission: Mission, stop: dict[str, Any], algorithm: dict[str, Any]) -> Mission:
    """A log from before the evidence stop rule: its stall rule, b/2 coverage cells, no detours."""
    if "rule" not in stop:
        mission = dataclasses.replace(mission, stop=dataclasses.replace(mission.stop, rule="stall"))
    cfg = mission.algorithm
    if "coverage_cell" not in algorithm.get("extensions", {}) and cfg.extensions.coverage_cell is None:
        extensions = dataclasses.replace(
            cfg.extensions, coverage_cell=cfg.territory_side / 2, coverage_detour=False
        )
        mission = dataclasses.replace(mission, algorithm=dataclasses.replace(cfg, extensions=extensions))
    return mission


def _logged_section(log: LogContents, name: str) -> dict[str, Any]:
    """One section of the mission as the run resolved it (empty for logs without it)."""
    try:
        value = json.loads(log.parameters.get(name, "{}"))
    except (TypeError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def summary(log: LogContents) -> dict[str, Any]:
    """Site, vehicles, duration, generations, distance, sources, link losses, message counts."""
    site = None
    if log.mission_text is not None and log.run is not None:
        try:
            site = logged_mission(log).site.name
        except LogError:
            site = None
    last = log.generations[-1] if log.generations else None
    lost_events = [e for e in log.events if ": lost" in e]
    per_type: Counter[str] = Counter()
    frames = {"in": 0, "out": 0}
    for c in log.channels:
        decoded = r.parse_decoded_topic(c.topic)
        if decoded is not None:
            per_type[f"{decoded[2]} {decoded[1]}"] += c.messages
        framed = r.parse_frame_topic(c.topic)
        if framed is not None:
            frames[framed[1]] += c.messages
    result = log.result or {}
    return {
        "log": str(log.path),
        "complete": not log.truncated,
        "truncated": log.truncated,
        "damaged": log.damaged,
        "problem": log.problem,
        "planner": log.library,
        "site": site,
        "seed": None if log.run is None else log.run.seed,
        "vehicles": [] if log.run is None else list(log.run.vehicles),
        "duration_s": round(log.duration_s, 3),
        "generations": len(log.generations),
        "search_time_s": None if last is None else last.search_time_s,
        "distance_m": log.generations.distance_m()
        if isinstance(log.generations, GenerationLog)
        else sum(sum(g.distances) for g in log.generations),
        "stopped_by": result.get("stopped_by"),
        "sources": [] if last is None else list(last.declared_sources),
        "vehicles_lost": result.get("vehicles_lost"),
        "link_losses": lost_events,
        "frames": frames,
        "messages": log.message_count,
        "message_counts": dict(sorted(per_type.items())),
    }


def incomplete_message(log: LogContents) -> str:
    """One line for a truncated or damaged log: what is wrong and what could still be read."""
    frames = {"in": 0, "out": 0}
    for c in log.channels:
        framed = r.parse_frame_topic(c.topic)
        if framed is not None:
            frames[framed[1]] += c.messages
    return (
        f"{log.path}: {'damaged' if log.damaged else 'incomplete'} log: {log.problem}; read "
        f"{len(log.generations)} generations, {frames['in']} frames received and {frames['out']} sent "
        "before it (planner log recover writes an indexed copy of what is readable)"
    )


@dataclass(frozen=True)
class Verification:
    generations: int
    """Logged generations reproduced."""
    divergence: Divergence | None
    note: str

    @property
    def ok(self) -> bool:
        return self.divergence is None


def verify(log: LogContents) -> Verification:
    """Re-run the engine on the logged readings; the first target that differs is the divergence."""
    mission = logged_mission(log)
    assert log.run is not None
    engine_rng, _ = trial_streams(log.run.seed, 0)
    ids = list(log.run.vehicles)
    engine = make_engine(mission.search_config, mission.area, mission.start, ids, engine_rng)
    fleet = ReplayFleet(log.generations)
    note = ""
    try:
        outcome = run_mission(engine, fleet, mission.stop)
    except Diverged as exc:
        return Verification(fleet.flown, exc.divergence, "")
    except LogExhausted:
        note = "the log ends here; the re-run would go on" if log.truncated or _interrupted(log) else ""
        if not note:
            g = len(log.generations)
            return Verification(
                fleet.flown,
                Divergence(g, None, "generations", f"mission ended after {g}", "the re-run goes on"),
                "",
            )
    else:
        note = f"stopped: {outcome.stop_reason.value}"
        if fleet.flown < len(log.generations):
            extra = log.generations[fleet.flown]
            return Verification(
                fleet.flown,
                Divergence(
                    extra.generation,
                    None,
                    "generations",
                    "the mission went on",
                    f"stopped ({outcome.stop_reason.value})",
                ),
                "",
            )
    return Verification(fleet.flown, None, note)


def _interrupted(log: LogContents) -> bool:
    stopped = (log.result or {}).get("stopped_by", "")
    return log.result is None or stopped == "interrupted" or stopped.startswith("error")
