"""The MAVLink layer: turns targets into messages and messages into readings.

This package is imported before any of its modules, so setting MAVLINK20 here selects MAVLink 2
for pymavlink's mavutil in all of them.
"""

import os

os.environ.setdefault("MAVLINK20", "1")
