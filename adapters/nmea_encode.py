"""NMEA 0183 GNSS sentences written: GGA, GST, RMC, VTG, ZDA (the simulator's receivers).

Each encoder returns one sentence with its checksum and CRLF; times are POSIX seconds, written
to the centisecond; latitudes and longitudes with 8 decimals of minutes. The decoders are in
:mod:`adapters.nmea`, which re-exports these names.
"""

from __future__ import annotations

import datetime as _dt

from adapters.nmea_fields import KNOTS_TO_MPS, checksum

UNIX_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=_dt.UTC)


def _sentence(body: str) -> bytes:
    """``$body*CS`` and CRLF: ``body`` is the talker and type, then the fields, comma-separated."""
    raw = body.encode("ascii")
    return b"$" + raw + b"*%02X\r\n" % checksum(raw)


def _date(t: float) -> _dt.datetime:
    """The UTC date of ``t`` (to the centisecond, as ``_hms``)."""
    return UNIX_EPOCH + _dt.timedelta(days=round(t * 100.0) // 8640000)


def _hms(t: float) -> str:
    """The UTC time field of ``t``, to the centisecond."""
    rem = round(t * 100.0) % 8640000
    hh, rem = divmod(rem, 360000)
    mm, rem = divmod(rem, 6000)
    ss, c = divmod(rem, 100)
    return f"{hh:02d}{mm:02d}{ss:02d}.{c:02d}"


def _angle(value_deg: float, deg_digits: int, hemis: str) -> str:
    """An angle's two fields: its degrees and minutes, and its hemisphere."""
    units = round(abs(value_deg) * 60.0 * 1e8)
    deg, mins = divmod(units, 60 * 10**8)
    whole, frac = divmod(mins, 10**8)
    hemi = hemis[0] if value_deg >= 0 else hemis[1]
    return f"{deg:0{deg_digits}d}{whole:02d}.{frac:08d},{hemi}"


def _position(lat_deg: float, lon_deg: float) -> str:
    """The latitude, N/S, longitude and E/W fields of a sentence."""
    return f"{_angle(lat_deg, 2, 'NS')},{_angle(lon_deg, 3, 'EW')}"


def encode_gga(
    t: float,
    lat_deg: float,
    lon_deg: float,
    alt_msl_m: float,
    geoid_sep_m: float,
    quality: int,
    n_sats: int = 20,
    hdop: float = 0.6,
    talker: str = "GN",
) -> bytes:
    """Return a GGA sentence (8 decimals of minutes, 4 of height) with checksum and CRLF."""
    return _sentence(
        f"{talker}GGA,{_hms(t)},{_position(lat_deg, lon_deg)},{int(quality)},{int(n_sats):02d},"
        f"{hdop:.1f},{alt_msl_m:.4f},M,{geoid_sep_m:.4f},M,,"
    )


def encode_gst(
    t: float, sigma_lat_m: float, sigma_lon_m: float, sigma_alt_m: float, talker: str = "GN"
) -> bytes:
    """Return a GST sentence carrying the 1-sigma of latitude, longitude, altitude (m)."""
    major, minor = max(sigma_lat_m, sigma_lon_m), min(sigma_lat_m, sigma_lon_m)
    orient = 0.0 if sigma_lat_m >= sigma_lon_m else 90.0
    return _sentence(
        f"{talker}GST,{_hms(t)},,{major:.4f},{minor:.4f},{orient:.1f},"
        f"{sigma_lat_m:.4f},{sigma_lon_m:.4f},{sigma_alt_m:.4f}"
    )


def encode_rmc(
    t: float,
    lat_deg: float,
    lon_deg: float,
    speed_mps: float,
    track_deg: float,
    mode: str = "R",
    talker: str = "GN",
) -> bytes:
    """Return an RMC sentence (speed in knots with 3 decimals, course with 3)."""
    return _sentence(
        f"{talker}RMC,{_hms(t)},A,{_position(lat_deg, lon_deg)},{speed_mps / KNOTS_TO_MPS:.3f},"
        f"{track_deg % 360.0:.3f},{_date(t):%d%m%y},,,{mode}"
    )


def encode_vtg(track_deg: float, speed_mps: float, mode: str = "R", talker: str = "GN") -> bytes:
    """Return a VTG sentence (course true, speed in knots and km/h)."""
    knots, kmh = speed_mps / KNOTS_TO_MPS, speed_mps * 3.6
    return _sentence(f"{talker}VTG,{track_deg % 360.0:.3f},T,,M,{knots:.3f},N,{kmh:.3f},K,{mode}")


def encode_zda(t: float, talker: str = "GN") -> bytes:
    """Return a ZDA sentence (UTC time and date, zone 00:00)."""
    date = _date(t)
    return _sentence(f"{talker}ZDA,{_hms(t)},{date.day:02d},{date.month:02d},{date.year:04d},00,00")
