"""Fuzz the MAVLink parser and stream decoder: 100 000+ random and mutated inputs.

Every input is either random bytes or a valid frame (packed by pymavlink, or an entry of
the committed seed corpus tests/data/fuzz/mavlink/: real frames, stretches of the good and
corrupt test captures) with bit flips, replaced, inserted or dropped bytes, or truncation,
alone or between good frames; the corpus entries also run unmutated, first. The pure
parser may only raise ParseError; the stream decoder may never raise, and the good frame
that follows each bad input must be decoded (resynchronization within one frame), except when
the bad input plus the good frame's first bytes are themselves a valid frame ("swallowed").

    .venv/bin/python bench/fuzz_mavlink.py [N] [SEED] [CORPUS_DIR]
"""

from __future__ import annotations

import random
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as apm

from cslam_drivers.framing import ParseError
from cslam_drivers.mavlink import MavlinkFramer, parse_mavlink

CORPUS = Path(__file__).resolve().parents[1] / "tests" / "data" / "fuzz" / "mavlink"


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
    folder = Path(sys.argv[3]) if len(sys.argv) > 3 else CORPUS
    corpus = [p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()]
    mav = apm.MAVLink(None, srcSystem=1, srcComponent=1)
    parse_errors = parsed = delayed = 0
    framer = MavlinkFramer()
    feeds: list[tuple[bytes, bytes]] = []  # (bad input, good marker frame after it)
    decoded: list[list[bytes]] = []  # frames each feed produced
    t0 = time.perf_counter()
    for k in range(n):
        if k < len(corpus):
            bad = corpus[k]
        elif rng.random() < 0.3:
            bad = rng.randbytes(rng.randint(0, 300))
        elif corpus and rng.random() < 0.3:
            bad = mutate(rng, rng.choice(corpus))
        else:
            bad = mutate(rng, good_frame(rng, mav))
        try:
            parse_mavlink(bad)
            parsed += 1  # a mutation that kept a valid frame (e.g. truncation to nothing new)
        except ParseError:
            parse_errors += 1
        marker = good_frame(rng, mav)
        feeds.append((bad, marker))
        frames = framer.feed(bad + marker)
        decoded.append([f.raw for f in frames])
        if not frames or frames[-1].raw != marker:
            delayed += 1
    decoded[-1] += [f.raw for f in framer.flush()]
    dt = time.perf_counter() - t0
    # Every good frame after a bad input must come out, with its own feed or, behind a false
    # start (at most one frame length, 280 bytes, of later input), a few feeds on. The one
    # loss no decoder can avoid: a bad input that is a valid frame missing bytes which the
    # marker's first bytes supply again (a frame truncated just before a 0xFE/0xFD byte);
    # the valid frame is decoded and takes the marker's magic byte with it ("swallowed").
    lost = swallowed = 0
    for k, (bad, marker) in enumerate(feeds):
        later = [raw for j in range(k, min(k + 9, len(feeds))) for raw in decoded[j]]
        if marker in later:
            continue
        stream = bad + marker
        if any(0 <= (p := stream.find(raw)) < len(bad) < p + len(raw) for raw in decoded[k]):
            swallowed += 1
        else:
            lost += 1
    print(
        f"{'inputs':>8} {'ParseError':>10} {'valid':>5} {'lost':>5} {'swallowed':>9} "
        f"{'delayed':>7} {'inputs/s':>8}"
    )
    print(
        f"{n:>8} {parse_errors:>10} {parsed:>5} {lost:>5} {swallowed:>9} {delayed:>7} "
        f"{n / dt:>8.0f}"
    )
    print(f"seed corpus: {len(corpus)} entries from {folder}")
    s = framer.stats
    print(f"decoder: {s.frames} frames, {s.errors} errors {s.error_kinds}, {s.resyncs} resyncs")
    # "delayed": a bad input ended in a false frame start claiming more bytes than were
    # there, so the good frame came out with the next input, once the false start failed.
    return 1 if lost else 0


if __name__ == "__main__":
    sys.exit(main())
