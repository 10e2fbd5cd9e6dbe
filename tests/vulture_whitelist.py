"""Names that tests/test_unused.py's vulture run must not call unused: each is used, but by
a framework, a file format or an outside reader that vulture cannot see. Vulture reads this
file as code (never imported): ``_.name`` counts as a use of every definition called
``name``. Add a name here only with its reason; dead code is deleted instead."""

# ruff: noqa: B018, F821

# asyncio.DatagramProtocol callbacks (adapters/transports.py)
_.datagram_received
_.error_received
_.connection_lost

# uvicorn.Server: the hook overridden to keep signals with the service, the exit flag
_.capture_signals
_.should_exit

# pydantic-settings hook (service/settings.py: environment read from a given mapping)
_._load_env_vars

# numpy and astropy settings set by attribute
_.writeable  # ndarray.flags.writeable = False
_.auto_download  # astropy.utils.iers.conf
_.auto_max_age
_.iers_degraded_accuracy

# the health document and /metrics read these dataclasses with asdict()
_.state_since  # adapters.supervisor.SupervisorState

# public configuration and wire fields (api_schema): read by pydantic's validation and
# serialisation, by the TOML files and by the service's peers, not by name in Python
_.protocol  # each sensor kind's one protocol, a discriminating Literal
_.latency_s  # GNSS receiver's expected latency (a documented key, not used by the fusion)
_.max_zenith_deg  # geometry (a documented key, checked by the plan and the simulator)
_.ab_deg  # api_schema.actuators.ActuatorSample
_.position  # api_schema.pose.PoseMessage, the published pose
_.quaternion
_.sigma_position
_.sigma_attitude
_.aiding_age

# records that mirror a file or a result in full (a field no caller reads yet)
_.vel0  # adapters.psins.PsinsRecording: the PSINS file header's initial velocity
_.residuals_m  # fusion.trilateration.IntersectionResult
_.accel_scale  # fusion.error_model.ImuErrorSpec, beside gyro_scale (the data sheet's)
_.b_limit_rad  # fusion.stewart.ABRotatorParams, beside a_limit_rad

# the in-process switch of the live simulator (docs/simulation.md)
_.silence
_.resume

# dead, in files another change is editing now: delete with that change
_.StreamSink  # service/pipeline.py: an alias nothing uses
