"""Fuzz the MAVLink parser and stream decoder: 100 000+ random and mutated inputs.

Every input is either random bytes or a valid frame (packed by pymavlink) with bit flips,
replaced, inserted or dropped bytes, or truncation, alone or between good frames. The pure
parser may only raise ParseError; the stream decoder may never raise, and the good frame
that follows each bad input must be decoded (resynchronization within one frame).

    .venv/bin/python bench/fuzz_mavlink.py [N] [SEED]
"""

from __future__ import annotations

import random
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as apm

from cslam_drivers.framing import ParseError
from cslam_drivers.mavlink import MavlinkFramer, parse_mavlink


def good_frame(rng: random.Random, mav: apm.MAVLink) -> bytes:
    msg = apm.MAVLink_attitude_message(
        rng.randrange(1 << 32), *(rng.uniform(-3.2, 3.2) for _ in range(6))
    )
    return bytes(msg.pack(mav, force_mavlink1=rng.random() < 0.3))


def mutate(rng: random.Random, data: bytes) -> bytes:
    out = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        if not out:
            break
        i = rng.randrange(len(out))
        op = rng.randrange(5)
        if op == 0:
            out[i] ^= 1 << rng.randrange(8)
        elif op == 1:
            out[i] = rng.randrange(256)
        elif op == 2:
            del out[i:]
        elif op == 3:
            out.insert(i, rng.randrange(256))
        else:
            del out[i]
    return bytes(out)


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
    rng = random.Random(int(sys.argv[2]) if len(sys.argv) > 2 else 1)
    mav = apm.MAVLink(None, srcSystem=1, srcComponent=1)
    parse_errors = parsed = delayed = 0
    framer = MavlinkFramer()
    markers: list[bytes] = []
    decoded: list[bytes] = []
    t0 = time.perf_counter()
    for _ in range(n):
        bad = (
            rng.randbytes(rng.randint(0, 300))
            if rng.random() < 0.3
            else mutate(rng, good_frame(rng, mav))
        )
        try:
            parse_mavlink(bad)
            parsed += 1  # a mutation that kept a valid frame (e.g. truncation to nothing new)
        except ParseError:
            parse_errors += 1
        marker = good_frame(rng, mav)
        markers.append(marker)
        frames = framer.feed(bad + marker)
        decoded += [f.raw for f in frames]
        if not frames or frames[-1].raw != marker:
            delayed += 1
    decoded += [f.raw for f in framer.flush()]
    dt = time.perf_counter() - t0
    # Every good frame after a bad input must come out, in order: a subsequence check.
    it = iter(decoded)
    found = sum(1 for m in markers if any(m == d for d in it))
    lost = n - found
    print(
        f"{'inputs':>8} {'ParseError':>10} {'valid':>5} {'lost':>5} {'delayed':>7} {'inputs/s':>8}"
    )
    print(f"{n:>8} {parse_errors:>10} {parsed:>5} {lost:>5} {delayed:>7} {n / dt:>8.0f}")
    s = framer.stats
    print(f"decoder: {s.frames} frames, {s.errors} errors {s.error_kinds}, {s.resyncs} resyncs")
    # "delayed": a bad input ended in a false frame start claiming more bytes than were
    # there, so the good frame came out with the next input, once the false start failed.
    return 1 if lost else 0


if __name__ == "__main__":
    sys.exit(main())
