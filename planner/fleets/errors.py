"""What ends a MAVLink mission early, as exceptions the mission's caller turns into one clear line."""


class FleetError(RuntimeError):
    """The fleet cannot start the mission (a vehicle never answered, never armed, ...)."""


class MostVehiclesLost(FleetError):
    """The ground station lost the link to most vehicles: the mission ends, the reachable go home."""
