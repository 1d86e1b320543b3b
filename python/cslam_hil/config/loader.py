"""TOML -> :class:`BoatConfig`, collecting every error with its key path.

:func:`load_config` raises :class:`ConfigError` holding *all* problems found (unknown keys
with the allowed ones, wrong types, values outside their allowed set or range, options the
C++ core rejects), each as ``path: message`` with the path in TOML dotted form
(``sensors.gps0.transport``). :func:`dump_toml` writes a config back as TOML with every field
and its comment, which is what ``cslam-hil config dump`` prints.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import json
import math
import re
import textwrap
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from cslam_hil.config.link_values import (
    parse_mavlink_url,
    parse_udp_url,
    read_key_file,
    read_small_file,
)
from cslam_hil.config.schema import BoatConfig, LinkProtocolConfig, NodeConfig, SensorConfig
from cslam_hil.messages.decoder_options import DECODER_OPTIONS, DecoderOptions

__all__ = [
    "ConfigError",
    "ConfigIssue",
    "dump_toml",
    "link_key",
    "load_config",
    "load_node_config",
    "parse_config",
    "parse_node_config",
    "toml_value",
]

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class ConfigIssue:
    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message


class ConfigError(ValueError):
    """Every problem of one configuration file."""

    def __init__(self, issues: list[ConfigIssue], source: str = "") -> None:
        self.issues = issues
        self.source = source
        head = f"{source}: " if source else ""
        super().__init__(head + f"{len(issues)} error(s)\n" + "\n".join(f"  {i}" for i in issues))


_MAX_CONFIG_BYTES = 1 << 20  # a boat's file is a few kB; a megabyte is not a config
_MAX_FLOAT = 1e15
"""No configuration value means anything beyond this (and 1e300 s overflows the ns clocks)."""
_MAX_INT = 2**63 - 1


def _read_toml(path: str | Path) -> dict[str, Any]:
    """A configuration file's TOML tables; an unreadable, binary, huge or invalid file (or
    one nested too deeply for the parser) is a ConfigError naming it."""
    p = Path(path)

    def fail(message: str) -> ConfigError:
        return ConfigError([ConfigIssue("", message)], str(p))

    try:
        raw = read_small_file(p, _MAX_CONFIG_BYTES, "configuration file")
    except ValueError as exc:
        raise fail(str(exc)) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise fail(f"not UTF-8 text (a binary file?): byte {exc.start}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise fail(f"not valid TOML: {exc}") from None
    except RecursionError:
        raise fail("not a configuration: arrays or tables nested too deeply") from None


def load_config(path: str | Path) -> BoatConfig:
    return parse_config(_read_toml(path), source=str(path))


def parse_config(data: dict[str, Any], source: str = "") -> BoatConfig:
    issues: list[ConfigIssue] = []
    cfg = _build(BoatConfig, data, "", issues)
    if cfg is not None:
        _check_semantics(cfg, issues)
    if issues or cfg is None:
        raise ConfigError(issues, source)
    return cfg


# --- generic typed construction ----------------------------------------------------------


def _describe(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(json.dumps(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_describe(a) for a in get_args(tp) if a is not type(None))
    if dataclasses.is_dataclass(tp):
        return "a table"
    if origin is dict:
        return "a table of tables"
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(
        tp, str(tp)
    )


def _convert(tp: Any, value: Any, path: str, issues: list[ConfigIssue]) -> Any:
    origin = get_origin(tp)
    if origin is Literal:
        if value in get_args(tp) and type(value) is type(get_args(tp)[0]):
            return value
        issues.append(ConfigIssue(path, f"got {value!r}, allowed values: {_describe(tp)[7:]}"))
        return None
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        sub: list[ConfigIssue] = []
        out = _convert(args[0], value, path, sub)
        issues.extend(sub)
        return out
    if origin is tuple:
        (item_tp, _) = get_args(tp)  # tuple[X, ...]
        if not isinstance(value, list):
            issues.append(ConfigIssue(path, f"expected a list of {_describe(item_tp)}"))
            return None
        before = len(issues)
        items = tuple(_convert(item_tp, v, f"{path}[{i}]", issues) for i, v in enumerate(value))
        return items if len(issues) == before else None
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            issues.append(ConfigIssue(path, f"expected a table, got {value!r}"))
            return None
        return _build(tp, value, path, issues)  # type: ignore[arg-type]
    if origin is dict:
        _, val_tp = get_args(tp)
        if not isinstance(value, dict):
            issues.append(ConfigIssue(path, f"expected a table of tables, got {value!r}"))
            return None
        out_d = {}
        for k, v in value.items():
            item = _convert(val_tp, v, f"{path}.{k}", issues)
            if item is not None:
                out_d[k] = item
        return out_d
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            if abs(value) <= _MAX_INT:
                return value
            issues.append(ConfigIssue(path, f"{value} does not fit a 64-bit integer"))
            return None
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            # One rule for every number of the file, so that no key is forgotten: nan and
            # inf compare false with every bound below and then break the run.
            if not (isinstance(value, int) or math.isfinite(value)):
                issues.append(ConfigIssue(path, f"must be a finite number, got {value}"))
                return None
            if abs(value) > _MAX_FLOAT:
                issues.append(ConfigIssue(path, f"{value:g} is out of any useful range"))
                return None
            return float(value)
    elif tp is str and isinstance(value, str):
        return value
    issues.append(ConfigIssue(path, f"expected {_describe(tp)}, got {value!r}"))
    return None


def _build(cls: type[T], data: dict[str, Any], path: str, issues: list[ConfigIssue]) -> T | None:
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    ok = True
    for key, value in data.items():
        key_path = f"{path}.{key}" if path else key
        if cls is SensorConfig and key in ("decoder", "kvh_output"):
            decoder = _sensor_decoder(data, key, key_path, issues)
            if decoder is not None:
                kwargs["decoder"] = decoder
            continue
        if key not in fields:
            issues.append(
                ConfigIssue(key_path, f"unknown key; allowed keys: {', '.join(sorted(fields))}")
            )
            continue
        before = len(issues)
        converted = _convert(hints[key], value, key_path, issues)
        # A bad value is reported and replaced by the field's default, so that checking goes
        # on and one run reports every error of the file.
        container = dataclasses.is_dataclass(hints[key]) or get_origin(hints[key]) is dict
        if converted is not None and (container or len(issues) == before):
            kwargs[key] = converted
        elif fields[key].default is dataclasses.MISSING and (
            fields[key].default_factory is dataclasses.MISSING
        ):
            ok = False  # a required field without a usable value: the table cannot be built
    for name, f in fields.items():
        missing = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if missing and name not in data:
            key_path = f"{path}.{name}" if path else name
            issues.append(ConfigIssue(key_path, f"required, {_describe(hints[name])}"))
            ok = False
    if not ok:
        return None
    if cls is SensorConfig and "decoder" not in kwargs:
        options = DECODER_OPTIONS.get(data.get("format"))  # type: ignore[arg-type]
        if options is not None:
            kwargs["decoder"] = options()
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        issues.append(ConfigIssue(path, str(exc)))
        return None


def _sensor_decoder(
    data: dict[str, Any], key: str, path: str, issues: list[ConfigIssue]
) -> DecoderOptions | None:
    """A sensor's ``decoder`` table as its format's options (messages/decoder_options.py);
    an unknown format is reported by the format check."""
    if key == "kvh_output":
        issues.append(
            ConfigIssue(path, "moved: set output in the sensor's [sensors.NAME.decoder] table")
        )
        return None
    options = DECODER_OPTIONS.get(data.get("format"))  # type: ignore[arg-type]
    if options is None:
        return None
    if not isinstance(data[key], dict):
        issues.append(ConfigIssue(path, f"expected a table, got {data[key]!r}"))
        return None
    if not dataclasses.fields(options) and data[key]:
        issues.append(ConfigIssue(path, f"format {data['format']!r} takes no decoder options"))
        return None
    built: DecoderOptions | None = _build(options, data[key], path, issues)
    return built


# --- checks beyond types -------------------------------------------------------------------


def _core_issue(section: str, exc: ValueError) -> ConfigIssue:
    text = str(exc)
    m = re.search(r"\b([a-z][a-z0-9_]+)\b must", text)
    return ConfigIssue(f"{section}.{m.group(1)}" if m else section, text)


def _check_core_options(section: str, options: Any, issues: list[ConfigIssue]) -> None:
    """Every field the C++ validate() rejects, not only the first one.

    validate() stops at the first bad field, so each changed field is also tried alone on
    top of the defaults; a whole-struct failure not explained by any single field (a
    relation between fields) is reported as well.
    """
    try:
        options.validate()
    except ValueError as whole:
        default = type(options)()
        found = set()
        for f in dataclasses.fields(options):
            value = getattr(options, f.name)
            if value == getattr(default, f.name):
                continue
            try:
                dataclasses.replace(default, **{f.name: value}).validate()
            except ValueError as exc:
                issue = _core_issue(section, exc)
                found.add(issue.path)
                issues.append(issue)
        if _core_issue(section, whole).path not in found:
            issues.append(_core_issue(section, whole))


def _range(
    issues: list[ConfigIssue],
    path: str,
    value: float,
    lo: float,
    hi: float,
    *,
    lo_open: bool = False,
    unit: str = "",
) -> None:
    """``value`` in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), else an issue saying so."""
    if (value > lo if lo_open else value >= lo) and value <= hi:
        return
    left = "(" if lo_open else "["
    issues.append(ConfigIssue(path, f"must be in {left}{lo:g}, {hi:g}]{unit}, got {value:g}"))


_BAUD = (50, 20_000_000)  # the serial speeds a UART or a USB adapter can be set to


def _check_semantics(cfg: BoatConfig, issues: list[ConfigIssue]) -> None:
    if not 1 <= cfg.vehicle_id <= 255:
        issues.append(ConfigIssue("vehicle_id", f"must be in 1..255, got {cfg.vehicle_id}"))
    _range(issues, "tick_ms", cfg.tick_ms, 0.1, 1000.0, unit=" ms")
    for name, s in cfg.sensors.items():
        _check_sensor(name, s, sorted(DECODER_OPTIONS), issues)
    _check_core_options("estimator", cfg.estimator, issues)
    _check_core_options("laser_features", cfg.laser_features, issues)
    f = cfg.frame
    if f.origin == "configured" and not (-90 <= f.origin_lat_deg <= 90):
        issues.append(ConfigIssue("frame.origin_lat_deg", "must be in [-90, 90]"))
    if f.origin == "configured" and not (-180 <= f.origin_lon_deg <= 180):
        issues.append(ConfigIssue("frame.origin_lon_deg", "must be in [-180, 180]"))
    _range(issues, "submap.max_duration_s", cfg.submap.max_duration_s, 0, 86400.0, unit=" s")
    _range(issues, "submap.max_distance_m", cfg.submap.max_distance_m, 0, 1e6, unit=" m")
    _range(issues, "submap.max_features", cfg.submap.max_features, 0, 10_000)
    _range(issues, "reorder.max_wait_ms", cfg.reorder.max_wait_ms, 0, 10_000.0, unit=" ms")
    _range(
        issues, "reorder.late_tolerance_ms", cfg.reorder.late_tolerance_ms, 0, 10_000.0, unit=" ms"
    )
    o = cfg.outputs
    _range(issues, "outputs.pose_rate_hz", o.pose_rate_hz, 0, 1000.0, lo_open=True, unit=" Hz")
    if not 0 < o.mcap.flush_interval_s <= 1.0:
        issues.append(
            ConfigIssue("outputs.mcap.flush_interval_s", "must be in (0, 1] (at most 1 s lost)")
        )
    _range(issues, "outputs.mcap.chunk_size_kib", o.mcap.chunk_size_kib, 1, 1 << 20)
    if not o.mcap.point_cloud_hz >= 0:
        issues.append(ConfigIssue("outputs.mcap.point_cloud_hz", "must be >= 0 (0: none)"))
    if cfg.link.enabled:
        _check_link(cfg.link, "link", issues)
    if cfg.link.fusion_node:
        issues.append(
            ConfigIssue(
                "link.fusion_node",
                "a daemon does not take the fusion node role; set false and run "
                "`cslam-hil fusion-node --config node.toml` beside it (on a boat or ashore)",
            )
        )
    if cfg.link.enabled and not 1 <= cfg.link.node_system_id <= 255:
        issues.append(ConfigIssue("link.node_system_id", "must be in 1..255"))
    elif cfg.link.enabled and cfg.link.node_system_id == cfg.vehicle_id:
        issues.append(
            ConfigIssue("link.node_system_id", "must differ from vehicle_id (our own system id)")
        )
    if not 0 <= o.mavlink.component_id <= 255:
        issues.append(ConfigIssue("outputs.mavlink.component_id", "must be in 0..255"))
    _range(issues, "outputs.mavlink.heartbeat_hz", o.mavlink.heartbeat_hz, 0, 100, lo_open=True)
    if o.mavlink.enabled:
        try:
            if isinstance(parse_mavlink_url(o.mavlink.url), str):
                _range(issues, "outputs.mavlink.baudrate", o.mavlink.baudrate, *_BAUD)
        except ValueError as exc:
            issues.append(ConfigIssue("outputs.mavlink.url", str(exc)))
    _check_autopilot_and_live(cfg, issues)


def _check_link(link: LinkProtocolConfig, p: str, issues: list[ConfigIssue]) -> None:
    """The link keys of a boat or the node (the key file's content is checked when the
    link starts, :func:`link_key`: a replay elsewhere needs no key)."""
    try:
        if parse_udp_url(link.url)[2] == 0:
            issues.append(ConfigIssue(f"{p}.url", "port must be in 1..65535"))
    except ValueError as exc:
        issues.append(ConfigIssue(f"{p}.url", str(exc)))
    if not 0 <= link.component_id <= 255:
        issues.append(ConfigIssue(f"{p}.component_id", "must be in 0..255"))
    if not 32768 <= link.payload_type <= 65535:
        issues.append(ConfigIssue(f"{p}.payload_type", "must be a private type in 32768..65535"))
    if link.require_signing and not link.key_file:
        issues.append(
            ConfigIssue(
                f"{p}.key_file",
                "required: the link is signed (or set require_signing = false on a bench link)",
            )
        )
    _range(issues, f"{p}.rate_bytes_per_s", link.rate_bytes_per_s, 0, 1e9, lo_open=True)
    for key in ("ack_timeout_s", "reassembly_timeout_s"):
        _range(issues, f"{p}.{key}", getattr(link, key), 0, 3600.0, lo_open=True, unit=" s")
    _range(issues, f"{p}.heartbeat_hz", link.heartbeat_hz, 0, 100.0, lo_open=True, unit=" Hz")
    if link.burst_bytes < 158:
        issues.append(ConfigIssue(f"{p}.burst_bytes", "must hold one frame: >= 158"))
    _range(issues, f"{p}.burst_bytes", link.burst_bytes, 0, 1e9)
    _range(issues, f"{p}.max_retries", link.max_retries, 0, 10_000)
    if not 1 <= link.max_message_kib <= 7 * 1024:
        issues.append(ConfigIssue(f"{p}.max_message_kib", "must be in 1..7168 (65535 chunks)"))


def link_key(link: LinkProtocolConfig, p: str = "link") -> bytes | None:
    """The signing key named by ``link.key_file`` (None without one); :class:`ConfigError`
    with the key path when the file is missing or not a key."""
    if not link.key_file:
        return None
    try:
        return read_key_file(link.key_file)
    except ValueError as exc:
        raise ConfigError([ConfigIssue(f"{p}.key_file", str(exc))]) from None


def load_node_config(path: str | Path) -> NodeConfig:
    """A fusion node's configuration file (every error with its key path)."""
    return parse_node_config(_read_toml(path), source=str(path))


