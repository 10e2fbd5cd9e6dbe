"""service.metrics: the health document and the fusion task's accounts as Prometheus text."""

from __future__ import annotations

from prometheus_client.parser import text_string_to_metric_families

from api_schema.health import Health, NavigatorHealth, SensorHealth
from service.fusion_task import STEP_BUCKETS_S, FusionStats
from service.metrics import Metrics
from service.stats import Histogram


def _health(**kw: object) -> Health:
    base: dict[str, object] = {
        "t": 1.7e9,
        "instance": "feednav-test",
        "ready": True,
        "uptime_s": 12.5,
        "sensors": [
            SensorHealth(
                name="gnss1",
                kind="gnss",
                connected=True,
                state="connected",
                bytes_rx=4096,
                frames=120,
                bad_frames={"checksum": 3, "malformed": 1},
                flagged={"float": 2},
                last_sample_age=0.04,
                rate_hz=20.0,
                reconnects=1,
                used=100,
                rejected_outliers=4,
                refused_quality=5,
            ),
            SensorHealth(name="ts1", kind="total_station", connected=False, state="backoff"),
        ],
        "navigators": [
            NavigatorHealth(
                body="cabin",
                mode="gnss_ins",
                sigma_position_m=(0.004, 0.005, 0.008),
                sigma_attitude_deg=(0.02, 0.01, 0.01),
                resets=2,
            ),
            NavigatorHealth(body="stewart", mode="aligning"),
        ],
        "zenoh": {"published": {"cabin": 500, "stewart": 0}},
        "capture": {"records": 777},
    }
    base.update(kw)
    return Health.model_validate(base)


def _scrape(m: Metrics) -> dict[str, dict[tuple[tuple[str, str], ...], float]]:
    """Sample name -> {sorted labels: value} of one scrape."""
    body, ctype = m.render()
    assert ctype.startswith("text/plain")  # the Prometheus text format
    out: dict[str, dict[tuple[tuple[str, str], ...], float]] = {}
    for fam in text_string_to_metric_families(body.decode()):
        for s in fam.samples:
            out.setdefault(s.name, {})[tuple(sorted(s.labels.items()))] = s.value
    return out


def test_sensor_accounts_become_labelled_series() -> None:
    got = _scrape(Metrics(_health, FusionStats))
    g = (("sensor", "gnss1"),)
    t = (("sensor", "ts1"),)
    assert got["feednav_ready"][()] == 1.0 and got["feednav_uptime_seconds"][()] == 12.5
    assert got["feednav_sensor_connected"] == {g: 1.0, t: 0.0}
    assert got["feednav_sensor_frames_total"][g] == 120.0
    assert got["feednav_sensor_bytes_total"][g] == 4096.0
    assert got["feednav_sensor_bad_frames_total"] == {
        (("reason", "checksum"), ("sensor", "gnss1")): 3.0,
        (("reason", "malformed"), ("sensor", "gnss1")): 1.0,
    }
    assert got["feednav_sensor_flagged_total"] == {(("reason", "float"), ("sensor", "gnss1")): 2.0}
    # a sensor with no sample yet has no age and no rate (absent, not zero)
    assert got["feednav_sensor_last_sample_age_seconds"] == {g: 0.04}
    assert got["feednav_sensor_rate_hz"] == {g: 20.0}
    assert got["feednav_sensor_reconnects_total"][g] == 1.0
    assert got["feednav_sensor_used_total"][g] == 100.0
    assert got["feednav_sensor_rejected_outliers_total"][g] == 4.0
    assert got["feednav_sensor_refused_quality_total"][g] == 5.0


def test_each_navigator_has_one_mode_set_and_its_sigmas() -> None:
    got = _scrape(Metrics(_health, FusionStats))
    modes = got["feednav_navigator_mode"]
    on = {dict(k)["body"]: dict(k)["mode"] for k, v in modes.items() if v == 1.0}
    assert on == {"cabin": "gnss_ins", "stewart": "aligning"}
    assert len(modes) == 2 * len({dict(k)["mode"] for k in modes}) >= 12
    sig = got["feednav_navigator_sigma_position_m"]
    assert sig == {
        (("axis", "x"), ("body", "cabin")): 0.004,
        (("axis", "y"), ("body", "cabin")): 0.005,
        (("axis", "z"), ("body", "cabin")): 0.008,
    }
    yaw = (("angle", "yaw"), ("body", "cabin"))
    assert got["feednav_navigator_sigma_attitude_deg"][yaw] == 0.02
    assert got["feednav_navigator_resets_total"][(("body", "cabin"),)] == 2.0


def test_fusion_steps_histogram_is_cumulative_and_counts_every_step() -> None:
    f = FusionStats()
    for dt in (0.00004, 0.00004, 0.0003, 0.003, 1.0):
        f.observe(dt, cpu_s=dt / 2)
    f.processed = 5
    f.dropped = {"imu_cabin": 7}
    got = _scrape(Metrics(_health, lambda: f))
    b = got["feednav_fusion_step_seconds_bucket"]
    le = {dict(k)["le"]: v for k, v in b.items()}
    assert le[repr(STEP_BUCKETS_S[0])] == 2.0  # 50 us: the two shortest
    assert le["0.0005"] == 3.0 and le["0.005"] == 4.0 and le["0.05"] == 4.0 and le["+Inf"] == 5.0
    assert list(le.values()) == sorted(le.values())  # cumulative
    assert got["feednav_fusion_step_seconds_count"][()] == 5.0
    assert abs(got["feednav_fusion_step_seconds_sum"][()] - 1.00338) < 1e-9
    assert got["feednav_fusion_longest_step_seconds"][()] == 1.0
    assert got["feednav_fusion_longest_step_cpu_seconds"][()] == 0.5
    assert got["feednav_fusion_steps_over_2ms_total"][()] == 2.0
    assert got["feednav_fusion_samples_total"][()] == 5.0
    assert got["feednav_fusion_dropped_total"] == {(("source", "imu_cabin"),): 7.0}


def test_publication_capture_and_the_services_own_histograms() -> None:
    lag = Histogram()
    for v in (0.0004, 0.003, 0.2):
        lag.observe(v)
    hists = {'feednav_pose_lag_seconds{body="cabin"}': ("pose lag", {"body": "cabin"}, lag)}
    got = _scrape(Metrics(_health, FusionStats, lambda: hists))
    assert got["feednav_poses_published_total"] == {
        (("body", "cabin"),): 500.0,
        (("body", "stewart"),): 0.0,
    }
    assert got["feednav_capture_records_total"][()] == 777.0
    le = {dict(k)["le"]: v for k, v in got["feednav_pose_lag_seconds_bucket"].items()}
    assert le["0.0005"] == 1.0 and le["0.005"] == 2.0 and le["+Inf"] == 3.0
    assert got["feednav_pose_lag_seconds_count"][(("body", "cabin"),)] == 3.0


def test_metrics_are_read_at_scrape_time_from_a_private_registry() -> None:
    state = {"ready": False}
    a = Metrics(lambda: _health(ready=state["ready"]), FusionStats)
    b = Metrics(lambda: _health(uptime_s=99.0, capture={}), FusionStats)  # a second service
    assert _scrape(a)["feednav_ready"][()] == 0.0
    state["ready"] = True
    assert _scrape(a)["feednav_ready"][()] == 1.0
    got_b = _scrape(b)
    assert got_b["feednav_uptime_seconds"][()] == 99.0
    assert "feednav_capture_records_total" not in got_b  # no capture: no series
