"""The MAVLink layer: turns targets into messages and messages into readings.

MAVLink 2 is selected here, before pymavlink's mavutil is first imported anywhere in the planner.
"""

import os

os.environ.setdefault("MAVLINK20", "1")