def parse_node_config(data: dict[str, Any], source: str = "") -> NodeConfig:
    issues: list[ConfigIssue] = []
    cfg = _build(NodeConfig, data, "", issues)
    if cfg is not None:
        if not 1 <= cfg.system_id <= 255:
            issues.append(ConfigIssue("system_id", f"must be in 1..255, got {cfg.system_id}"))
        if not cfg.vehicles:
            issues.append(ConfigIssue("vehicles", "required: at least one boat to fuse"))
        ids: dict[int, str] = {}
        for name, v in cfg.vehicles.items():
            if not 1 <= v.vehicle_id <= 255:
                issues.append(ConfigIssue(f"vehicles.{name}.vehicle_id", "must be in 1..255"))
            elif v.vehicle_id == cfg.system_id:
                issues.append(
                    ConfigIssue(f"vehicles.{name}.vehicle_id", "must differ from system_id")
                )
            elif v.vehicle_id in ids:
                issues.append(
                    ConfigIssue(
                        f"vehicles.{name}.vehicle_id",
                        f"{v.vehicle_id} is also vehicles.{ids[v.vehicle_id]}",
                    )
                )
            ids.setdefault(v.vehicle_id, name)
        f = cfg.fusion
        for key in ("period_s", "collect_timeout_s"):
            _range(issues, f"fusion.{key}", getattr(f, key), 0, 86400.0, lo_open=True, unit=" s")
        _range(issues, "fusion.first_s", f.first_s, 0, 86400.0, unit=" s")
        if f.collect_timeout_s >= f.period_s:
            issues.append(ConfigIssue("fusion.collect_timeout_s", "must be < fusion.period_s"))
        _check_link(cfg.link, "link", issues)
        if not 0 < cfg.mcap.flush_interval_s <= 1.0:
            issues.append(ConfigIssue("mcap.flush_interval_s", "must be in (0, 1]"))
        if cfg.mcap.chunk_size_kib <= 0:
            issues.append(ConfigIssue("mcap.chunk_size_kib", "must be > 0"))
        _check_live(cfg.live, "live", issues)
    if issues or cfg is None:
        raise ConfigError(issues, source)
    return cfg


