"""The boat configuration as typed dataclasses, one TOML table per class.

Sections mirror the options of the parts they configure: ``[estimator]`` is
:class:`cslam_hil.core.EkfSlamOptions` field by field and ``[laser_features]``
:class:`cslam_hil.core.LaserFeatureOptions` (the C++ options, same names and defaults).
Every field has a default except what only the user can know (a sensor's port). Each field's
comment is what ``cslam-hil config dump`` prints above it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from cslam_hil.core import EkfSlamOptions, LaserFeatureOptions
from cslam_hil.messages.decoder_options import DecoderOptions, NoOptions

__all__ = [
    "BoatConfig",
    "FrameConfig",
    "GpsInputConfig",
    "LinkConfig",
    "LinkProtocolConfig",
    "LiveOutputConfig",
    "MavlinkOriginConfig",
    "MavlinkOutputConfig",
    "McapOutputConfig",
    "MountConfig",
    "NodeConfig",
    "NodeFusionConfig",
    "NodeLinkConfig",
    "NodeVehicleConfig",
    "OutputsConfig",
    "ReorderConfig",
    "SensorConfig",
    "SubmapConfig",
]

Role = Literal["gps", "heading", "yaw_rate", "velocity", "laser", "autopilot"]
Transport = Literal["serial", "tcp", "udp", "file", "gpsd"]


@dataclass(frozen=True, slots=True)
class MountConfig:
    """Where a sensor sits on the boat: body frame x forward, y to port, yaw counter-clockwise."""

    x_m: float = 0.0
    """Forward offset of the sensor's origin from the vehicle reference point, m."""
    y_m: float = 0.0
    """Port-ward offset, m."""
    yaw_deg: float = 0.0
    """Rotation of the sensor's x axis from the bow, counter-clockwise, degrees."""


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """One sensor: how to reach it, how to decode it, what it measures and how well."""

    role: Role
    """What the estimator uses it for."""
    format: str
    """Decoder name from the drivers' format registry (``cslam-hil decode --format``)."""
    decoder: DecoderOptions = field(default_factory=NoOptions)
    """How the format's decoder is set up (what the device's bytes do not say), the
    ``[sensors.NAME.decoder]`` table: its keys depend on the format (``config dump``
    shows them with their defaults), e.g. a KVH FOG's ``output`` ("delta_angle" or
    "rate", as the unit's =ROTFMT)."""
    transport: Transport = "serial"
    """How the bytes arrive ("gpsd": the JSON reports of a gpsd daemon, format "gpsd_json",
    at host:net_port, default 127.0.0.1:2947)."""
    port: str = ""
    """Serial device (``/dev/ttyUSB0``, ``/dev/serial/by-id/...``) or file path; with
    transport "gpsd", the one receiver of gpsd's to watch (empty: every device it has)."""
    baudrate: int = 115200
    """Serial line speed, bits per second (ignored by ptys)."""
    host: str = ""
    """TCP: the sensor's address. UDP: the local address to listen on (empty = all)."""
    net_port: int = 0
    """TCP port of the sensor (SICK 2111/2112) or UDP port to listen on (Velodyne 2368)."""
    mount: MountConfig = field(default_factory=MountConfig)
    """Mounting offset and rotation on the boat."""
    latency_ms: float = 0.0
    """Typical delay from the measurement to its last byte arriving; subtracted from the
    arrival stamp to get the measurement time."""
    max_delay_ms: float = 0.0
    """Longest such delay (latency plus jitter): the reorder buffer holds other sensors'
    data this long for this one."""
    time_source: Literal["arrival", "device"] = "arrival"
    """Where a measurement's time comes from: its arrival stamp minus latency_ms
    ("arrival"), or the device's own stamp ("device": a GNSS fix time, a DVL's time of
    validity) put on the host clock by the smallest (arrival - device stamp) of the last
    clock_window_s, minus latency_ms (then the smallest delay, not the typical one). This
    removes the delay's jitter. Messages without a device stamp, or farther than
    clock_jump_ms from that mapping, are timed by arrival (counted in /health)."""
    clock_window_s: float = 30.0
    """time_source = "device": the window of the smallest-delay search, s (longer: less
    jitter; shorter: follows the device clock's drift more closely)."""
    clock_jump_ms: float = 500.0
    """time_source = "device": a message whose delay differs from the mapping's by more is
    timed by arrival; three in a row are a jump of the device clock (the mapping restarts), ms."""
    timeout_s: float = 2.0
    """Silent longer than this: the sensor is lost and the estimate is degraded."""
    std: float = 0.0
    """Measurement standard deviation in the role's unit, 0 = the role's default:
    gps m (used when the receiver gives neither GST nor HDOP), heading deg,
    velocity m/s (when the DVL gives no figure of merit). Unused by yaw_rate and laser."""
    uere_m: float = 4.0
    """GPS: user equivalent range error, m; horizontal std = HDOP x UERE when no GST."""
    min_fix_quality: int = 1
    """GPS: lowest GGA quality accepted (1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float)."""
    velocity_axes: Literal["instrument", "ship"] = "instrument"
    """DVL: the frame its velocity is given in (see DvlFrame); ship = starboard, forward."""
    read_interval_ms: float = 0.0
    """Read the port at most this often, ms: the bytes of a high-rate sensor (a 1 kHz FOG)
    then arrive a few frames at a time, which costs a fraction of the CPU; with rate_hz set,
    the frames of one read get measurement times spaced 1/rate_hz back from the arrival."""
    rate_hz: float = 0.0
    """Nominal output rate, Hz: a FOG giving delta angles (KVH) needs it to form rates; also
    the expected rate in health reports (0 = not checked)."""
    use: bool = True
    """False: decode and record only (for evaluation against GPS withheld from the filter)."""
    use_for_s: float = 0.0
    """Use the sensor only for this long after the estimator's first message, s (0 = always);
    afterwards decode and record only, counted as withheld (GNSS given for the first minute,
    then kept to score the estimate against)."""
    min_interval_s: float = 0.0
    """GPS, heading, autopilot: use at most one position or heading update per this
    interval, s (0 = every one; up to 5 % early still counts, for stamp jitter); the others
    are counted as decimated. Fixes closer together than the correlation time of their
    errors add little (see correlated_std)."""
    correlated_std: float = 0.0
    """GPS, heading: standard deviation of the slow error successive measurements share
    (multipath and atmosphere for GNSS, a gyrocompass's settling and speed error), in the
    role's unit (gps m, heading deg), 0 = none; each update's variance is inflated to
    std^2 + correlated_std^2 x max(1, correlation_time_s / spacing of used updates)."""
    correlation_time_s: float = 0.0
    """GPS, heading: time constant of that slow error (first-order Gauss-Markov), s; 0 = the
    correlated_std part is white and simply adds to std."""
    remove_earth_rate: bool = False
    """Yaw rate: subtract the vertical component of Earth's rotation, 7.2921150e-5 rad/s x
    sin(latitude), which a FOG senses; the latitude is the local tangent plane's (configured
    origin or first fix), uncompensated (and counted) until one is known."""
    use_heading: bool = False
    """GPS: also use the receiver's true heading (HDT/THS of a dual-antenna receiver) as a
    heading update; off because a single-antenna receiver may send HDT made from its course
    over ground, which is not where the bow points."""


