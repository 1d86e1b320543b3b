"""A fusion node's log read back for a takeover: its sub-maps and the fusions they went into.

The node records every sub-map it receives on ``/link/submap`` (the decoded values, exact
in JSON) and every fusion on ``/fusion/summary`` (the vehicles fused, in order, with their
sub-map sequences and the round). :func:`read_node_log` turns those into the list of
fusions to redo, in file order, so that a fresh node re-fusing them gets the same global
map bit for bit (:meth:`~cslam_hil.runtime.fusion_node_service.FusionNodeService.resume`).
A log cut short (the node was killed) is read up to its last complete chunk; sub-maps it
holds that no fusion used are returned as pending.

A summary written before sequences were recorded is matched to the sub-maps by order: the
node fuses each boat's sub-maps in sequence order from the first one it heard, each once.
Pure: reads the file, no other I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cslam_hil.messages import ClosedSubmap
from cslam_hil.recording import read_messages

__all__ = ["SUBMAP_TOPIC", "SUMMARY_TOPIC", "LoggedFusion", "NodeLog", "read_node_log"]

SUBMAP_TOPIC = "/link/submap"
SUMMARY_TOPIC = "/fusion/summary"
_MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class LoggedFusion:
    """One ``FusionNode.fuse`` call of the original node."""

    t_ns: int
    round: int | None
    """The link round it belonged to (None in a log of a node without rounds)."""
    submaps: dict[str, ClosedSubmap]
    """The sub-maps fused, by vehicle name, in the node's order."""
    summary: dict[str, Any]
    """The logged summary, to check the re-fusion against."""


@dataclass(frozen=True)
class NodeLog:
    path: str
    complete: bool
    """The file had its summary and footer (else: recovered up to its last whole chunk)."""
    error: str | None
    """Why the scan of a recovered file stopped."""
    fusions: list[LoggedFusion]
    received: dict[str, dict[int, ClosedSubmap]]
    """Every sub-map logged, by vehicle name and sequence."""
    rounds: dict[str, int] = field(default_factory=dict)
    """Per vehicle, the last round its sub-maps answered."""
    answered: dict[tuple[str, int], int] = field(default_factory=dict)
    """Per (vehicle, sequence), the round the sub-map answered (0: the boat's own close)."""

    @property
    def last_round(self) -> int:
        fused = [f.round for f in self.fusions if f.round is not None]
        return max([*fused, *self.rounds.values(), 0])


def _floats(d: Any, key: str) -> tuple[float, ...]:
    return tuple(float(v) for v in d[key])


def _submap(d: Any) -> ClosedSubmap:
    """The sub-map of a ``/link/submap`` record (JSON floats are exact: repr round-trips)."""
    o = _floats(d, "origin")
    if len(o) != 3:
        raise ValueError(f"origin has {len(o)} values")
    c = ClosedSubmap(
        vehicle_id=int(d["vehicle_id"]),
        sequence=int(d["sequence"]),
        opened_ns=int(d["opened_ns"]),
        closed_ns=int(d["closed_ns"]),
        origin=(o[0], o[1], o[2]),
        origin_covariance=_floats(d, "origin_covariance"),
        state=_floats(d, "state"),
        covariance=_floats(d, "covariance"),
        feature_ids=tuple(int(i) for i in d["feature_ids"]),
        reason=str(d["reason"]),
        feature_confirmed=tuple(bool(b) for b in d.get("feature_confirmed", ())),
        vehicle_state_dim=int(d.get("vehicle_state_dim", 3)),
    )
    n = len(c.state)
    if len(c.covariance) != n * n or len(c.origin_covariance) != 9:
        raise ValueError("covariance sizes do not match the state")
    return c


def read_node_log(path: str | Path, fleet: dict[str, int]) -> NodeLog:
    """The fusions and sub-maps of the node log ``path`` for a node fusing ``fleet`` (name ->
    vehicle id); :class:`ValueError` naming the file when it is unreadable, not a node's
    log, or inconsistent (a fusion of a sub-map the log does not hold)."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            magic = f.read(len(_MCAP_MAGIC))
    except OSError as exc:
        raise ValueError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if magic != _MCAP_MAGIC:
        raise ValueError(f"{p}: not an MCAP file")
    records, report = read_messages(p, topics=[SUBMAP_TOPIC, SUMMARY_TOPIC])
    if not records:
        why = f" (read stopped: {report.error})" if report.error else ""
        raise ValueError(
            f"{p}: not a fusion node log: no {SUBMAP_TOPIC} or {SUMMARY_TOPIC} records{why}"
        )
    names = {vid: name for name, vid in fleet.items()}
    received: dict[str, dict[int, ClosedSubmap]] = {}
    rounds: dict[str, int] = {}
    answered: dict[tuple[str, int], int] = {}
    summaries: list[dict[str, Any]] = []
    for i, m in enumerate(records):
        try:
            d = m.json()
            if m.topic == SUMMARY_TOPIC:
                if not isinstance(d.get("vehicles"), list) or not isinstance(d.get("t_ns"), int):
                    raise ValueError("no vehicles or t_ns")
                summaries.append(d)
                continue
            c = _submap(d)
            rnd = int(d.get("round", 0))
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{p}: record {i} on {m.topic} is not valid: {exc}") from None
        name = names.get(c.vehicle_id)
        if name is None:
            raise ValueError(
                f"{p}: sub-map of vehicle {c.vehicle_id}, which is not one of this node's "
                f"boats ({', '.join(f'{n} ({v})' for n, v in fleet.items())})"
            )
        if c.sequence in received.setdefault(name, {}):
            continue  # (not written by a node: it records each sub-map once)
        received[name][c.sequence] = c
        answered[(name, c.sequence)] = rnd
        rounds[name] = max(rounds.get(name, 0), rnd)
    fusions: list[LoggedFusion] = []
    next_seq = {n: min(s) for n, s in received.items()}  # for summaries without sequences
    for d in summaries:
        vehicles = [str(v) for v in d["vehicles"]]
        seqs = d.get("sequences")
        if seqs is None:
            seqs = [next_seq.get(n, -1) for n in vehicles]
        if len(seqs) != len(vehicles):
            raise ValueError(f"{p}: fusion at t_ns {d['t_ns']}: sequences do not match vehicles")
        batch: dict[str, ClosedSubmap] = {}
        for name, seq in zip(vehicles, seqs, strict=True):
            got = received.get(name, {}).get(int(seq))
            if got is None:
                raise ValueError(
                    f"{p}: fusion at t_ns {d['t_ns']} used sub-map {seq} of {name!r}, "
                    "which the log does not hold"
                )
            batch[name] = got
            next_seq[name] = int(seq) + 1
        logged_round = d.get("round")
        fusions.append(
            LoggedFusion(d["t_ns"], None if logged_round is None else int(logged_round), batch, d)
        )
    return NodeLog(str(p), report.complete, report.error, fusions, received, rounds, answered)
