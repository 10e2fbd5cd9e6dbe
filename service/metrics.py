"""Prometheus metrics, read from the service's own accounts at scrape time.

A private registry per service (so tests can run several), one collector that turns the
health document and the fusion task's statistics into metric families.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, generate_latest
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.registry import Collector

from api_schema.health import Health
from fusion.types import Mode
from service.fusion_task import STEP_BUCKETS_S, FusionStats
from service.stats import Histogram


class Metrics(Collector):
    """The service's metrics, collected from ``health``, ``fusion`` and ``histograms`` at
    each scrape, in a registry of their own (``render``)."""

    def __init__(
        self,
        health: Callable[[], Health],
        fusion: Callable[[], FusionStats],
        histograms: Callable[[], dict[str, tuple[str, dict[str, str], Histogram]]] | None = None,
    ) -> None:
        self._health = health
        self._fusion = fusion
        self._histograms = histograms
        self.registry = CollectorRegistry(auto_describe=False)
        self.registry.register(self)

    def collect(self) -> Iterator[Metric]:
        h = self._health()
        f = self._fusion()
        yield GaugeMetricFamily("feednav_ready", "1 while the service is ready", value=h.ready)
        yield GaugeMetricFamily("feednav_uptime_seconds", "seconds since start", value=h.uptime_s)
        yield GaugeMetricFamily(
            "feednav_publishing",
            "1 while this process puts the poses on Zenoh (a pair's active instance)",
            value=h.publishing,
        )
        takeovers = h.failover.get("takeovers")
        if isinstance(takeovers, int):
            yield CounterMetricFamily(
                "feednav_failover_takeovers",
                "seats taken over from a lost publisher",
                value=takeovers,
            )

        conn = GaugeMetricFamily("feednav_sensor_connected", "transport up", labels=["sensor"])
        frames = CounterMetricFamily("feednav_sensor_frames", "decoded frames", labels=["sensor"])
        nbytes = CounterMetricFamily("feednav_sensor_bytes", "bytes received", labels=["sensor"])
        bad = CounterMetricFamily(
            "feednav_sensor_bad_frames", "refused frames by reason", labels=["sensor", "reason"]
        )
        flagged = CounterMetricFamily(
            "feednav_sensor_flagged", "counted remarks by reason", labels=["sensor", "reason"]
        )
        age = GaugeMetricFamily(
            "feednav_sensor_last_sample_age_seconds", "age of the newest sample", labels=["sensor"]
        )
        rate = GaugeMetricFamily(
            "feednav_sensor_rate_hz", "measured sample rate", labels=["sensor"]
        )
        rec = CounterMetricFamily("feednav_sensor_reconnects", "reconnections", labels=["sensor"])
        used = CounterMetricFamily(
            "feednav_sensor_used", "measurements the filter accepted", labels=["sensor"]
        )
        rej = CounterMetricFamily(
            "feednav_sensor_rejected_outliers", "refused by the innovation gate", labels=["sensor"]
        )
        refq = CounterMetricFamily(
            "feednav_sensor_refused_quality", "refused for quality", labels=["sensor"]
        )
        for s in h.sensors:
            conn.add_metric([s.name], 1.0 if s.connected else 0.0)
            frames.add_metric([s.name], s.frames)
            nbytes.add_metric([s.name], s.bytes_rx)
            for reason, n in s.bad_frames.items():
                bad.add_metric([s.name, reason], n)
            for reason, n in s.flagged.items():
                flagged.add_metric([s.name, reason], n)
            if s.last_sample_age is not None:
                age.add_metric([s.name], s.last_sample_age)
            if s.rate_hz is not None:
                rate.add_metric([s.name], s.rate_hz)
            rec.add_metric([s.name], s.reconnects)
            used.add_metric([s.name], s.used)
            rej.add_metric([s.name], s.rejected_outliers)
            refq.add_metric([s.name], s.refused_quality)
        yield from (conn, frames, nbytes, bad, flagged, age, rate, rec, used, rej, refq)

        mode = GaugeMetricFamily(
            "feednav_navigator_mode", "1 for the current mode", labels=["body", "mode"]
        )
        sig_p = GaugeMetricFamily(
            "feednav_navigator_sigma_position_m", "1-sigma position", labels=["body", "axis"]
        )
        sig_a = GaugeMetricFamily(
            "feednav_navigator_sigma_attitude_deg", "1-sigma attitude", labels=["body", "angle"]
        )
        resets = CounterMetricFamily("feednav_navigator_resets", "filter resets", labels=["body"])
        for nav in h.navigators:
            for m in Mode:
                mode.add_metric([nav.body, m.value], 1.0 if nav.mode == m.value else 0.0)
            if nav.sigma_position_m is not None:
                for ax, v in zip("xyz", nav.sigma_position_m, strict=True):
                    sig_p.add_metric([nav.body, ax], v)
            if nav.sigma_attitude_deg is not None:
                for ang, v in zip(("yaw", "pitch", "roll"), nav.sigma_attitude_deg, strict=True):
                    sig_a.add_metric([nav.body, ang], v)
            resets.add_metric([nav.body], nav.resets)
        yield from (mode, sig_p, sig_a, resets)

        cum = 0
        buckets: list[tuple[str, float]] = []
        for b, n in zip(STEP_BUCKETS_S, f.step_hist, strict=False):
            cum += n
            buckets.append((repr(b), cum))
        cum += f.step_hist[-1]
        buckets.append(("+Inf", cum))
        yield HistogramMetricFamily(
            "feednav_fusion_step_seconds",
            "time the fusion task held the event loop per step",
            buckets=buckets,
            sum_value=f.step_sum_s,
        )
        yield GaugeMetricFamily(
            "feednav_fusion_longest_step_seconds",
            "longest step so far, wall time (includes preemption by the OS)",
            value=f.longest_step_s,
        )
        yield GaugeMetricFamily(
            "feednav_fusion_longest_step_cpu_seconds",
            "longest step so far, CPU time of the fusion itself",
            value=f.longest_step_cpu_s,
        )
        yield CounterMetricFamily(
            "feednav_fusion_steps_over_2ms",
            "steps that held the loop over 2 ms (wall)",
            value=f.steps_over_2ms,
        )
        yield CounterMetricFamily("feednav_fusion_samples", "samples processed", value=f.processed)
        dropped = CounterMetricFamily(
            "feednav_fusion_dropped", "samples dropped by the full queue", labels=["source"]
        )
        for src, n in f.dropped.items():
            dropped.add_metric([src], n)
        yield dropped

        pub = CounterMetricFamily("feednav_poses_published", "poses put on Zenoh", labels=["body"])
        published = h.zenoh.get("published")
        if isinstance(published, dict):
            for body, n in published.items():
                pub.add_metric([str(body)], float(n))
        yield pub
        records = h.capture.get("records")
        if isinstance(records, int):
            yield CounterMetricFamily("feednav_capture_records", "records written", value=records)
        if self._histograms is not None:
            fams: dict[str, HistogramMetricFamily] = {}
            for name, (doc, labels, hist) in self._histograms().items():
                metric = name.split("{")[0]
                fam = fams.get(metric)
                if fam is None:
                    fam = fams[metric] = HistogramMetricFamily(metric, doc, labels=list(labels))
                fam.add_metric(list(labels.values()), hist.cumulative(), sum_value=hist.total)
            yield from fams.values()

    def render(self) -> tuple[bytes, str]:
        return generate_latest(self.registry), CONTENT_TYPE_LATEST
