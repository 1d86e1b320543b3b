"""Cut the small captures in tests/data/<format>/ and make their corrupt twins.

Run by hand (``python tests/data/cut_captures.py``, with the recordings at
``$CSLAM_SHARED_DATA`` or ``../shared/data``) when a capture is to change; the files it
writes are committed and the tests read only them. Every cut is a byte range of a recording
whose licence is permissive (named in each folder's SOURCE.md); every corruption is a
fixed list of mutations (flipped bits, cut frames, garbage between frames), so the corrupt
files and the counts the tests expect of them come out the same on every run.
"""

from __future__ import annotations

import os
import struct
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "drivers"))

from frames import cola_a_from_cola_b  # noqa: E402

from cslam_drivers.captures import pcap_udp_payloads  # noqa: E402
from cslam_drivers.fog.protocol import encode_kvh  # noqa: E402
from cslam_drivers.laser.sick import sick_capture_payloads  # noqa: E402
from cslam_drivers.mavlink.tlog import iter_tlog  # noqa: E402

# Between frames: bytes that start no frame of any format here (no $ ! : { STX 7F FD FE).
GARBAGE = b"\x00\xff JUNK \x07\x13"


def shared() -> Path:
    return Path(os.environ.get("CSLAM_SHARED_DATA", HERE.parents[2] / "shared" / "data"))


def write(fmt: str, name: str, data: bytes) -> None:
    folder = HERE / fmt
    folder.mkdir(exist_ok=True)
    (folder / name).write_bytes(data)
    print(f"{fmt}/{name}: {len(data)} B")


def flip(data: bytes, offset: int, bit: int = 0) -> bytes:
    out = bytearray(data)
    out[offset] ^= 1 << bit
    return bytes(out)


def nmea() -> None:
    """hemi.log whole, and its corrupt twin from the sentences gpsfake feeds (comments off):
    one HDT with a flipped bit (checksum), one VTG cut after 10 bytes with its line end
    (the next ``$`` restarts), GARBAGE between two sentences."""
    log = (shared() / "nmea_gpsd_logs" / "hemi.log").read_bytes()
    write("nmea", "good.log", log)
    write("nmea", "good.log.chk", (shared() / "nmea_gpsd_logs" / "hemi.log.chk").read_bytes())
    lines = [ln for ln in log.splitlines(keepends=True) if not ln.startswith(b"#")]
    hdt = next(i for i, ln in enumerate(lines) if i > 100 and ln.startswith(b"$GPHDT,2"))
    vtg = next(i for i, ln in enumerate(lines) if i > 300 and ln.startswith(b"$GPVTG"))
    lines[hdt] = flip(lines[hdt], 8)
    lines[vtg] = lines[vtg][:10]
    lines.insert(500, GARBAGE)
    print(f"nmea: HDT line {hdt} flipped, VTG line {vtg} cut, garbage before line 500")
    write("nmea", "corrupt.log", b"".join(lines))


