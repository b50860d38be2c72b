"""What MAVLink 2 signing costs per frame in pymavlink: packing and parsing, signed against unsigned.

    python benchmarks/signing_cost.py [--frames 20000] [--repeats 7]

Packs ``--frames`` GLOBAL_POSITION_INT frames (the commonest telemetry message) with one codec and
parses them with another, with signing off and on (``planner.mavlink.signing``: one signature and
one replay-table check per frame), several times each; prints the medians in microseconds per
frame and the ratios. No sockets: this is the CPU cost the ground station and sitl_mock pay.
"""

from __future__ import annotations

import argparse
import statistics
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from planner.mavlink import signing
from planner.mavlink.signing import SigningKey

KEY = SigningKey.from_passphrase("benchmark")


def codecs(signed: bool) -> tuple[mavlink2.MAVLink, mavlink2.MAVLink]:
    sender = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    receiver = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    receiver.robust_parsing = True
    if signed:
        signing.enable(sender, KEY, 1)
        signing.enable(receiver, KEY, 2)
    return sender, receiver


def one_run(frames: int, signed: bool) -> tuple[float, float]:
    """Seconds per frame to pack, and to parse (checking that every frame was accepted)."""
    sender, receiver = codecs(signed)
    msg = mavlink2.MAVLink_global_position_int_message(
        1000, -353632621, 1491652374, 584090, 10000, 1, 2, 3, 900
    )
    t = time.perf_counter()
    data = []
    for _ in range(frames):
        signing.advance(sender)
        data.append(msg.pack(sender))
        sender.seq = (sender.seq + 1) % 256
    pack_s = time.perf_counter() - t
    t = time.perf_counter()
    parsed = [m for d in data for m in receiver.parse_buffer(d) or []]
    parse_s = time.perf_counter() - t
    bad = sum(m.get_type() == "BAD_DATA" for m in parsed)
    if len(parsed) != frames or bad:
        raise SystemExit(f"signed={signed}: {len(parsed)} parsed, {bad} refused, of {frames}")
    return pack_s / frames, parse_s / frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    results: dict[bool, list[tuple[float, float]]] = {False: [], True: []}
    for _ in range(args.repeats):
        for signed in (False, True):
            results[signed].append(one_run(args.frames, signed))
    med = {s: [statistics.median(x[k] for x in results[s]) * 1e6 for k in (0, 1)] for s in results}
    print(f"{args.frames} GLOBAL_POSITION_INT frames, medians of {args.repeats} runs, us per frame:")
    for k, what in enumerate(("pack", "parse")):
        print(
            f"  {what:5}  unsigned {med[False][k]:6.2f}  signed {med[True][k]:6.2f}  "
            f"ratio {med[True][k] / med[False][k]:.2f}x"
        )


if __name__ == "__main__":
    main()
