"""The flight log: every MAVLink exchange of ``planner run`` and the planner's own record, in MCAP.

``records`` (layout and schemas), ``writer`` (MissionLog), ``reader`` (complete or truncated logs),
``recover`` (an indexed copy of a truncated log), ``replay`` (summary and deterministic re-run).
See docs/logging.md.
"""

from planner.log.writer import LogError, MissionLog

__all__ = ["LogError", "MissionLog"]