def pd0() -> None:
    """The first four ensembles of an Explorer DVL file and their OOI records; the corrupt
    twin: a flipped bit in ensemble 2, GARBAGE between ensembles 3 and 4, and the first 100
    bytes of ensemble 1 after the last (an ensemble cut by the end of the stream)."""
    root = shared() / "rdi_pd0" / "ooi_glider_explorer_dvl"
    data = (root / "LA101636_20.PD0").read_bytes()
    size = int.from_bytes(data[2:4], "little") + 2
    ens = [data[i * size : (i + 1) * size] for i in range(4)]
    assert all(e[:2] == b"\x7f\x7f" for e in ens)
    write("pd0", "good.pd0", b"".join(ens))
    lines = (root / "LA101636_20.yml").read_bytes().splitlines(keepends=True)
    fifth = lines.index(b"  - _index: 5\n")
    write("pd0", "good.yml", b"".join(lines[:fifth]))
    # None of the files with an OOI record has bottom track: eight bottom-track ensembles of
    # another dive of the same glider, checked by hand (their fields at the RDI offsets).
    dive = (root / "LA100204.PD0").read_bytes()
    pos, starts = 0, []
    while pos < len(dive):
        n = int.from_bytes(dive[pos + 2 : pos + 4], "little") + 2
        starts.append((pos, n))
        pos += n
    with_bt = [(p, n) for p, n in starts if n > 446]
    first = next(
        i
        for i in range(len(with_bt))
        if with_bt[i + 7][0] - with_bt[i][0] == sum(n for _, n in with_bt[i : i + 7])
    )
    lo, hi = with_bt[first][0], with_bt[first + 7][0] + with_bt[first + 7][1]
    print(f"pd0 bottom track: LA100204.PD0 bytes {lo}..{hi}")
    write("pd0", "good_bottom_track.pd0", dive[lo:hi])
    bad = flip(ens[1], 300, 3)
    write("pd0", "corrupt.pd0", ens[0] + bad + ens[2] + GARBAGE + ens[3] + ens[0][:100])


def kvh() -> None:
    """No permissive KVH recording: 250 frames from encode_kvh, delta-angle output in
    radians at 1 kHz of a 0.5 rad/s turn about z, 1 g on z, counter from 120 (it wraps),
    25 degrees. Corrupt: a bit flipped in frame 50, frames 100-104 dropped, GARBAGE
    before frame 150, frame 200 cut to 20 bytes."""
    frames = [
        encode_kvh((0.0, 0.0, 0.0005), (0.0, 0.0, 1.0), 0x77, (120 + i) % 128, 25)
        for i in range(250)
    ]
    write("kvh", "good.bin", b"".join(frames))
    bad = list(frames)
    bad[50] = flip(bad[50], 10, 5)
    bad[150] = GARBAGE + bad[150]
    bad[200] = bad[200][:20]
    del bad[100:105]
    write("kvh", "corrupt.bin", b"".join(bad))


def sick() -> None:
    """The first three scans of the LMS111 capture (the scanner's telegrams, in order),
    CoLa-B as sent and CoLa-A re-encoded from them; corrupt twins: a flipped payload bit in
    scan 2 (CoLa-B checksum) or a non-hex token (CoLa-A), GARBAGE before scan 3, scan 1's
    first 50 bytes at the end."""
    payloads = sick_capture_payloads(shared() / "sick_cola" / "20210302_lms111.pcapng.json")
    scans = [p for _, p in payloads if p[8:23] == b"sSN LMDscandata"][:3]
    write("cola-b", "good.bin", b"".join(scans))
    write(
        "cola-b", "corrupt.bin", scans[0] + flip(scans[1], 200) + GARBAGE + scans[2] + scans[0][:50]
    )
    ascii_scans = [cola_a_from_cola_b(s) for s in scans]
    write("cola-a", "good.txt", b"".join(ascii_scans))
    tokens = ascii_scans[1].split(b" ")
    tokens[40] = b"ZZ"  # inside DIST1's values
    bad = b" ".join(tokens)
    write(
        "cola-a",
        "corrupt.txt",
        ascii_scans[0] + bad + GARBAGE + ascii_scans[2] + ascii_scans[0][:50],
    )


def velodyne() -> None:
    """The pcap's global header and first 14 records (13 data packets, the position packet
    at index 3); the corrupt twin is their UDP payloads as one stream with block 5's flag of
    the packet at index 5 broken, GARBAGE after the one at 7, the one at 12 cut to 600
    bytes."""
    path = shared() / "velodyne_pcap" / "velodyne_vlp16.pcap"
    raw = path.read_bytes()
    end = 24
    for _ in range(14):
        (incl,) = struct.unpack_from("<I", raw, end + 8)
        end += 16 + incl
    write("velodyne", "good.pcap", raw[:end])
    grams = [d.payload for d in pcap_udp_payloads(path)][:14]
    assert [len(g) for g in grams].count(512) == 1
    bad = list(grams)
    assert len(grams[3]) == 512
    bad[5] = flip(bad[5], 5 * 100 + 1, 0)  # FF EE -> FF EF
    bad[7] = bad[7] + GARBAGE
    bad[12] = bad[12][:600]
    write("velodyne", "corrupt.bin", b"".join(bad))


