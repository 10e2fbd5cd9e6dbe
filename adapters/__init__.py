"""Device I/O: the sensors' wire formats (both directions), their transports and supervision.

Codecs (bytes <-> :mod:`fusion.types` samples; the simulator encodes with the same code):

- :mod:`adapters.kvh`: KVH 1750-style 36-byte IMU frames decoded, sequence gaps and
  re-sequencing; the frame and its CRC-32/MPEG-2 in :mod:`adapters.kvh_frame`, receive times
  smoothed against the frame counter in :mod:`adapters.seq_clock`, the rate limit in
  :mod:`adapters.token_bucket`, a block read column-wise in :mod:`adapters.kvh_block`.
- :mod:`adapters.nmea`: NMEA GGA/GST/RMC/VTG/ZDA; a per-sentence decoder with gpsd's TPV
  names and an epoch decoder giving ``GnssFix``; the encoders in :mod:`adapters.nmea_encode`,
  one sentence's fields in :mod:`adapters.nmea_fields`, a block by table in
  :mod:`adapters.nmea_block`.
- :mod:`adapters.geocom`: Leica GeoCOM requests/replies (optional CRC-16/ARC), the polling
  driver, and the capture decoder that rebuilds the driver's observations.
- :mod:`adapters.wxt`: Vaisala WXT composite messages. :mod:`adapters.actuators`: JSON.

Every decoder is built from plain parameters, has ``feed(data: bytes, t_rx: float) -> list``
taking arbitrary chunks (GeoCOM's capture decoder also takes ``direction``), never raises
on bad input, and keeps ``stats`` (:class:`adapters.stats.DecoderStats`: frames, bytes,
``dropped`` by reason, ``flagged`` remarks, ``last_t``). Lines are cut by
:class:`adapters.framing.LineFramer`.

Links: :mod:`adapters.transports` (``serial://``, ``udp://`` listen, ``tcp://`` connect) and
:mod:`adapters.supervisor` (:class:`SensorSupervisor`: connect, read, decode, reconnect with
capped exponential backoff and jitter; state as a dataclass snapshot). Only ``fusion.types``
of the project is imported here.
"""
