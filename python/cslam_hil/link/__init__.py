"""The inter-vehicle link: closed sub-maps to the fusion node; close requests, fused origins
and the global map back, over MAVLink 2 TUNNEL frames, signed (see docs/architecture.md and
docs/protocols.md, the fleet link).

Layers, each sans-I/O but the last: :mod:`~cslam_hil.link.codec` (messages <-> bytes),
:mod:`~cslam_hil.link.transfer` (chunks, selective ACKs, resends, rate budget),
:mod:`~cslam_hil.link.framing` (TUNNEL frames, signing), :mod:`~cslam_hil.link.endpoint`
(the three together), :mod:`~cslam_hil.link.udp` (an endpoint on a UDP socket in asyncio).
"""

from cslam_hil.link.codec import (
    CloseRequest,
    GlobalMap,
    Kind,
    LinkMessage,
    OriginUpdate,
    SubmapMessage,
    decode,
    encode,
    quantize,
)
from cslam_hil.link.endpoint import LinkEndpoint, Received
from cslam_hil.link.framing import DEFAULT_PAYLOAD_TYPE, TunnelFraming, read_key_file
from cslam_hil.link.transfer import TransferCounters, TransferEndpoint, TransferOptions

__all__ = [
    "DEFAULT_PAYLOAD_TYPE",
    "CloseRequest",
    "GlobalMap",
    "Kind",
    "LinkEndpoint",
    "LinkMessage",
    "OriginUpdate",
    "Received",
    "SubmapMessage",
    "TransferCounters",
    "TransferEndpoint",
    "TransferOptions",
    "TunnelFraming",
    "decode",
    "encode",
    "quantize",
    "read_key_file",
]