def dvl_text() -> None:
    """PD6 and Water Linked have no public capture: their good files are hand-written
    (see SOURCE.md). Corrupt PD6: a bad number in the first BI line, GARBAGE before the
    second burst. Corrupt Water Linked: the first report cut in the middle of a value (its
    line ends there), GARBAGE before the third report's ``{``."""
    lines = (HERE / "pd6" / "good.txt").read_bytes().splitlines(keepends=True)
    bi = next(i for i, ln in enumerate(lines) if ln.startswith(b":BI"))
    lines[bi] = lines[bi].replace(b"+24", b"+2x4")
    second = [i for i, ln in enumerate(lines) if ln.startswith(b":SA")][1]
    lines[second] = GARBAGE + lines[second]
    write("pd6", "corrupt.txt", b"".join(lines))
    reports = (HERE / "waterlinked" / "good.jsonl").read_bytes().splitlines(keepends=True)
    reports[0] = reports[0][:40] + b"\n"
    reports[2] = GARBAGE + reports[2]
    write("waterlinked", "corrupt.jsonl", b"".join(reports))


def gpsd_json() -> None:
    """gpsd's JSON is recorded from Debian's gpsd (see SOURCE.md), not cut here. Corrupt: the
    first TPV with a position cut after 40 bytes (its line ends there), GARBAGE before the
    first ATT report's ``{``."""
    lines = (HERE / "gpsd_json" / "good.jsonl").read_bytes().splitlines(keepends=True)
    tpv = next(i for i, ln in enumerate(lines) if b'"TPV"' in ln and b'"lat"' in ln)
    lines[tpv] = lines[tpv][:40] + b"\n"
    att = next(i for i, ln in enumerate(lines) if b'"ATT"' in ln)
    lines[att] = GARBAGE + lines[att]
    write("gpsd_json", "corrupt.jsonl", b"".join(lines))


TLOG_FIRST = 20_000  # records of small.tlog: a stretch of a dive, past the start-up
TLOG_COUNT = 600


def mavlink() -> None:
    """600 records of the ArduSub tlog from record 20000 (tlog), and their frames without
    the record times (mavlink). Corrupt tlog: a flipped payload bit in record 100, record
    200's frame cut by 5 bytes (a torn record), GARBAGE before record 300. Corrupt mavlink:
    the same three mutations on the frame stream."""
    data = (shared() / "mavlink" / "ardusub" / "small.tlog").read_bytes()
    offsets, pos = [], 0
    records = list(iter_tlog(data))
    for r in records:
        offsets.append(pos)
        pos += 8 + len(r.data)
    start = offsets[TLOG_FIRST]
    stop = offsets[TLOG_FIRST + TLOG_COUNT]
    print(f"tlog: bytes {start}..{stop}")
    recs = [data[offsets[i] : offsets[i + 1]] for i in range(TLOG_FIRST, TLOG_FIRST + TLOG_COUNT)]
    write("tlog", "good.tlog", b"".join(recs))
    frames = [r[8:] for r in recs]
    write("mavlink", "good.bin", b"".join(frames))
    for fmt, items, head in (("tlog", recs, 8), ("mavlink", frames, 0)):
        bad = list(items)
        bad[100] = flip(bad[100], head + 12, 2)
        bad[200] = bad[200][:-5]
        bad[300] = GARBAGE + bad[300]
        write(fmt, "corrupt." + ("tlog" if fmt == "tlog" else "bin"), b"".join(bad))


if __name__ == "__main__":
    nmea()
    pd0()
    kvh()
    sick()
    velodyne()
    mavlink()
    dvl_text()
    gpsd_json()
