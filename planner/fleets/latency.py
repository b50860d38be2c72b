"""The ground station's own delays, on the wall clock: what the vehicles wait for it.

Everything a vehicle does is measured on its own clock; these are the exceptions, because they
measure the ground station itself. At speed-up S a millisecond of its thinking is S milliseconds
of the vehicles hovering, so on a busy machine these figures say how much of a mission's time is
the ground station's (issue 14), and how many vehicles one ground station can drive (issue 18).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

KINDS = {
    "report_to_targets": "from a report (the last nest reading a generation waited for) to the next "
    "targets all sent: the engine, the log record and the safety checks",
    "reading_to_target": "from a vehicle's nest reading seen to its next target sent (synchronous: "
    "includes waiting for the generation's slowest vehicle)",
    "target_to_confirmation": "from a target sent to the vehicle's telemetry showing it holds it "
    "(includes the vehicle's 2 Hz POSITION_TARGET_GLOBAL_INT stream)",
}


class Latencies:
    """Wall-clock spans by kind; percentiles in milliseconds for the result JSON."""

    def __init__(self) -> None:
        self._spans: dict[str, list[float]] = defaultdict(list)

    def add(self, kind: str, seconds: float) -> None:
        if kind not in KINDS:
            raise KeyError(f"unknown latency {kind!r}")
        self._spans[kind].append(max(0.0, seconds))

    def summary(self) -> dict[str, dict[str, float | int]]:
        """``{kind: {"count", "p50_ms", "p99_ms", "max_ms"}}`` for each kind measured."""
        out: dict[str, dict[str, float | int]] = {}
        for kind, spans in self._spans.items():
            ms = np.asarray(spans) * 1e3
            p50, p99 = np.percentile(ms, [50, 99])
            out[kind] = {
                "count": len(spans),
                "p50_ms": round(float(p50), 3),
                "p99_ms": round(float(p99), 3),
                "max_ms": round(float(ms.max()), 3),
            }
        return out