def _check_sensor(
    name: str, s: SensorConfig, formats: list[str], issues: list[ConfigIssue]
) -> None:
    p = f"sensors.{name}"
    if s.format not in formats:
        issues.append(
            ConfigIssue(f"{p}.format", f"got {s.format!r}, allowed values: {', '.join(formats)}")
        )
    if s.transport in ("serial", "file") and not s.port:
        issues.append(ConfigIssue(f"{p}.port", f"required with transport = {s.transport!r}"))
    if s.transport == "tcp" and not s.host:
        issues.append(ConfigIssue(f"{p}.host", "required with transport = 'tcp'"))
    if s.transport in ("tcp", "udp") and not 0 < s.net_port < 65536:
        issues.append(
            ConfigIssue(f"{p}.net_port", f"must be in 1..65535 with transport = {s.transport!r}")
        )
    _range(issues, f"{p}.baudrate", s.baudrate, *_BAUD)
    for key, hi in (
        ("latency_ms", 60_000.0),
        ("max_delay_ms", 60_000.0),
        ("std", 1e9),
        ("read_interval_ms", 1000.0),
        ("rate_hz", 1e5),
        ("use_for_s", 1e9),
        ("min_interval_s", 3600.0),
        ("correlated_std", 1e9),
        ("correlation_time_s", 1e6),
    ):
        _range(issues, f"{p}.{key}", getattr(s, key), 0, hi)
    # Keys that only mean something for some roles: set elsewhere they would be silently
    # without effect, which hides a mistake in the file.
    if s.min_interval_s > 0 and s.role not in ("gps", "heading", "autopilot"):
        issues.append(ConfigIssue(f"{p}.min_interval_s", "only for role gps, heading or autopilot"))
    for key in ("correlated_std", "correlation_time_s"):
        if getattr(s, key) > 0 and s.role not in ("gps", "heading"):
            issues.append(ConfigIssue(f"{p}.{key}", "only for role gps or heading"))
    if s.remove_earth_rate and s.role != "yaw_rate":
        issues.append(ConfigIssue(f"{p}.remove_earth_rate", "only for role yaw_rate"))
    if s.use_heading and s.role != "gps":
        issues.append(ConfigIssue(f"{p}.use_heading", "only for role gps"))
    _range(issues, f"{p}.clock_window_s", s.clock_window_s, 0, 86400.0, lo_open=True)
    _range(issues, f"{p}.clock_jump_ms", s.clock_jump_ms, 0, 3.6e6, lo_open=True)
    if s.max_delay_ms < s.latency_ms:
        issues.append(ConfigIssue(f"{p}.max_delay_ms", "must be >= latency_ms"))
    _range(issues, f"{p}.timeout_s", s.timeout_s, 0, 3600.0, lo_open=True, unit=" s")
    _range(issues, f"{p}.uere_m", s.uere_m, 0, 1e6, lo_open=True)


