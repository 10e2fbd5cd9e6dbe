"""What the cabin's and the Stewart's navigator configurations share, in SI.

``CabinNavigatorConfig`` and ``StewartNavigatorConfig`` extend it with their own aiding;
``service.navconfig`` maps the TOML's shared ``[filter]`` keys onto these fields for both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fusion.earth import FAST_ORIGIN_ECEF
from fusion.error_model import ImuErrorSpec
from fusion.types import Vec3


@dataclass(frozen=True)
class NavigatorConfig:
    """The site, the IMU, the gate, the mode limits and the output of either navigator."""

    origin_ecef: Vec3 = FAST_ORIGIN_ECEF
    imu_spec: ImuErrorSpec = field(default_factory=ImuErrorSpec)
    gate_probability: float = 0.9999
    fine_align_s: float = 60.0
    imu_timeout_s: float = 0.1  # no IMU this long: invalid
    # coasting longer than this, or a sigma past these limits: invalid
    ins_only_limit_s: float = 60.0
    max_sigma_position_m: float = 0.05
    max_sigma_attitude_deg: float = 0.5
    output_every: int = 1  # an estimate every n-th IMU sample
    # estimates only on the publication grid (fusion.output_grid; the service's pose rate)
    output_rate_hz: float | None = None
