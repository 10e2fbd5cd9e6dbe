"""Where the source is: azimuth and zenith angle seen from the reflector's sphere centre.

astropy does the astronomy (ICRS -> AltAz at the F origin, no refraction: radio) with its
bundled IERS tables only, never a download. Azimuth is clockwise from north; the unit vector
to the source in F (ENU at the origin) is ``(sin za sin az, sin za cos az, cos za)``.
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def _offline_astropy() -> None:
    from astropy.utils import iers

    iers.conf.auto_download = False
    iers.conf.auto_max_age = None
    iers.conf.iers_degraded_accuracy = "warn"


def source_az_za(
    ra: str,
    dec: str,
    times_posix: Array,
    origin_ecef_m: tuple[float, float, float],
    frame: str = "icrs",
) -> tuple[Array, Array]:
    """Azimuth and zenith angle (rad) of a source at POSIX times, seen from ``origin_ecef_m``."""
    _offline_astropy()
    import astropy.units as u
    from astropy.coordinates import AltAz, EarthLocation, SkyCoord
    from astropy.time import Time

    t = np.asarray(times_posix, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ERFA "dubious year" and IERS notes: offline on purpose
        loc = EarthLocation.from_geocentric(*origin_ecef_m, unit=u.m)
        when = Time(t, format="unix", scale="utc")
        src = SkyCoord(ra, dec, frame=frame)
        altaz = src.transform_to(AltAz(obstime=when, location=loc, pressure=0 * u.hPa))
        az = np.asarray(altaz.az.to_value(u.rad), dtype=float)
        za = np.pi / 2.0 - np.asarray(altaz.alt.to_value(u.rad), dtype=float)
    return np.unwrap(az), za


def unit_from_az_za(az: Array, za: Array) -> Array:
    """(N, 3) unit vectors in ENU (F) of azimuths (clockwise from north) and zenith angles."""
    az = np.asarray(az, dtype=float)
    za = np.asarray(za, dtype=float)
    return np.stack([np.sin(za) * np.sin(az), np.sin(za) * np.cos(az), np.cos(za)], axis=-1)


def az_za_from_unit(s: Array) -> tuple[Array, Array]:
    """Inverse of ``unit_from_az_za`` (az in [0, 2 pi))."""
    s = np.asarray(s, dtype=float)
    az = np.mod(np.arctan2(s[..., 0], s[..., 1]), 2.0 * np.pi)
    za = np.arccos(np.clip(s[..., 2] / np.linalg.norm(s, axis=-1), -1.0, 1.0))
    return az, za
