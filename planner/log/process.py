"""The flight log written by a child process: logging must not slow the ground station down.

Decoding, JSON and MCAP cost about 30 µs a frame; 50 sped-up mock vehicles send some 20,000 frames a
second, and the ground station, one Python thread, cannot spend that and still keep up with its
vehicles (measured: the paper's 50-vehicle mission failed to arm with the log written in-process).
Here the ground station only appends each frame to a list; a thread ships the lists down a pipe to
a writer process, which runs ``MissionLog``. The writer ignores Ctrl-C (the terminal sends it to
the whole process group; the planner decides what a Ctrl-C means) and finishes the file when the
planner closes the log or dies (end of file on the pipe), so even a SIGKILLed planner leaves a
complete log but for what had not yet left it: a tenth of a second or so on a machine with a core
to spare; on a starved one the writer falls seconds behind and a SIGKILL takes that backlog.
"""

from __future__ import annotations

import multiprocessing
import queue
import signal
import sys
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path
from types import TracebackType
from typing import Any

from planner.engine import ClassicalCSA
from planner.log import records as r
from planner.log.writer import FLUSH_S, LogError, MissionLog, generation_record, site_geojson
from planner.loop import Generation
from planner.mission.schema import Mission

BATCH_FRAMES = 200
BATCH_S = 0.05
CLOSE_TIMEOUT_S = 60.0


class LogProcess:
    """``MissionLog``'s interface (tap, event, generation, result, close), written by a child process."""

    def __init__(
        self, path: Path, mission: Mission, mission_text: str, info: r.RunInfo, flush_s: float = FLUSH_S
    ) -> None:
        self.path = path
        self.mission = mission
        try:  # fail here, in one line, rather than in the child
            path.parent.mkdir(parents=True, exist_ok=True)
            path.open("wb").close()
        except OSError as exc:
            raise LogError(f"{path}: cannot write the log ({exc.strerror or exc})") from None
        ctx = multiprocessing.get_context("spawn")
        reader, self._conn = ctx.Pipe(duplex=False)
        self._process = ctx.Process(
            target=_serve,
            args=(reader, path, mission, mission_text, info, flush_s),
            name="planner-log-writer",
            daemon=False,
        )
        self._process.start()
        reader.close()  # the child's end: when the planner's end closes, the child sees end of file
        self._outbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._feeder = threading.Thread(target=self._feed, name="planner-log-feeder", daemon=True)
        self._feeder.start()
        self._batch: list[tuple[str, int, bytes, float]] = []
        self._shipped = time.monotonic()
        self._lock = threading.Lock()
        self.closed = False
        self.failed: str | None = None

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def _feed(self) -> None:
        while True:
            item = self._outbox.get()
            if item is None:
                return
            try:
                self._conn.send(item)
            except (OSError, ValueError) as exc:  # the writer died: the mission goes on without its log
                self.failed = f"the log writer stopped ({exc})"
                return

    def _ship(self) -> None:
        if self._batch:
            self._outbox.put(("frames", self._batch))
            self._batch = []
        self._shipped = time.monotonic()

    def tap(self, direction: str, sysid: int, frame: bytes, wall_s: float) -> None:
        with self._lock:
            if self.closed:
                return
            self._batch.append((direction, sysid, frame, wall_s))
            if len(self._batch) >= BATCH_FRAMES or time.monotonic() - self._shipped >= BATCH_S:
                self._ship()

    def _send(self, item: tuple[Any, ...]) -> None:
        with self._lock:
            if not self.closed:
                self._ship()  # frames first: the log keeps the order things happened in
                self._outbox.put(item)

    def event(self, text: str) -> None:
        self._send(("event", text, time.time_ns()))

    def generation(self, g: Generation, engine: ClassicalCSA) -> None:
        record = generation_record(g, engine, self.mission).to_json()
        self._send(("generation", record, site_geojson(self.mission, engine), time.time_ns()))

    def result(self, data: dict[str, Any]) -> None:
        self._send(("result", data, time.time_ns()))

    def close(self) -> None:
        """Hand over what is left, let the writer finish the file, and wait for it (bounded)."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            self._ship()
            self._outbox.put(None)
        self._feeder.join(CLOSE_TIMEOUT_S)
        self._conn.close()
        self._process.join(CLOSE_TIMEOUT_S)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(10.0)
            self.failed = self.failed or f"the log writer did not finish within {CLOSE_TIMEOUT_S:g} s"
        elif self._process.exitcode != 0:
            self.failed = self.failed or f"the log writer failed (exit status {self._process.exitcode})"
        if self.failed:
            print(f"planner: warning: {self.path}: {self.failed}", file=sys.stderr)

    def __enter__(self) -> LogProcess:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _serve(
    conn: Connection, path: Path, mission: Mission, mission_text: str, info: r.RunInfo, flush_s: float
) -> None:
    """The writer process: everything that comes down the pipe goes into the MCAP file."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with MissionLog(path, mission, mission_text, info, flush_s=flush_s) as log:
        while True:
            try:
                if not conn.poll(flush_s):
                    log.flush()  # a quiet spell: what is pending goes to the OS
                    continue
                item = conn.recv()
            except (EOFError, OSError):
                return  # the planner closed the log or died: finish the file
            kind = item[0]
            if kind == "frames":
                for direction, sysid, frame, wall_s in item[1]:
                    log.tap(direction, sysid, frame, wall_s)
            elif kind == "event":
                log.event(item[1], item[2])
            elif kind == "generation":
                log.generation_json(item[1], item[2], item[3])
            elif kind == "result":
                log.result(item[1], item[2])
