"""Fuzz every parser and stream decoder: at least 100 000 inputs each.

With atheris (coverage-guided libFuzzer) when it is installed, else hypothesis. Each input
goes to the pure parser, which may only return or raise ParseError, and to the stream
decoder twice, whole and split in three chunks at input-chosen points: the decoder must
not raise and must give the same messages and counters both ways. The seed corpus is
valid frames of each protocol (tests/drivers/frames.py), which libFuzzer mutates.

Run: ``.venv/bin/python bench/fuzz_parsers.py [--runs 100000] [--only nmea,pd0]``.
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


def _run_atheris(proto_name: str, runs: int) -> int:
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


def _run_hypothesis(proto_name: str, runs: int) -> int:
    from frames import PROTOCOLS
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    proto = next(p for p in PROTOCOLS if p.name == proto_name)
    frames = st.integers(0, 1 << 30).map(lambda s: proto.frame(random.Random(s)))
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100_000, help="inputs per target")
    parser.add_argument("--only", default="", help="comma-separated protocol names")
    parser.add_argument("--engine", choices=("auto", "atheris", "hypothesis"), default="auto")
    parser.add_argument("--target", help=argparse.SUPPRESS)  # internal: one target per process
    args = parser.parse_args()
    if args.target:
        # Nothing of ours is imported yet here, so atheris can instrument it for coverage.
        engine = _run_atheris if args.engine == "atheris" else _run_hypothesis
        return engine(args.target, args.runs)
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
        ]
        proc = subprocess.run(
            cmd, capture_output=True, text=True, env=os.environ.copy(), check=False
        )
        dt = time.perf_counter() - t0
        ok = proc.returncode == 0
        failed += not ok
        done = [ln for ln in proc.stderr.splitlines() if "Done" in ln]
        info = done[-1].strip() if done else ""
        print(
            f"{name:12s} {'ok' if ok else 'FAILED':6s} {args.runs:>8d} inputs {dt:7.1f} s  {info}"
        )
        if not ok:
            print(proc.stdout[-3000:], proc.stderr[-3000:])
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
