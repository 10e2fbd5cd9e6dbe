"""The cabin navigator's mode once aligned, and what makes it reset its filter (DESIGN §6).

``aided_mode``: ``gnss_ins`` while an antenna was accepted within ``gnss_timeout_s``,
``ins_only`` coasting up to ``ins_only_limit_s``, ``invalid`` beyond that or with a sigma past
its limit (the 15 mm, 0.1 deg requirement at two sigma). ``divergence_reason``: a non-finite
state, every antenna rejected for ``reject_streak_s``, or a full window of normalised
innovations far above their chi-square mean.
"""

from __future__ import annotations

import math
from collections import deque

from fusion.cabin_config import CabinNavigatorConfig
from fusion.types import Mode


def aided_mode(
    cfg: CabinNavigatorConfig,
    t: float,
    sigma_pos_m: tuple[float, float, float],
    sigma_att_deg: tuple[float, float, float],
    last_accept_t: float | None,
    aligned_t: float,
    *,
    sigma_vel_mps: float,
) -> Mode:
    """The mode at ``t`` of a navigator aligned at ``aligned_t``; ``sigma_vel_mps`` is the
    largest 1-sigma velocity error (ENU)."""
    sp, sa = sigma_pos_m, sigma_att_deg
    lim_p = min(cfg.max_sigma_position_m, cfg.good_max_sigma_position_m)
    lim_a = min(cfg.max_sigma_attitude_deg, cfg.good_max_sigma_attitude_deg)
    if max(sp) > lim_p or max(sa) > lim_a:
        # not a pose within the requirement at two sigma, however it is aided: after an IMU
        # gap, say, while the first fixes draw the widened covariance in, a pose 20 mm off
        # with a 25 mm sigma is honest about its sigma but no gnss_ins pose to steer by
        return Mode.INVALID
    if sigma_vel_mps > cfg.good_max_sigma_velocity_mps:
        # the velocity not yet known again (the first fixes after an IMU gap): the position
        # runs off between the fixes and the sigma refreshes faster than sigma says (a pose
        # 8 mm off in height with a 3.7 mm sigma 0.1 s after a 1.5 s gap)
        return Mode.INVALID
    if last_accept_t is not None and t - last_accept_t <= cfg.gnss_timeout_s:
        return Mode.GNSS_INS
    since = last_accept_t if last_accept_t is not None else aligned_t
    if t - since > cfg.ins_only_limit_s:
        return Mode.INVALID
    return Mode.INS_ONLY


def divergence_reason(
    cfg: CabinNavigatorConfig,
    t: float,
    state_sum: float,
    reject_since: float | None,
    nis: deque[float],
) -> str | None:
    """Why the filter must be reset at ``t`` (None: it need not). ``state_sum`` is any sum
    of the state and covariance that is finite when they are; ``reject_since`` the start of
    the current streak of rejected epochs; ``nis`` the window of normalised innovations."""
    if not math.isfinite(state_sum):
        return "non-finite state"
    if reject_since is not None and t - reject_since >= cfg.reject_streak_s:
        return "all antennas rejected"
    if len(nis) == nis.maxlen and sum(nis) / len(nis) > cfg.divergence_nis:
        return "innovations inconsistent (NIS)"
    return None