@dataclass(frozen=True, slots=True)
class FrameConfig:
    """The local tangent plane (ENU, metres) the boat's map lives in."""

    origin: Literal["first_fix", "configured"] = "first_fix"
    """Geodetic origin of the plane: the first valid GPS fix, or origin_lat/lon below."""
    origin_lat_deg: float = 0.0
    """Latitude of the configured origin, degrees."""
    origin_lon_deg: float = 0.0
    """Longitude of the configured origin, degrees."""
    initial_yaw_deg: float | None = None
    """Yaw (counter-clockwise from east) of the first sub-map when no sensor gives a heading,
    degrees; unset = wait for the first heading (gyrocompass, GNSS HDT, autopilot)."""
    initial_yaw_std_deg: float = 5.0
    """Standard deviation of the initial yaw when it comes from initial_yaw_deg, degrees."""


@dataclass(frozen=True, slots=True)
class SubmapConfig:
    """When the daemon closes its local sub-map and opens a new one (CLSF)."""

    max_duration_s: float = 120.0
    """Close after this long, seconds (0 = never by time)."""
    max_distance_m: float = 200.0
    """Close after travelling this far, metres (0 = never by distance)."""
    max_features: int = 60
    """Close when the sub-map holds this many features (0 = never by count)."""


@dataclass(frozen=True, slots=True)
class ReorderConfig:
    """Time-ordering of sensor data before the estimator (runtime/reorder_buffer.py)."""

    max_wait_ms: float = 50.0
    """Longest a message is held waiting for older data from slower sensors, ms."""
    late_tolerance_ms: float = 20.0
    """Data at most this much older than what was already processed is used at the
    current time (counted); older data is dropped (counted), ms."""


