"""Boat configuration: TOML files loaded into typed dataclasses, checked, dumped."""

from cslam_hil.config.loader import (
    ConfigError,
    ConfigIssue,
    dump_toml,
    load_config,
    parse_config,
    toml_value,
)
from cslam_hil.config.schema import (
    BoatConfig,
    FrameConfig,
    LinkConfig,
    MavlinkOutputConfig,
    McapOutputConfig,
    MountConfig,
    OutputsConfig,
    ReorderConfig,
    SensorConfig,
    SubmapConfig,
)

__all__ = [
    "BoatConfig",
    "ConfigError",
    "ConfigIssue",
    "FrameConfig",
    "LinkConfig",
    "MavlinkOutputConfig",
    "McapOutputConfig",
    "MountConfig",
    "OutputsConfig",
    "ReorderConfig",
    "SensorConfig",
    "SubmapConfig",
    "dump_toml",
    "load_config",
    "parse_config",
    "toml_value",
]
