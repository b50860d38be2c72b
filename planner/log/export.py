"""``planner log export --tlog``: the logged MAVLink stream in the telemetry-log format.

A tlog is what MAVProxy and Mission Planner record: each frame preceded by its time as a big-endian
64-bit count of microseconds since the Unix epoch. Both directions go in, in time order, as MAVProxy
records them; pymavlink's ``mavlink_connection("x.tlog")`` and its tools read the result.
"""

from __future__ import annotations

import struct
from pathlib import Path

from planner.log.reader import LogIncomplete, LogStream, iter_frames
from planner.log.writer import LogError


def export_tlog(source: str | Path, target: str | Path) -> int:
    """Write every logged frame of ``source`` to ``target``; returns the number of frames."""
    stream = LogStream(source)
    frames = sorted(iter_frames(stream), key=lambda f: f.log_ns)  # stable: file order at equal times
    try:
        with Path(target).open("wb") as out:
            for frame in frames:
                out.write(struct.pack(">Q", frame.log_ns // 1000))
                out.write(frame.data)
    except OSError as exc:
        raise LogError(f"{target}: cannot write ({exc.strerror or exc})") from None
    if stream.truncated:
        raise LogIncomplete(
            f"{source}: {'damaged' if stream.damaged else 'incomplete'} log: {stream.problem}; "
            f"wrote the {len(frames)} frames read before it to {target}"
        )
    return len(frames)