# --- autopilot without GNSS, gpsd, the live view (issue 20) -------------------------------


def _finite_positive(value: float) -> bool:
    return value > 0 and math.isfinite(value)


def _check_autopilot_and_live(cfg: BoatConfig, issues: list[ConfigIssue]) -> None:
    m = cfg.outputs.mavlink
    p = "outputs.mavlink"
    o = m.origin
    if not 1 <= o.target_system <= 255:
        issues.append(ConfigIssue(f"{p}.origin.target_system", "must be in 1..255"))
    if not math.isfinite(o.altitude_m):
        issues.append(ConfigIssue(f"{p}.origin.altitude_m", "must be a finite number"))
    for key in ("interval_s", "refresh_s"):
        if not _finite_positive(getattr(o, key)):
            issues.append(ConfigIssue(f"{p}.origin.{key}", "must be a finite number > 0"))
    if _finite_positive(o.interval_s) and o.refresh_s < o.interval_s:
        issues.append(ConfigIssue(f"{p}.origin.refresh_s", "must be >= origin.interval_s"))
    g = m.gps_input
    if not (_finite_positive(g.rate_hz) and g.rate_hz <= 20.0):
        issues.append(
            ConfigIssue(f"{p}.gps_input.rate_hz", "must be in (0, 20] (ArduPilot: 5 or 10)")
        )
    if not _finite_positive(g.dop_uere_m):
        issues.append(ConfigIssue(f"{p}.gps_input.dop_uere_m", "must be a finite number > 0"))
    for key, top in (("gps_id", 255), ("satellites_visible", 255), ("leap_seconds", 60)):
        if not 0 <= getattr(g, key) <= top:
            issues.append(ConfigIssue(f"{p}.gps_input.{key}", f"must be in 0..{top}"))
    no_origin = cfg.frame.origin == "first_fix" and not any(
        s.role == "gps" for s in cfg.sensors.values()
    )
    if m.enabled and m.mode == "gps_input" and no_origin:
        issues.append(
            ConfigIssue(
                f"{p}.mode",
                "gps_input needs the frame's geodetic origin: set frame.origin = "
                '"configured" (or configure a gps sensor for the first fix)',
            )
        )
    _check_live(cfg.outputs.live, "outputs.live", issues)
    if cfg.outputs.live.enabled and not cfg.outputs.mcap.enabled:
        issues.append(
            ConfigIssue(
                "outputs.live.enabled",
                "the live view serves the recording's channels: needs outputs.mcap.enabled",
            )
        )
    for name, s in cfg.sensors.items():
        sp = f"sensors.{name}"
        if s.transport == "gpsd" and s.format != "gpsd_json":
            issues.append(
                ConfigIssue(f"{sp}.format", 'must be "gpsd_json" with transport = "gpsd"')
            )
        if s.transport == "gpsd" and not 0 <= s.net_port < 65536:
            issues.append(ConfigIssue(f"{sp}.net_port", "must be in 0..65535 (0: 2947)"))


