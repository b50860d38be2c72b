"""A MAVLink 2 software copter that imitates ArduCopter 4.x for a ground station, with a plume-backed
gas sensor and time acceleration. See docs/sitl_mock.md for what it imitates and where it deviates."""
