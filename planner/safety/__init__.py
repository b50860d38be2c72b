"""Pure checks every target passes before the ground station sends it (no I/O, no clock)."""

from planner.safety.geofence import Fence, FenceResult
from planner.safety.separation import separate

__all__ = ["Fence", "FenceResult", "separate"]