def _check_live(live: Any, p: str, issues: list[ConfigIssue]) -> None:
    if not 0 <= live.port <= 65535:
        issues.append(ConfigIssue(f"{p}.port", "must be in 0..65535 (0: any free port)"))
    if not live.host:
        issues.append(ConfigIssue(f"{p}.host", "required (0.0.0.0: every interface)"))
    if live.backlog < 1:
        issues.append(ConfigIssue(f"{p}.backlog", "must be >= 1"))
    if not (live.max_rate_hz >= 0 and math.isfinite(live.max_rate_hz)):
        issues.append(ConfigIssue(f"{p}.max_rate_hz", "must be a finite number >= 0 (0: all)"))


# --- dump ----------------------------------------------------------------------------------


@functools.cache
def _field_docs(cls: Any) -> dict[str, str]:
    """Attribute docstrings (a string right after ``name: type = default``) of a class."""
    docs: dict[str, str] = {}
    for base in cls.__mro__[1:]:  # a config class's fields include its bases' (link keys)
        if isinstance(base, type) and dataclasses.is_dataclass(base):
            docs.update(_field_docs(base))
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return docs
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    for node, nxt in zip(body, [*body[1:], None], strict=True):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def toml_value(value: Any) -> str:
    """A scalar as TOML text (booleans, integers, floats incl. inf/nan, basic strings)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        if math.isnan(value):
            return "nan"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    raise TypeError(f"cannot write {value!r} as TOML")


def _comment(text: str, out: list[str]) -> None:
    for line in textwrap.wrap(text, 96):
        out.append(f"# {line}")


def _dump_table(obj: Any, path: str, out: list[str], doc: str = "") -> None:
    cls = type(obj)
    docs = _field_docs(cls)  # type: ignore[arg-type]
    tables: list[tuple[str, Any, str]] = []
    if path:
        out.append("")
        if doc:
            _comment(doc, out)
        out.append(f"[{path}]")
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        sub = f"{path}.{f.name}" if path else f.name
        if dataclasses.is_dataclass(value):
            if dataclasses.fields(value):  # a table without keys (NoOptions) says nothing
                tables.append((sub, value, docs.get(f.name, "")))
            continue
        if isinstance(value, dict):
            for k, v in value.items():
                tables.append((f"{sub}.{k}", v, ""))
            continue
        if f.name in docs:
            _comment(docs[f.name], out)
        if value is None:
            out.append(f"# {f.name} = (unset)")
        elif isinstance(value, tuple):
            out.append(f"{f.name} = [{', '.join(toml_value(v) for v in value)}]")
        else:
            out.append(f"{f.name} = {toml_value(value)}")
    for sub, value, doc in tables:
        _dump_table(value, sub, out, doc)


def dump_toml(cfg: Any) -> str:
    """Every field of ``cfg`` (a config dataclass), with its comment, as TOML."""
    out: list[str] = []
    _dump_table(cfg, "", out)
    return "\n".join(out).lstrip("\n") + "\n"


_ = typing  # typing is imported for get_type_hints' evaluation of postponed annotations
