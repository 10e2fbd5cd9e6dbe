"""FeedNav's numerical core: pure numerics (numpy, scipy), no I/O, no asyncio, no clock reads.

The contract every module here keeps:

Frames
    e   ECEF, WGS84.
    F   the FAST frame: origin at the reflector's sphere centre (ECEF X = -1668557.9202 m,
        Y = 5506865.9640 m, Z = 2744946.0867 m); x east, y north, z up of the tangent plane
        there. Everything that leaves the service is in F, metres.
    n   local ENU at the current position; the navigation frame of the mechanization and of
        the 15-state error filter (paper eq. 7).
    c   the feed-cabin body: x right, y forward, z up, origin at the cabin reference point.
    s   the Stewart moving platform: same axes, origin at the platform reference point.
    base the Stewart base under the A-B rotator, spelled out (``mat_c_base``, ``pos_base_s``).
    B   either body, c or s, in code that serves both (the simulator, a published pose).
    i   an IMU's sensor frame, the frame the strapdown mechanization and the error filter
        carry (textbooks call it b; here b would read as "body", which c and s are). Each
        IMU has a configured rotation to its body, mat_ci or mat_si (mat_Bi), and a lever
        arm in that body; the navigators turn these into lever arms in i (``levers_i``,
        ``origin_i``, ``prism_i``).
    I   inertial space; it appears only in angular rates: omega_Ie the Earth's rate
        (``earth.OMEGA_IE``), omega_Ii_i the IMU's rate, what its gyros measure.

Naming
    ``vec_a`` is a vector resolved in frame a; ``mat_ab`` takes vectors in b to a
    (vec_a = mat_ab @ vec_b; quat_ab likewise, C_b^a in equations). Positions carry their point:
    ``pos_F_antenna``. So the mechanization's attitude is ``quat_ni``/``mat_ni`` (C_i^n), a
    published pose's is ``quat_FB``, the cabin's ``mat_Fc``.

Attitude
    mat_FB = Rz(yaw) @ Rx(pitch) @ Ry(roll) (3-1-2 with ENU and right-forward-up bodies), yaw
    positive counter-clockwise seen from above. Quaternions are (w, x, y, z), scalar first,
    of mat_FB (or mat_ni for navigation states).

Units
    SI inside (m, s, rad, m/s, m/s^2); degrees only at the edges (configuration, API, reports).
    Time is UTC POSIX seconds (float) as dated by the caller: nothing here reads a clock.

Noise conventions
    Angle random walk in rad/sqrt(s), velocity random walk in m/s/sqrt(s), bias instability as
    a first-order Gauss-Markov 1-sigma with a correlation time, all converted from the data
    sheet units (deg/sqrt(h), ug, deg/h) in one place: ``fusion.error_model``.

Reference
    Seed paper (FAST SINS/GNSS/TS integration), sections 2-3, equations 1-17.
"""
