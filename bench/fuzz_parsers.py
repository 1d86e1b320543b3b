"""Fuzz every parser and stream decoder: at least 100 000 inputs each.

With atheris (coverage-guided libFuzzer) when it is installed, else hypothesis. Each input
goes to the pure parser, which may only return or raise ParseError, and to the stream
decoder twice, whole and split in three chunks at input-chosen points: the decoder must
not raise and must give the same messages and counters both ways. The fuzzers start from
the committed seed corpus, tests/data/fuzz/<protocol>/ (real frames of the test captures
and the inputs that found past bugs, see its README.md), each entry run as it is first,
and from valid frames of each protocol built by tests/drivers/frames.py; libFuzzer or
hypothesis mutates both.

Run: ``.venv/bin/python bench/fuzz_parsers.py [--runs 100000] [--only nmea,pd0]
[--corpus DIR]``.
Prints one line per target with the inputs run, the time taken and failures (none
expected); exits non-zero on a failure. Needs the ``bench`` extra (atheris).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "drivers"))
CORPUS = HERE.parent / "tests" / "data" / "fuzz"


def corpus_entries(corpus: Path, proto_name: str) -> list[bytes]:
    """The seed inputs of one protocol (none when its folder is absent)."""
    folder = corpus / proto_name
    if not folder.is_dir():
        return []
    return [p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()]


def _check_one(proto_name: str, data: bytes) -> None:
    from frames import PROTOCOLS, STAMP

    from cslam_drivers.framing import ParseError

    proto = next(p for p in PROTOCOLS if p.name == proto_name)
    with contextlib.suppress(ParseError):
        proto.parse(data)
    whole = proto.decoder()
    a = whole.feed(data, STAMP) + whole.flush(STAMP)
    n = len(data)
    i = data[0] * n // 256 if n else 0
    j = data[-1] * n // 256 if n else 0
    i, j = min(i, j), max(i, j)
    split = proto.decoder()
    b = split.feed(data[:i], STAMP) + split.feed(data[i:j], STAMP) + split.feed(data[j:], STAMP)
    b += split.flush(STAMP)
    if a != b or whole.stats != split.stats:
        raise AssertionError(f"{proto_name}: chunking changed the result")


def _run_corpus(proto_name: str, corpus: Path) -> None:
    """Every seed entry as it is, before any mutation: a regression input fails at once
    (libFuzzer runs its corpus folder first by itself)."""
    for data in corpus_entries(corpus, proto_name):
        _check_one(proto_name, data)


def _run_atheris(proto_name: str, runs: int, seeds: Path) -> int:
    import atheris

    with atheris.instrument_imports():
        import cslam_drivers.dvl.pd0
        import cslam_drivers.dvl.pd6
        import cslam_drivers.dvl.waterlinked
        import cslam_drivers.fog.protocol
        import cslam_drivers.gps.protocol
        import cslam_drivers.laser.sick
        import cslam_drivers.laser.velodyne  # noqa: F401
    from frames import PROTOCOLS

    proto = next(p for p in PROTOCOLS if p.name == proto_name)
    corpus = Path(tempfile.mkdtemp(prefix=f"fuzz-{proto_name}-"))
    rng = random.Random(1)
    for k in range(32):
        (corpus / f"seed{k}").write_bytes(proto.frame(rng) + proto.frame(rng))
    for k, data in enumerate(corpus_entries(seeds, proto_name)):
        (corpus / f"corpus{k}").write_bytes(data)
    args = [
        sys.argv[0],
        f"-runs={runs}",
        "-max_len=8192",
        "-rss_limit_mb=2048",
        f"-artifact_prefix={corpus}/",
        str(corpus),
    ]
    atheris.Setup(args, lambda data: _check_one(proto_name, data))
    atheris.Fuzz()
    return 0


def _run_hypothesis(proto_name: str, runs: int, seeds: Path) -> int:
    from frames import PROTOCOLS
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    _run_corpus(proto_name, seeds)
    proto = next(p for p in PROTOCOLS if p.name == proto_name)
    frames = st.integers(0, 1 << 30).map(lambda s: proto.frame(random.Random(s)))
    entries = corpus_entries(seeds, proto_name)
    if entries:  # the seed corpus too: its entries with bytes inserted or flipped
        flipped = st.tuples(st.sampled_from(entries), st.integers(0, 1 << 16), st.integers(0, 7))
        frames = st.one_of(
            frames,
            st.sampled_from(entries),
            flipped.map(lambda t: _flip(t[0], t[1], t[2])),
        )
    data = st.one_of(
        st.binary(max_size=4096),
        st.tuples(frames, st.binary(max_size=64), st.integers(0, 1 << 16)).map(
            lambda t: t[0][: t[2] % (len(t[0]) + 1)] + t[1] + t[0][t[2] % (len(t[0]) + 1) :]
        ),
    )

    @settings(
        max_examples=runs, deadline=None, database=None, suppress_health_check=list(HealthCheck)
    )
    @given(data)
    def target(d: bytes) -> None:
        _check_one(proto_name, d)

    target()
    return 0


def _flip(data: bytes, where: int, bit: int) -> bytes:
    if not data:
        return data
    out = bytearray(data)
    out[where % len(out)] ^= 1 << bit
    return bytes(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100_000, help="inputs per target")
    parser.add_argument("--only", default="", help="comma-separated protocol names")
    parser.add_argument("--engine", choices=("auto", "atheris", "hypothesis"), default="auto")
    parser.add_argument(
        "--corpus", type=Path, default=CORPUS, help="seed corpus, one folder per protocol"
    )
    parser.add_argument("--target", help=argparse.SUPPRESS)  # internal: one target per process
    args = parser.parse_args()
    if args.target:
        # Nothing of ours is imported yet here, so atheris can instrument it for coverage.
        engine = _run_atheris if args.engine == "atheris" else _run_hypothesis
        return engine(args.target, args.runs, args.corpus)
    from frames import PROTOCOLS

    engine = args.engine
    if engine == "auto":
        try:
            import atheris  # noqa: F401

            engine = "atheris"
        except ImportError:
            engine = "hypothesis"
    names = [p.name for p in PROTOCOLS]
    if args.only:
        names = [n for n in names if n in args.only.split(",")]
    print(f"engine: {engine}, {args.runs} inputs per target")
    failed = 0
    for name in names:
        t0 = time.perf_counter()
        # One process per target: libFuzzer exits the process when its runs are done.
        cmd = [
            sys.executable,
            __file__,
            "--target",
            name,
            "--runs",
            str(args.runs),
            "--engine",
            engine,
            "--corpus",
            str(args.corpus),
        ]
        proc = subprocess.run(
            cmd, capture_output=True, text=True, env=os.environ.copy(), check=False
        )
        dt = time.perf_counter() - t0
        ok = proc.returncode == 0
        failed += not ok
        done = [ln for ln in proc.stderr.splitlines() if "Done" in ln]
        info = done[-1].strip() if done else ""
        seeds = len(corpus_entries(args.corpus, name))
        print(
            f"{name:12s} {'ok' if ok else 'FAILED':6s} {args.runs:>8d} inputs {seeds:>3d} seeds "
            f"{dt:7.1f} s  {info}"
        )
        if not ok:
            print(proc.stdout[-3000:], proc.stderr[-3000:])
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
