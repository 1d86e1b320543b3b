"""Encoders: simulated readings -> the exact bytes the real devices send.

One module per wire format, each a set of pure functions (reading in, ``bytes`` out) that
say what the device reports for a reading; the byte layouts are the drivers' encoders
(``encode_*`` beside each ``parse_*`` in :mod:`cslam_drivers`), so what the simulator sends
is what the parsers read (layouts in ``docs/protocols.md``):

- :mod:`.nmea`: NMEA 0183 GGA, RMC, GST (GNSS) and HDT, ROT (gyrocompass).
- :mod:`.pd0`: Teledyne RDI PD0 ensembles (fixed + variable leader, bottom track).
- :mod:`.waterlinked`: Water Linked DVL-A50 JSON velocity reports.
- :mod:`.kvh`: KVH DSP-1760 36-byte binary frames with CRC-32/MPEG-2.
- :mod:`.sick`: SICK CoLa-B ``sSN LMDscandata`` telegrams.
"""

from cslam_hil.sim.encoders.kvh import encode_kvh
from cslam_hil.sim.encoders.nmea import (
    encode_gga,
    encode_gps_epoch,
    encode_gst,
    encode_hdt,
    encode_rmc,
    encode_rot,
)
from cslam_hil.sim.encoders.pd0 import encode_pd0
from cslam_hil.sim.encoders.sick import encode_cola_b_scan
from cslam_hil.sim.encoders.waterlinked import encode_waterlinked_velocity

__all__ = [
    "encode_cola_b_scan",
    "encode_gga",
    "encode_gps_epoch",
    "encode_gst",
    "encode_hdt",
    "encode_kvh",
    "encode_pd0",
    "encode_rmc",
    "encode_rot",
    "encode_waterlinked_velocity",
]
