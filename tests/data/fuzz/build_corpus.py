"""Write the fuzzers' seed corpus, tests/data/fuzz/<protocol>/, from the committed captures.

Run by hand (``.venv/bin/python tests/data/fuzz/build_corpus.py``) when a capture or a
regression input is to change; the files it writes are committed, and the fuzzers of
``bench/`` start from them (see README.md here). Per protocol: the first frames of the good
capture that decode alone, one by one (cut where the frame's sync pattern starts), a
stretch of whole frames from its start, as many bytes of the corrupt capture, and the
inputs that found the bugs of issue 17, minimized by hand to the bytes that mattered.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATA = HERE.parent
sys.path.insert(0, str(DATA.parent / "drivers"))

from frames import PROTOCOLS, STAMP, cut_frames  # noqa: E402

from cslam_drivers.captures import pcap_udp_payloads  # noqa: E402

FRAMES = 3  # single frames per protocol (at most)
STRETCH = 2048  # bytes of the multi-frame stretches

# protocol -> (capture folder, good file, corrupt file)
CAPTURES = {
    "nmea": ("nmea", "good.log", "corrupt.log"),
    "pd0": ("pd0", "good.pd0", "corrupt.pd0"),
    "pd6": ("pd6", "good.txt", "corrupt.txt"),
    "waterlinked": ("waterlinked", "good.jsonl", "corrupt.jsonl"),
    "kvh": ("kvh", "good.bin", "corrupt.bin"),
    "cola-b": ("cola-b", "good.bin", "corrupt.bin"),
    "cola-a": ("cola-a", "good.txt", "corrupt.txt"),
    "mavlink": ("mavlink", "good.bin", "corrupt.bin"),
    "velodyne": ("velodyne", "good.pcap", ""),  # frames are the UDP payloads
}


def _decoder(proto: str):  # type: ignore[no-untyped-def]
    return next(p for p in PROTOCOLS if p.name == proto).decoder()


def _decodes_alone(proto: str, piece: bytes) -> bool:
    dec = _decoder(proto)
    out = dec.feed(piece, STAMP) + dec.flush(STAMP)
    return bool(out) and dec.stats.errors == 0


def _waterlinked_bugs() -> dict[str, bytes]:
    """Issue 17 item 2: a transducer id that is a string, 400 digits in ``vy``, nesting past
    the JSON parser's recursion limit (each raised out of ``feed``)."""
    lines = (DATA / "waterlinked" / "good.jsonl").read_text().splitlines()
    velocity = json.loads(lines[0])
    bad_id = json.loads(lines[0])
    bad_id["transducers"][0]["id"] = "x"
    text = json.dumps(velocity)
    return {
        "bug-transducer-id-string": json.dumps(bad_id).encode() + b"\n",
        "bug-vy-400-digits": text.replace(
            f'"vy": {json.dumps(velocity["vy"])}', '"vy": 1' + "0" * 400
        ).encode()
        + b"\n",
        "bug-deep-nesting": b'{"type": "velocity", "vx": ' + b"[" * 5000 + b"]" * 5000 + b"}\n",
    }


def _stale_length_bugs(proto: str, good_frame: bytes) -> dict[str, bytes]:
    """Issue 17 item 6: a false header with a huge length (line noise) before a good frame,
    which silenced the sensor until that length had arrived."""
    if proto == "pd0":
        return {"bug-false-length-header": b"\x7f\x7f\xfe\xff\x00\x01\x08\x00" + good_frame}
    if proto == "cola-b":
        return {"bug-false-length-header": b"\x02\x02\x02\x02\x00\x10\x00\x00" + good_frame}
    return {}


def build() -> dict[str, dict[str, bytes]]:
    corpus: dict[str, dict[str, bytes]] = {}
    for proto, (folder, good, corrupt) in CAPTURES.items():
        entries: dict[str, bytes] = {}
        if proto == "velodyne":
            frames = [d.payload for d in pcap_udp_payloads(DATA / folder / good)]
        else:
            decoder = next(p for p in PROTOCOLS if p.name == proto).decoder
            frames = cut_frames(proto, (DATA / folder / good).read_bytes(), decoder)
        if proto != "velodyne":
            # Whole frames from the start, at least STRETCH bytes (or all of them).
            stretch = b""
            for frame in frames:
                if len(stretch) >= STRETCH:
                    break
                stretch += frame
            entries[f"{folder}-{good}-stretch"] = stretch
            entries[f"{folder}-{corrupt}-stretch"] = (DATA / folder / corrupt).read_bytes()[
                : len(stretch)
            ]
        frames = [f for f in frames if _decodes_alone(proto, f)]
        assert frames, proto
        for k, frame in enumerate(frames[:FRAMES]):
            entries[f"{folder}-{good}-frame{k}"] = frame
        if proto == "waterlinked":
            entries.update(_waterlinked_bugs())
        entries.update(_stale_length_bugs(proto, frames[0]))
        corpus[proto] = entries
    return corpus


def main() -> int:
    corpus = build()
    total = 0
    for proto, entries in corpus.items():
        folder = HERE / proto
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir()
        for name, data in entries.items():
            (folder / name).write_bytes(data)
            total += len(data)
        print(f"{proto}: {len(entries)} entries, {sum(map(len, entries.values()))} B")
    print(f"total {total} B")
    return 0


if __name__ == "__main__":
    sys.exit(main())