@dataclass(frozen=True, slots=True)
class McapOutputConfig:
    """The MCAP recording."""

    enabled: bool = True
    """Record at all."""
    directory: str = "logs"
    """Where recordings go; one file per run named <vehicle>_<UTC time>.mcap."""
    spill_directory: str = ""
    """Where the recording goes on when ``directory`` fails (a full disk): a new segment
    <vehicle>_<UTC time>.<n>.mcap, tried after the same directory; "": none."""
    chunk_size_kib: int = 256
    """Chunks close at this size, KiB (smaller: less lost on a crash, worse compression)."""
    flush_interval_s: float = 0.5
    """Chunks also close and reach the OS at least this often, seconds (<= 1)."""
    fsync: bool = False
    """Also fsync at each flush (survives power loss; wears SD cards)."""
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    """Chunk compression."""
    record_decoded: bool = True
    """Record decoded sensor messages besides the raw bytes."""
    point_cloud_hz: float = 1.0
    """Rate of the foxglove.PointCloud view of a lidar's turns (float32 x, y, z, intensity
    in the sensor frame), Hz; 0: none. The raw packets keep every turn; this is what a
    person looks at in Foxglove's 3D panel (a VLP-16 turn is about 0.5 MB here)."""


# --- autopilot without GNSS and the live view (issue 20) -----------------------------------


@dataclass(frozen=True, slots=True)
class MavlinkOriginConfig:
    """SET_GPS_GLOBAL_ORIGIN (and SET_HOME_POSITION) for modes odometry and vision.

    ArduPilot fuses external navigation only once its EKF has an origin, and without GNSS
    nothing else gives it one. The origin sent is the frame's (frame.origin_lat/lon_deg, or
    the first fix), so the autopilot's local frame and ours coincide. It is sent every
    interval_s until the autopilot's GPS_GLOBAL_ORIGIN reports it back, then every
    refresh_s (an autopilot that rebooted has lost it; one that has an origin ignores it)."""

    enabled: bool = True
    """Send the origin (modes odometry and vision; GPS_INPUT brings its own)."""
    altitude_m: float = 0.0
    """Altitude of the origin above mean sea level, m (the waterline of a boat at sea)."""
    set_home: bool = False
    """Also send SET_HOME_POSITION there (RTL returns to the frame origin)."""
    target_system: int = 1
    """The autopilot's MAVLink system id (ArduPilot's SYSID_THISMAV)."""
    interval_s: float = 1.0
    """Resend period while the autopilot has not reported the origin back, s."""
    refresh_s: float = 30.0
    """Resend period once it has, s."""


@dataclass(frozen=True, slots=True)
class GpsInputConfig:
    """The estimate as GPS_INPUT, with its covariance in the accuracy fields.

    horiz_accuracy is the 1-sigma along the position ellipse's major axis (ArduPilot's EKF
    takes it as the fix's standard deviation); HDOP is the horizontal DRMS over dop_uere_m;
    altitude is the origin's (a surface craft's filter estimates no height) with the output's
    fixed vertical variance; velocity north/east from the estimate, no vertical velocity,
    speed accuracy not given (the filter has no velocity state), yaw in centidegrees."""

    rate_hz: float = 5.0
    """GPS_INPUT rate, Hz (5 Hz is the rate ArduPilot expects of a receiver by default,
    GPS1_RATE_MS = 200)."""
    gps_id: int = 0
    """Which of the autopilot's GPS instances this is (0 = GPS1)."""
    dop_uere_m: float = 1.0
    """Range error the DOPs are scaled by: HDOP = horizontal DRMS / dop_uere_m, VDOP likewise.
    1.0 makes them read as metres, so ArduPilot's HDOP gates (GPS_HDOP_GOOD) gate metres."""
    satellites_visible: int = 0
    """Satellite count reported; no satellite is behind the estimate (ArduPilot's EKF checks
    it unless EK3_GPS_CHECK drops that bit)."""
    leap_seconds: int = 18
    """GPS - UTC, s (18 since 2017-01-01), for the GPS week and time of week."""


@dataclass(frozen=True, slots=True)
class LiveOutputConfig:
    """The live view: the recording's channels over the Foxglove WebSocket protocol."""

    enabled: bool = False
    """Serve at all (Foxglove: Open connection, ws://BOAT:port)."""
    host: str = "0.0.0.0"
    """Address to listen on (0.0.0.0: every interface; 127.0.0.1: this machine only)."""
    port: int = 8765
    """TCP port (Foxglove's default is 8765; 0: any free one, as the tests use)."""
    backlog: int = 256
    """Messages queued per client; a slow client loses its oldest ones, never stalls the
    daemon."""
    max_rate_hz: float = 10.0
    """Each topic served at most this often, Hz (0: every record, as recorded); what a
    person watches needs no more, and every message sent costs the boat's CPU."""


