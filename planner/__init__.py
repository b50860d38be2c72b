"""Ground-station planner that locates gas sources with a swarm (Wu & Wang's improved cuckoo search)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("odour-planner")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
