"""NMEA 0183 GNSS sentences written: GGA, GST, RMC, VTG, ZDA (the simulator's receivers).

Each encoder returns one sentence with its checksum and CRLF; times are POSIX seconds, written
to the centisecond; latitudes and longitudes with 8 decimals of minutes. The decoders are in
:mod:`adapters.nmea`, which re-exports these names.
"""

from __future__ import annotations

import datetime as _dt

from adapters.nmea_fields import KNOTS_TO_MPS, checksum

UNIX_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=_dt.UTC)


def _sentence(fields: list[str]) -> bytes:
    body = ",".join(fields).encode("ascii")
    return b"$" + body + b"*%02X\r\n" % checksum(body)


def _split_time(t: float) -> tuple[_dt.datetime, str]:
    cs = round(t * 100.0)
    day, rem = divmod(cs, 8640000)
    date = UNIX_EPOCH + _dt.timedelta(days=day)
    hh, rem = divmod(rem, 360000)
    mm, rem = divmod(rem, 6000)
    ss, c = divmod(rem, 100)
    return date, f"{hh:02d}{mm:02d}{ss:02d}.{c:02d}"


def _angle(value_deg: float, deg_digits: int, hemis: str) -> tuple[str, str]:
    units = round(abs(value_deg) * 60.0 * 1e8)
    deg, mins = divmod(units, 60 * 10**8)
    whole, frac = divmod(mins, 10**8)
    return f"{deg:0{deg_digits}d}{whole:02d}.{frac:08d}", hemis[0] if value_deg >= 0 else hemis[1]


def _position(lat_deg: float, lon_deg: float) -> tuple[str, str, str, str]:
    """The latitude, N/S, longitude and E/W fields of a sentence."""
    lat, ns = _angle(lat_deg, 2, "NS")
    lon, ew = _angle(lon_deg, 3, "EW")
    return lat, ns, lon, ew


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
    _, hms = _split_time(t)
    return _sentence(
        [
            f"{talker}GGA",
            hms,
            *_position(lat_deg, lon_deg),
            str(int(quality)),
            f"{int(n_sats):02d}",
            f"{hdop:.1f}",
            f"{alt_msl_m:.4f}",
            "M",
            f"{geoid_sep_m:.4f}",
            "M",
            "",
            "",
        ]
    )


def encode_gst(
    t: float, sigma_lat_m: float, sigma_lon_m: float, sigma_alt_m: float, talker: str = "GN"
) -> bytes:
    """Return a GST sentence carrying the 1-sigma of latitude, longitude, altitude (m)."""
    _, hms = _split_time(t)
    major, minor = max(sigma_lat_m, sigma_lon_m), min(sigma_lat_m, sigma_lon_m)
    orient = 0.0 if sigma_lat_m >= sigma_lon_m else 90.0
    return _sentence(
        [
            f"{talker}GST",
            hms,
            "",
            f"{major:.4f}",
            f"{minor:.4f}",
            f"{orient:.1f}",
            f"{sigma_lat_m:.4f}",
            f"{sigma_lon_m:.4f}",
            f"{sigma_alt_m:.4f}",
        ]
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
    date, hms = _split_time(t)
    return _sentence(
        [
            f"{talker}RMC",
            hms,
            "A",
            *_position(lat_deg, lon_deg),
            f"{speed_mps / KNOTS_TO_MPS:.3f}",
            f"{track_deg % 360.0:.3f}",
            date.strftime("%d%m%y"),
            "",
            "",
            mode,
        ]
    )


def encode_vtg(track_deg: float, speed_mps: float, mode: str = "R", talker: str = "GN") -> bytes:
    """Return a VTG sentence (course true, speed in knots and km/h)."""
    return _sentence(
        [
            f"{talker}VTG",
            f"{track_deg % 360.0:.3f}",
            "T",
            "",
            "M",
            f"{speed_mps / KNOTS_TO_MPS:.3f}",
            "N",
            f"{speed_mps * 3.6:.3f}",
            "K",
            mode,
        ]
    )


def encode_zda(t: float, talker: str = "GN") -> bytes:
    """Return a ZDA sentence (UTC time and date, zone 00:00)."""
    date, hms = _split_time(t)
    return _sentence(
        [
            f"{talker}ZDA",
            hms,
            f"{date.day:02d}",
            f"{date.month:02d}",
            f"{date.year:04d}",
            "00",
            "00",
        ]
    )
