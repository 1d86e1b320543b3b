"""A sensor's ``[sensors.NAME.decoder]`` table: typed per format, checked with its key
path, shown with its defaults by ``config dump``, and the one way decoders are set up."""

from __future__ import annotations

import tomllib

import pytest

from cslam_drivers.fog.protocol import KvhDecoder, KvhOutput
from cslam_drivers.formats import DECODERS, decoder_for, parse_options
from cslam_drivers.laser.velodyne import VelodyneDecoder
from cslam_hil.config import ConfigError, dump_toml, parse_config
from cslam_hil.messages.decoder_options import (
    DECODER_OPTIONS,
    KvhOptions,
    NoOptions,
    Pd6Options,
    VelodyneOptions,
)


def _cfg(sensor: dict[str, object]) -> dict[str, object]:
    return {"vehicle_id": 1, "sensors": {"s": {"port": "/dev/null", **sensor}}}


def test_the_table_becomes_the_formats_options() -> None:
    cfg = parse_config(_cfg({"role": "yaw_rate", "format": "kvh", "decoder": {"output": "rate"}}))
    assert cfg.sensors["s"].decoder == KvhOptions(output="rate")
    decoder = decoder_for("kvh", cfg.sensors["s"].decoder)
    assert isinstance(decoder, KvhDecoder)
    assert decoder.config.output is KvhOutput.RATE
    # Without a table, the format's defaults; a format without options gets NoOptions.
    assert parse_config(_cfg({"role": "yaw_rate", "format": "kvh"})).sensors["s"].decoder == (
        KvhOptions()
    )
    assert parse_config(_cfg({"role": "gps", "format": "nmea"})).sensors["s"].decoder == (
        NoOptions()
    )
    pd6 = parse_config(
        _cfg({"role": "velocity", "format": "pd6", "decoder": {"prefer": ["earth", "ship"]}})
    )
    assert pd6.sensors["s"].decoder == Pd6Options(prefer=("earth", "ship"))


def test_bad_tables_are_named_with_their_key_and_problem() -> None:
    with pytest.raises(ConfigError) as err:
        parse_config(
            _cfg(
                {
                    "role": "yaw_rate",
                    "format": "kvh",
                    "decoder": {"output": "degrees", "fahrenheit": 1, "rotfmt": "x"},
                }
            )
        )
    text = str(err.value)
    assert "sensors.s.decoder.output: got 'degrees', allowed values" in text
    assert "sensors.s.decoder.fahrenheit: expected true or false" in text
    assert "sensors.s.decoder.rotfmt: unknown key; allowed keys: accelerometers" in text
    with pytest.raises(ConfigError, match=r"sensors\.s\.decoder: format 'nmea' takes no"):
        parse_config(_cfg({"role": "gps", "format": "nmea", "decoder": {"x": 1}}))
    with pytest.raises(ConfigError, match=r"sensors\.s\.decoder\.prefer\[1\]: got 'up'"):
        parse_config(
            _cfg({"role": "velocity", "format": "pd6", "decoder": {"prefer": ["ship", "up"]}})
        )
    # The key the table replaced says where it went.
    with pytest.raises(ConfigError, match=r"sensors\.s\.kvh_output: moved"):
        parse_config(_cfg({"role": "yaw_rate", "format": "kvh", "kvh_output": "rate"}))


def test_dump_shows_each_formats_defaults_and_reads_back() -> None:
    cfg = parse_config(
        {
            "vehicle_id": 1,
            "sensors": {
                "fog": {"role": "yaw_rate", "format": "kvh", "port": "/dev/null"},
                "dvl": {"role": "velocity", "format": "pd6", "port": "/dev/null"},
                "gps": {"role": "gps", "format": "nmea", "port": "/dev/null"},
            },
        }
    )
    text = dump_toml(cfg)
    assert "[sensors.fog.decoder]" in text
    assert 'output = "delta_angle"' in text
    assert 'prefer = ["ship", "instrument", "earth"]' in text
    assert "[sensors.gps.decoder]" not in text  # nothing to set up
    assert parse_config(tomllib.loads(text)) == cfg


def test_every_format_has_options_and_a_builder() -> None:
    assert set(DECODERS) == set(DECODER_OPTIONS)
    for name in DECODERS:
        assert decoder_for(name) is not decoder_for(name)  # fresh each time
    with pytest.raises(ValueError, match="unknown format 'gsof'"):
        decoder_for("gsof")
    with pytest.raises(ValueError, match="takes KvhOptions"):
        decoder_for("kvh", VelodyneOptions())


def test_decode_options_from_key_value_texts() -> None:
    assert parse_options("kvh", ["output=rate", "accelerometers=false"]) == KvhOptions(
        output="rate", accelerometers=False
    )
    velodyne = decoder_for("velodyne", parse_options("velodyne", ["per_revolution=false"]))
    assert isinstance(velodyne, VelodyneDecoder)
    with pytest.raises(ValueError, match="allowed: delta_angle, rate"):
        parse_options("kvh", ["output=fast"])
    with pytest.raises(ValueError, match="keys: none"):
        parse_options("nmea", ["talker=GP"])
    with pytest.raises(ValueError, match="expected true or false"):
        parse_options("kvh", ["fahrenheit=yes"])
