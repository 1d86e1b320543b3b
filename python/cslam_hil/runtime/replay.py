"""Exact replay: the raw channels of a recording through a new core, on recorded clocks.

The recorded events (``/raw/<sensor>`` data and connection events, ``/cslam/tick`` ticks)
are fed in their recorded sequence order with their recorded stamps to a fresh
:class:`~cslam_hil.runtime.boat_core.BoatCore` built from the same configuration (the one
stored in the file's metadata, unless another is given): the same decoders see the same
chunks, the reorder buffer and health see the same times, the filter gets the same calls,
so the estimates are bit-identical (the ``/estimate`` records compare equal byte for
byte). With a different configuration the same raw data is re-processed under the new
settings.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cslam_hil.config import BoatConfig, load_config, parse_config
from cslam_hil.messages import Stamp, link_event_from_json
from cslam_hil.recording import (
    McapRecorder,
    ReadReport,
    RecordedMessage,
    read_messages,
    read_metadata,
)
from cslam_hil.recording.boat_recorder import LINK_TOPIC, RAW_PREFIX, TICK_TOPIC
from cslam_hil.recording.rawchunk import decode_raw
from cslam_hil.runtime.boat_core import BoatCore
from cslam_hil.runtime.clock import ReplayClock
from cslam_hil.runtime.wiring import build_core

__all__ = ["ReplayResult", "feed_events", "recorded_config", "recorded_events", "replay"]


@dataclass(frozen=True, slots=True)
class ReplayResult:
    core: BoatCore
    report: ReadReport
    events: int


def recorded_config(path: str | Path) -> BoatConfig:
    meta = read_metadata(path).get("cslam")
    if meta is None or "config" not in meta:
        raise ValueError(f"{path}: no recorded configuration; pass --config")
    data = _upgrade(tomllib.loads(meta["config"]))
    return parse_config(data, source=f"{path} (recorded)")


def _upgrade(data: dict[str, Any]) -> dict[str, Any]:
    """A configuration recorded by an older version, in today's keys: a KVH sensor's
    ``kvh_output`` is its decoder table's ``output`` since the decoders have options."""
    for s in data.get("sensors", {}).values():
        if isinstance(s, dict) and "kvh_output" in s:
            output = s.pop("kvh_output")
            if s.get("format") == "kvh":
                s.setdefault("decoder", {}).setdefault("output", output)
    return data


def recorded_events(
    log_path: str | Path, *, apply_link: bool = True
) -> tuple[list[RecordedMessage], ReadReport]:
    """The recording's core events (raw data and connections, ticks, and the link's unless
    ``apply_link`` is False) in their recorded sequence order."""
    messages, report = read_messages(log_path)
    events = sorted(
        (
            m
            for m in messages
            if m.topic.startswith(RAW_PREFIX)
            or m.topic == TICK_TOPIC
            or (apply_link and m.topic == LINK_TOPIC)
        ),
        key=lambda m: m.sequence,
    )
    return events, report


def feed_events(core: BoatCore, events: list[RecordedMessage]) -> None:
    """``events`` (from :func:`recorded_events`) into ``core`` with their recorded stamps,
    ending with the recorded final tick (or one at the last stamp: a recovered log of a
    killed daemon has none). Raw data of sensors the core does not know is skipped."""
    clock = ReplayClock()
    finished = False
    for m in events:
        if m.topic in (LINK_TOPIC, TICK_TOPIC):
            # JSON events carry their stamps beside their content.
            obj = json.loads(m.data)
            stamp = Stamp(host_mono_ns=obj.pop("host_mono_ns"), host_utc_ns=obj.pop("host_utc_ns"))
            clock.set(stamp)
            if m.topic == LINK_TOPIC:
                core.on_link(link_event_from_json(obj), stamp)
                continue
            if obj.get("final"):
                core.finish(stamp)
                finished = True
            else:
                core.on_tick(stamp)
            continue
        kind, mono, utc, data = decode_raw(m.data)
        stamp = Stamp(host_mono_ns=mono, host_utc_ns=utc)
        clock.set(stamp)
        sensor = m.topic[len(RAW_PREFIX) :]
        if sensor not in core.cfg.sensors:
            continue
        if kind == "data":
            core.on_data(sensor, data, stamp)
        else:
            core.on_connection(sensor, kind == "open", stamp)
    if not finished:
        core.finish(clock.now())


def replay(
    log_path: str | Path,
    out_path: str | Path | None,
    config: BoatConfig | str | Path | None = None,
    *,
    apply_link: bool = True,
    metadata: dict[str, str] | None = None,
) -> ReplayResult:
    """Replay ``log_path`` (see the module docstring) into ``out_path``.

    ``apply_link=False`` leaves out the fleet link's events (the fusion node's sub-map
    closings and origin updates): the boat's own data re-run as a single boat. The new
    file keeps the source's metadata (vehicle, origin, ...) updated by ``metadata``.
    """
    if config is None:
        cfg = recorded_config(log_path)
    elif isinstance(config, BoatConfig):
        cfg = config
    else:
        cfg = load_config(config)
    events, report = recorded_events(log_path, apply_link=apply_link)
    recorder = None
    if out_path is not None:
        from cslam_hil.config import dump_toml

        source_meta = read_metadata(log_path).get("cslam", {})
        recorder = McapRecorder(
            out_path,
            metadata={
                **source_meta,
                "config": dump_toml(cfg),
                "replayed_from": str(log_path),
                **(metadata or {}),
            },
        )
    core = build_core(cfg, recorder)
    try:
        feed_events(core, events)
    finally:
        if recorder is not None:
            recorder.close()
    return ReplayResult(core, report, len(events))