# --- end of the issue 20 section --------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MavlinkOutputConfig:
    """The estimate sent to the autopilot."""

    enabled: bool = False
    """Send at all."""
    url: str = "udpout:127.0.0.1:14550"
    """pymavlink connection string (udpout:HOST:PORT, /dev/ttyACM0, tcp:HOST:PORT)."""
    baudrate: int = 921600
    """Serial speed when url is a device."""
    mode: Literal["odometry", "vision", "gps_input"] = "odometry"
    """ODOMETRY (frame LOCAL_FRD / BODY_FRD, as ArduPilot accepts),
    VISION_POSITION_ESTIMATE + VISION_SPEED_ESTIMATE, or GPS_INPUT (the estimate as a GNSS
    receiver's fix, for an autopilot with GPS1_TYPE = 14; see [outputs.mavlink.gps_input])."""
    component_id: int = 197
    """Our MAVLink component id (197 = VISUAL_INERTIAL_ODOMETRY, 191 = ONBOARD_COMPUTER)."""
    heartbeat_hz: float = 1.0
    """HEARTBEAT rate, Hz."""
    origin: MavlinkOriginConfig = field(default_factory=MavlinkOriginConfig)
    """The autopilot's EKF origin (and home) from the boat's frame origin."""
    gps_input: GpsInputConfig = field(default_factory=GpsInputConfig)
    """GPS_INPUT (mode = "gps_input")."""


@dataclass(frozen=True, slots=True)
class OutputsConfig:
    pose_rate_hz: float = 20.0
    """Rate at which the vehicle pose is published (MCAP and MAVLink), Hz."""
    publish_on_update: bool = True
    """Also publish right after every absolute measurement update (GPS, heading, laser),
    so a correction leaves within the processing time, not the publish period."""
    mcap: McapOutputConfig = field(default_factory=McapOutputConfig)
    """Recording."""
    mavlink: MavlinkOutputConfig = field(default_factory=MavlinkOutputConfig)
    """Autopilot output."""
    live: LiveOutputConfig = field(default_factory=LiveOutputConfig)
    """Live view (Foxglove WebSocket)."""


@dataclass(frozen=True, slots=True)
class LinkProtocolConfig:
    """The fleet link's transport and protocol keys, the same for a boat and the node."""

    url: str = "udpout:127.0.0.1:14600"
    """pymavlink connection string of the fleet network: udpout:HOST:PORT (send to a
    fusion node or a MAVLink router), udpin:HOST:PORT (listen; answer each system where
    it was heard from)."""
    component_id: int = 191
    """Our MAVLink component id on the link (191 = ONBOARD_COMPUTER)."""
    key_file: str = ""
    """File holding the 32-byte MAVLink 2 signing secret (32 raw bytes or 64 hex digits),
    shared by the fleet; frames not signed with it are rejected."""
    require_signing: bool = True
    """Refuse to start without key_file (set false only for a bench link)."""
    payload_type: int = 50458
    """TUNNEL payload_type of our frames (private range 32768..65535; 0xC51A)."""
    rate_bytes_per_s: float = 4000.0
    """Byte budget on the wire, bytes per second (SiK radios carry 57-64 kbit/s in all)."""
    burst_bytes: int = 640
    """Bytes that may leave at once within the budget (at least one frame, 158 B)."""
    ack_timeout_s: float = 1.0
    """Resend when no acknowledgement came this long after a send pass, seconds."""
    max_retries: int = 20
    """Resend passes before a transfer is given up (a sub-map is then queued again)."""
    reassembly_timeout_s: float = 30.0
    """An incomplete incoming message with no new chunk this long is dropped, seconds."""
    heartbeat_hz: float = 1.0
    """HEARTBEAT rate on the link (routers and the fusion node learn where we are), Hz."""
    max_message_kib: int = 256
    """Largest message accepted from the link, KiB (a sub-map of n states is about 2 n^2
    bytes: 256 KiB is some 175 features, against 31 kB for submap.max_features = 60);
    longer transfers are refused at their first chunk."""
    signing_state: str = ""
    """File keeping every sender's last signing timestamp (and ours) across restarts, so
    that frames captured before a restart are rejected after it; empty:
    link-signing-<our system id>.json in the recording's directory."""


