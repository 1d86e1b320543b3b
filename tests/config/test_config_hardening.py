"""`config check` refuses what `run` would trip over (issue 17, items 4 and 8): values that
are not finite or not sensible, a MAVLink URL that cannot be opened, files that are not
configurations, key files that are devices or FIFOs."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest

from cslam_hil.cli.main import main
from cslam_hil.config import ConfigError, link_key, load_config, parse_config
from cslam_hil.config.link_values import read_key_file
from cslam_hil.config.schema import LinkProtocolConfig

BASE = {
    "vehicle_id": 3,
    "sensors": {"gnss": {"role": "gps", "format": "nmea", "port": "/dev/x"}},
}


def _issues(**sections: object) -> dict[str, str]:
    data: dict[str, object] = {**BASE}
    for key, value in sections.items():
        data[key] = value
    with pytest.raises(ConfigError) as info:
        parse_config(data)
    return {i.path: i.message for i in info.value.issues}


@pytest.mark.parametrize(
    ("sections", "path", "text"),
    [
        ({"reorder": {"max_wait_ms": float("nan")}}, "reorder.max_wait_ms", "finite"),
        ({"tick_ms": float("inf")}, "tick_ms", "finite"),
        ({"tick_ms": 1e-9}, "tick_ms", "[0.1, 1000] ms"),
        ({"submap": {"max_duration_s": float("nan")}}, "submap.max_duration_s", "finite"),
        ({"outputs": {"pose_rate_hz": 1e12}}, "outputs.pose_rate_hz", "(0, 1000] Hz"),
        ({"estimator": {"range_sigma_m": 1e300}}, "estimator.range_sigma_m", "useful range"),
        ({"vehicle_id": 2**70}, "vehicle_id", "64-bit"),
        (
            {"outputs": {"mavlink": {"enabled": True, "url": "udpout:host"}}},
            "outputs.mavlink.url",
            "udpout:HOST:PORT",
        ),
        (
            {"outputs": {"mavlink": {"enabled": True, "url": "udpout:h:99999"}}},
            "outputs.mavlink.url",
            "1..65535",
        ),
        (
            {"outputs": {"mavlink": {"enabled": True, "url": "/dev/ttyACM0", "baudrate": 10**23}}},
            "outputs.mavlink.baudrate",
            "64-bit",
        ),
        ({"link": {"enabled": True, "max_message_kib": 0}}, "link.max_message_kib", "1..7168"),
    ],
)
def test_nonsense_values_are_named(sections: dict[str, object], path: str, text: str) -> None:
    by_path = _issues(**sections)
    assert path in by_path, by_path
    assert text in by_path[path]


def test_sensor_values_out_of_range_are_named() -> None:
    sensor = {
        "role": "gps",
        "format": "nmea",
        "port": "/dev/x",
        "baudrate": 10**12,
        "timeout_s": float("inf"),
        "latency_ms": 1e9,
    }
    by_path = _issues(sensors={"gnss": sensor})
    assert "[50, 2e+07]" in by_path["sensors.gnss.baudrate"]
    assert "finite" in by_path["sensors.gnss.timeout_s"]
    assert "[0, 60000]" in by_path["sensors.gnss.latency_ms"]


def test_the_example_values_stay_accepted() -> None:
    cfg = parse_config(
        {**BASE, "tick_ms": 10.0, "outputs": {"pose_rate_hz": 50.0}, "reorder": {"max_wait_ms": 0}}
    )
    assert cfg.tick_ms == 10.0


def _write(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def test_files_that_are_not_configurations_are_named(tmp_path: Path) -> None:
    binary = _write(tmp_path, "binary.toml", bytes(range(256)) * 4)
    with pytest.raises(ConfigError, match="not UTF-8 text"):
        load_config(binary)
    nested = _write(tmp_path, "nested.toml", b"a = " + b"[" * 5000 + b"]" * 5000)
    with pytest.raises(ConfigError, match="nested too deeply"):
        load_config(nested)
    with pytest.raises(ConfigError, match="not a regular file"):
        load_config("/dev/zero")
    big = _write(tmp_path, "big.toml", b"# " + b"x" * (2 << 20))
    with pytest.raises(ConfigError, match="more than"):
        load_config(big)


def test_config_check_of_a_binary_file_fails_cleanly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    binary = _write(tmp_path, "binary.toml", b"\xff\xfe" * 100)
    assert main(["config", "check", str(binary)]) == 1
    assert "not UTF-8" in capsys.readouterr().err


def test_a_key_file_that_is_a_device_is_refused_at_once() -> None:
    start = time.monotonic()
    with pytest.raises(ValueError, match="/dev/zero is not a regular file"):
        read_key_file("/dev/zero")
    assert time.monotonic() - start < 1.0


def test_a_key_file_that_is_a_fifo_is_refused_without_waiting(tmp_path: Path) -> None:
    fifo = tmp_path / "key.fifo"
    os.mkfifo(fifo)
    result: list[BaseException | bytes] = []

    def read() -> None:
        try:
            result.append(read_key_file(fifo))
        except ValueError as exc:
            result.append(exc)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout=2.0)
    if reader.is_alive():  # on main: open() waits for a writer forever
        with open(fifo, "wb"):
            pass
        raise AssertionError("reading a FIFO key file hung")
    assert isinstance(result[0], ValueError)
    assert "a FIFO" in str(result[0])
    with pytest.raises(ConfigError, match=r"link\.key_file: key file .* is not a regular file"):
        link_key(LinkProtocolConfig(key_file=str(fifo)))


def test_a_large_key_file_is_not_read_whole(tmp_path: Path) -> None:
    big = _write(tmp_path, "big.key", bytes(1 << 20))
    with pytest.raises(ValueError, match="more than 4096"):
        read_key_file(big)


def test_config_check_with_a_device_key_file_returns(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _write(
        tmp_path,
        "boat.toml",
        b'vehicle_id = 3\n[link]\nenabled = true\nkey_file = "/dev/zero"\n'
        b'[sensors.gnss]\nrole = "gps"\nformat = "nmea"\nport = "/dev/x"\n',
    )
    assert main(["config", "check", str(cfg)]) == 0
    err = capsys.readouterr().err
    assert "link.key_file" in err
    assert "/dev/zero is not a regular file" in err
    assert main(["run", "--config", str(cfg), "--duration", "0.1"]) == 1
    assert "link.key_file" in capsys.readouterr().err


def _run_unrecorded(tmp_path: Path, tables: bytes) -> int:
    """``cslam-hil run`` for 0.2 s of a boat without a recording and with ``tables``."""
    cfg = _write(
        tmp_path, "boat.toml", b"vehicle_id = 3\n[outputs.mcap]\nenabled = false\n" + tables
    )
    return main(["run", "--config", str(cfg), "--duration", "0.2"])


def test_run_names_a_missing_serial_port_at_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gnss = b'[sensors.gnss]\nrole = "gps"\nformat = "nmea"\nport = "/dev/ttyNOPE9"\n'
    assert _run_unrecorded(tmp_path, gnss) == 0
    err = capsys.readouterr().err
    assert "sensors.gnss.port: /dev/ttyNOPE9 does not exist" in err


def test_run_with_an_autopilot_port_that_cannot_open_fails_cleanly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    autopilot = b'[outputs.mavlink]\nenabled = true\nurl = "/dev/ttyNOPE8"\n'
    assert _run_unrecorded(tmp_path, autopilot) == 1
    assert "cannot start" in capsys.readouterr().err
