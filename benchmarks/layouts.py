"""Issue 6: every engine on 20 random layouts; writes the "Random layouts" section of docs/results.md.

    python benchmarks/layouts.py [--layouts 20] [--trials 100] [--seed 1] [--jobs 2] [--scheduler ADDRESS]

The same as ``planner experiment layouts`` run from the repository root (this wrapper changes
to it). Prints the wall time of the whole run; the section quotes it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from planner.cli import main

ROOT = Path(__file__).resolve().parent.parent

if __name__ == "__main__":
    os.chdir(ROOT)
    jobs = [] if "--jobs" in sys.argv else ["--jobs", str(min(2, os.cpu_count() or 1))]
    sys.exit(main(["experiment", "layouts", *jobs, *sys.argv[1:]]))