@dataclass(frozen=True, slots=True)
class LinkConfig(LinkProtocolConfig):
    """Inter-vehicle link (sub-maps out, origin updates in)."""

    enabled: bool = False
    """Send closed sub-maps to the fusion node and accept its close requests and origins."""
    node_system_id: int = 250
    """MAVLink system id of the fusion node (sub-maps go there; only its requests count)."""
    fusion_node: bool = False
    """This daemon also runs the fusion node role (not supported: run cslam-hil fusion-node)."""


@dataclass(frozen=True, slots=True)
class NodeLinkConfig(LinkProtocolConfig):
    """The fusion node's side of the fleet link."""

    url: str = "udpin:0.0.0.0:14600"
    """pymavlink connection string: udpin:HOST:PORT listens and answers each boat where its
    signed frames came from; udpout:HOST:PORT sends to a MAVLink router."""


@dataclass(frozen=True, slots=True)
class NodeVehicleConfig:
    """One boat the fusion node fuses."""

    vehicle_id: int
    """The boat's vehicle_id (its MAVLink system id on the link)."""


@dataclass(frozen=True, slots=True)
class NodeFusionConfig:
    """When and how the node fuses (cslam_hil.runtime.fusion_node.FusionNodeOptions)."""

    period_s: float = 5.0
    """Fuse every this often, seconds."""
    first_s: float = 60.0
    """First fusion this long after the start, seconds (the boats' first sub-maps, taken
    with GNSS, are in the global frame)."""
    collect_timeout_s: float = 3.0
    """After asking the boats to close their sub-maps, fuse those that came within this
    long, seconds (a sub-map coming later joins the next fusion)."""
    association: Literal["gated", "known_ids"] = "gated"
    """Feature association between a sub-map and the global map: gated (Mahalanobis gate,
    JCBB among competing candidates) or known_ids (the boats' feature labels agree)."""
    send_global_map: bool = True
    """After each fusion, send every boat the global map (float32 positions and 2x2
    covariances, 20 bytes a feature) to record on /map/global; false saves the radio."""


@dataclass(frozen=True, slots=True)
class NodeConfig:
    """The fusion node: ``cslam-hil fusion-node --config node.toml``."""

    system_id: int = 250
    """Our MAVLink system id on the link (the boats' link.node_system_id)."""
    name: str = "fusion-node"
    """Name in logs and the recording's file name."""
    vehicles: dict[str, NodeVehicleConfig] = field(default_factory=dict)
    """The boats, by name."""
    fusion: NodeFusionConfig = field(default_factory=NodeFusionConfig)
    """Fusion schedule and association."""
    link: NodeLinkConfig = field(default_factory=NodeLinkConfig)
    """Fleet link."""
    mcap: McapOutputConfig = field(default_factory=McapOutputConfig)
    """Recording (fusion summaries, the global map, received sub-maps, link health)."""
    live: LiveOutputConfig = field(default_factory=LiveOutputConfig)
    """Live view of the recording's channels (Foxglove WebSocket)."""


@dataclass(frozen=True, slots=True)
class BoatConfig:
    """One boat: ``cslam-hil run --config boat.toml``."""

    vehicle_id: int
    """Fleet-wide vehicle number, 1..255; also the MAVLink system id."""
    name: str = ""
    """Human name (log file names, status texts); default boat<vehicle_id>."""
    tick_ms: float = 10.0
    """Period of the fusion loop's housekeeping tick (timeouts, publish rate, flushes), ms."""
    sensors: dict[str, SensorConfig] = field(default_factory=dict)
    """The sensors, by name."""
    frame: FrameConfig = field(default_factory=FrameConfig)
    """Local tangent plane."""
    estimator: EkfSlamOptions = field(default_factory=EkfSlamOptions)
    """The local EKF-SLAM filter (cslam_hil.core.EkfSlamOptions)."""
    laser_features: LaserFeatureOptions = field(default_factory=LaserFeatureOptions)
    """Feature extraction from scans (cslam_hil.core.LaserFeatureOptions)."""
    submap: SubmapConfig = field(default_factory=SubmapConfig)
    """Sub-map policy."""
    reorder: ReorderConfig = field(default_factory=ReorderConfig)
    """Reorder buffer."""
    outputs: OutputsConfig = field(default_factory=OutputsConfig)
    """Outputs."""
    link: LinkConfig = field(default_factory=LinkConfig)
    """Fleet link."""

    @property
    def display_name(self) -> str:
        return self.name or f"boat{self.vehicle_id}"
