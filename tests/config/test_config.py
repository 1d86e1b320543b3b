"""Boat configuration: typed loading, every error with its key path, dump round trip."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from cslam_hil.cli.main import main
from cslam_hil.config import ConfigError, dump_toml, load_config, parse_config
from cslam_hil.core import EkfSlamOptions, LaserFeatureOptions

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples" / "fleet").glob("*.toml"))


def test_fleet_examples_load_with_the_seed_papers_sensor_set() -> None:
    assert len(EXAMPLES) == 2
    cfgs = [load_config(p) for p in EXAMPLES]
    assert sorted(c.vehicle_id for c in cfgs) == [1, 2]
    for c in cfgs:
        roles = {s.role for s in c.sensors.values()}
        assert {"gps", "velocity", "yaw_rate", "laser"} <= roles
    formats = {s.format for c in cfgs for s in c.sensors.values() if s.role == "laser"}
    assert formats == {"velodyne", "cola-b"}
    # Values reach the typed objects, defaults fill the rest.
    b1 = next(c for c in cfgs if c.vehicle_id == 1)
    assert b1.sensors["fog"].rate_hz == 1000.0
    assert b1.sensors["gnss"].mount.x_m == -1.2
    assert b1.estimator.association == "jcbb"
    assert b1.estimator.individual_gate_probability == EkfSlamOptions().individual_gate_probability


def test_every_error_is_reported_with_its_path_and_allowed_values() -> None:
    bad = {
        "vehicle_id": 0,
        "colour": "red",
        "sensors": {
            "gps0": {"role": "gsp", "format": "nmea", "port": "/dev/x"},
            "dvl": {"role": "velocity", "format": "pd9", "transport": "tcp"},
            "fog": {"role": "yaw_rate", "format": "kvh", "port": "/dev/y", "timeout_s": "1"},
        },
        "estimator": {"range_sigma_m": -1.0, "bearing_sigma_rad": -1.0, "association": "best"},
        "laser_features": {"min_line_points": 1},
        "outputs": {"mcap": {"flush_interval_s": 3.0}, "mavlink": {"mode": "odom"}},
    }
    with pytest.raises(ConfigError) as info:
        parse_config(bad)
    by_path = {i.path: i.message for i in info.value.issues}
    assert "allowed keys" in by_path["colour"]
    assert "1..255" in by_path["vehicle_id"]
    assert '"gps", "heading"' in by_path["sensors.gps0.role"]
    assert "nmea" in by_path["sensors.dvl.format"]  # lists the registered formats
    assert "sensors.dvl.host" in by_path
    assert "sensors.dvl.net_port" in by_path
    assert "a number" in by_path["sensors.fog.timeout_s"]
    assert "sensors.estimator" not in by_path
    assert "range_sigma_m" in by_path["estimator.range_sigma_m"]
    assert "estimator.bearing_sigma_rad" in by_path  # not only the first C++ error
    assert '"known", "nearest", "jcbb"' in by_path["estimator.association"]
    assert "laser_features.min_line_points" in by_path
    assert "outputs.mcap.flush_interval_s" in by_path
    assert '"odometry", "vision"' in by_path["outputs.mavlink.mode"]
    assert len(info.value.issues) == 13


def test_missing_required_fields_are_named() -> None:
    with pytest.raises(ConfigError) as info:
        parse_config({"sensors": {"gps": {"format": "nmea", "port": "/dev/x"}}})
    paths = {i.path for i in info.value.issues}
    assert paths == {"vehicle_id", "sensors.gps.role"}


def test_dump_round_trips_and_mirrors_the_core_options(tmp_path: Path) -> None:
    cfg = load_config(EXAMPLES[0])
    text = dump_toml(cfg)
    again = parse_config(tomllib.loads(text))
    assert again == cfg
    # Every field of the C++ option mirrors appears with its comment.
    for cls, section in ((EkfSlamOptions, "estimator"), (LaserFeatureOptions, "laser_features")):
        block = text.split(f"\n[{section}]\n", 1)[1].split("\n[", 1)[0]
        for f in dataclasses.fields(cls):
            assert f"\n{f.name} = " in "\n" + block, f.name
        assert block.count("# ") >= len(dataclasses.fields(cls))


def test_cli_check_and_dump(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "check", str(EXAMPLES[1])]) == 0
    assert "OK" in capsys.readouterr().out
    broken = tmp_path / "broken.toml"
    broken.write_text('vehicle_id = 3\n[sensors.gps]\nrole = "gps"\nformat = "nmea"\n')
    assert main(["config", "check", str(broken)]) == 1
    err = capsys.readouterr().err
    assert "sensors.gps.port: required with transport = 'serial'" in err
    assert main(["config", "dump"]) == 0
    dumped = capsys.readouterr().out
    assert "[estimator]" in dumped
    assert "max_wait_ms = 50.0" in dumped
    parse_config(tomllib.loads(dumped))  # the defaults dump is itself a valid config


def test_estimator_keys_are_validated_with_their_paths() -> None:
    bad = {
        "vehicle_id": 4,
        "sensors": {
            "gnss": {
                "role": "gps",
                "format": "nmea",
                "port": "/dev/x",
                "min_interval_s": -1.0,
                "correlated_std": -0.5,
                "correlation_time_s": float("inf"),
                "use_for_s": -2.0,
                "remove_earth_rate": True,
            },
            "dvl": {
                "role": "velocity",
                "format": "waterlinked",
                "port": "/dev/y",
                "min_interval_s": 1.0,
                "correlated_std": 0.1,
                "use_heading": True,
            },
            "fog": {"role": "yaw_rate", "format": "kvh", "port": "/dev/z", "use_for_s": "60"},
        },
    }
    with pytest.raises(ConfigError) as info:
        parse_config(bad)
    by_path = {i.path: i.message for i in info.value.issues}
    assert by_path == {
        "sensors.gnss.min_interval_s": "must be in [0, 3600], got -1",
        "sensors.gnss.correlated_std": "must be in [0, 1e+09], got -0.5",
        "sensors.gnss.correlation_time_s": "must be a finite number, got inf",
        "sensors.gnss.use_for_s": "must be in [0, 1e+09], got -2",
        "sensors.gnss.remove_earth_rate": "only for role yaw_rate",
        "sensors.dvl.min_interval_s": "only for role gps, heading or autopilot",
        "sensors.dvl.correlated_std": "only for role gps or heading",
        "sensors.dvl.use_heading": "only for role gps",
        "sensors.fog.use_for_s": "expected a number, got '60'",
    }
    ok = parse_config(
        {
            "vehicle_id": 4,
            "sensors": {
                "gnss": {
                    "role": "gps",
                    "format": "nmea",
                    "port": "/dev/x",
                    "min_interval_s": 5.0,
                    "correlated_std": 1.5,
                    "correlation_time_s": 300.0,
                    "use_for_s": 60.0,
                    "use_heading": True,
                },
                "fog": {"role": "yaw_rate", "format": "kvh", "port": "/dev/z"},
            },
        }
    )
    g = ok.sensors["gnss"]
    assert (g.min_interval_s, g.correlated_std, g.correlation_time_s) == (5.0, 1.5, 300.0)
    assert (g.use_for_s, g.use_heading) == (60.0, True)
    f = ok.sensors["fog"]
    assert (f.remove_earth_rate, f.use_for_s, f.min_interval_s, f.correlated_std) == (
        False,
        0.0,
        0.0,
        0.0,
    )


def test_dump_shows_the_estimator_keys_with_their_comments(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["config", "dump"]) == 0
    dumped = capsys.readouterr().out
    for key, words in (
        ("use_for_s = 0.0", "withheld"),
        ("min_interval_s = 0.0", "decimated"),
        ("correlated_std = 0.0", "inflated"),
        ("correlation_time_s = 0.0", "Gauss-Markov"),
        ("remove_earth_rate = false", "Earth's rotation"),
        ("use_heading = false", "dual-antenna"),
    ):
        before = dumped.split(f"\n{key}\n", 1)[0]
        comment = " ".join(line[2:] for line in before.splitlines()[-6:] if line.startswith("# "))
        assert words in comment, key
    # The examples' FOGs remove Earth's rate, their dual-antenna receivers give heading.
    for path in EXAMPLES:
        cfg = load_config(path)
        assert cfg.sensors["fog"].remove_earth_rate
        assert cfg.sensors["gnss"].use_heading
