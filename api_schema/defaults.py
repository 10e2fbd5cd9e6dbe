"""The reference FAST layout: two SINS, six RTK antennas, six total stations, weather, encoders.

Used by ``feednav demo``, the simulator's scenarios, ``config/feednav.example.toml`` and the
tests. The real plant's coordinates are not public; these are plausible (DESIGN §3). This is
the one home of the total-station piers: ``fusion`` has no plant table of its own (it imports
nothing of the project); ``service.navconfig`` passes these into it.
"""

from __future__ import annotations

import math

from api_schema.config import (
    ActuatorSensor,
    FeedNavConfig,
    GnssSensor,
    ImuSensor,
    Mounting,
    Sensor,
    TotalStationSensor,
    WeatherSensor,
)

ANTENNA_RING_RADIUS_M = 6.5
ANTENNA_HEIGHT_M = 1.2
# (horizontal radius from the F origin, azimuth clockwise from north, both of the pier)
STATION_PIERS: tuple[tuple[float, float], ...] = (
    (100.0, 20.0),
    (150.0, 80.0),
    (200.0, 140.0),
    (230.0, 200.0),
    (130.0, 260.0),
    (180.0, 320.0),
)
STATION_PRISMS = ("p1", "p1", "p1", "p1", "p2", "p3")
REFLECTOR_RADIUS_M = 300.0
PIER_DEPTH_M = 5.0  # ground under the reflector surface at a pier
INSTRUMENT_HEIGHT_M = 1.5  # instrument centre above the pier's ground


def station_position_F(radius_m: float, azimuth_deg: float) -> tuple[float, float, float]:
    """A pier on the ground under the reflector surface, the instrument centre above it."""
    z = -math.sqrt(REFLECTOR_RADIUS_M**2 - radius_m**2) - PIER_DEPTH_M + INSTRUMENT_HEIGHT_M
    az = math.radians(azimuth_deg)
    return (round(radius_m * math.sin(az), 4), round(radius_m * math.cos(az), 4), round(z, 4))


def station_hz_zero_deg(i: int) -> float:
    """Azimuth of station ``i``'s (0-based) horizontal-circle zero: set up anyhow, deg."""
    return float((37 * (i + 1)) % 360)


def default_sensors(host: str = "127.0.0.1", base_port: int = 9100) -> list[Sensor]:
    p = base_port
    sensors: list[Sensor] = [
        ImuSensor(
            name="imu_cabin",
            body="cabin",
            transport=f"udp://{host}:{p + 1}",
            mounting=Mounting(rotation_deg=(0.0, 0.0, 0.0), lever_arm_m=(0.5, 0.3, 0.2)),
        ),
        ImuSensor(
            name="imu_stewart",
            body="stewart",
            transport=f"udp://{host}:{p + 2}",
            mounting=Mounting(rotation_deg=(0.0, 0.0, 0.0), lever_arm_m=(0.3, 0.0, 0.1)),
        ),
    ]
    for i in range(6):
        a = math.radians(60.0 * i)
        sensors.append(
            GnssSensor(
                name=f"gnss{i + 1}",
                transport=f"udp://{host}:{p + 11 + i}",
                antenna_c_m=(
                    round(ANTENNA_RING_RADIUS_M * math.cos(a), 6),
                    round(ANTENNA_RING_RADIUS_M * math.sin(a), 6),
                    ANTENNA_HEIGHT_M,
                ),
                group="beidou" if i % 2 == 0 else "leica",
            )
        )
    for i, ((r, az), prism) in enumerate(zip(STATION_PIERS, STATION_PRISMS, strict=True)):
        sensors.append(
            TotalStationSensor(
                name=f"ts{i + 1}",
                transport=f"tcp://{host}:{p + 21 + i}",
                station_F_m=station_position_F(r, az),
                hz_zero_azimuth_deg=station_hz_zero_deg(i),
                prism=prism,
            )
        )
    sensors.append(WeatherSensor(name="weather", transport=f"udp://{host}:{p + 31}"))
    sensors.append(ActuatorSensor(name="actuators", transport=f"udp://{host}:{p + 32}"))
    return sensors


def default_config(host: str = "127.0.0.1", base_port: int = 9100) -> FeedNavConfig:
    return FeedNavConfig(sensors=default_sensors(host, base_port))
