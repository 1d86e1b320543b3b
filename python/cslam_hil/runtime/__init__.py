"""The boat runtime: sources -> reorder buffer -> estimator -> outputs, on one clock.

- ``daemon.py``: the asyncio loop of ``cslam-hil run`` (reads the sources, ticks the core);
- ``wiring.py``: a configuration -> transports, sources (decoders) and the core;
- ``boat_core.py``: the event core (data, ticks, connections, link events -> estimates);
- ``timing.py``, ``device_clock.py``: measurement times, device clocks, latency;
- ``reorder_buffer.py``, ``health.py``, ``estimator.py``: the core's parts;
- ``replay.py``: a recording's events through a new core (``cslam-hil replay``);
- ``mavlink_out.py``, ``boat_link.py``: the outputs to the autopilot and the fleet link;
- ``fusion_node.py``, ``fusion_node_service.py``, ``node_log.py``: the fusion node (CLSF).

The recording of a boat is ``cslam_hil.recording.boat_recorder``.
"""
