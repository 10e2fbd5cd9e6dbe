"""Print the live health of a running service; exit 1 when not ready, 2 when unreachable.

Reads ``GET /health`` and ``GET /readyz`` of the service at ``--url`` (default
http://127.0.0.1:8080) and prints a few lines: readiness, each body's mode, 1-sigma and
sources, the sensors that are not healthy, Zenoh, and the service's own problems.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import urllib.error
import urllib.request
from typing import Any

from api_schema.health import Health

DEFAULT_URL = "http://127.0.0.1:8080"
EXIT_READY = 0
EXIT_NOT_READY = 1
EXIT_UNREACHABLE = 2
MAX_PROBLEMS = 3


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--url", default=DEFAULT_URL, help=f"service base URL (default {DEFAULT_URL})")
    p.add_argument("--timeout", type=float, default=3.0, help="seconds per request (default 3)")
    p.add_argument("--json", action="store_true", help="print the health document as JSON")


def fetch(url: str, timeout: float) -> tuple[int, Any]:
    """GET ``url``; return (status, parsed JSON or None). Raises OSError when unreachable."""
    req = urllib.request.Request(url, headers={"Accept": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            status, body = r.status, r.read()
    except urllib.error.HTTPError as err:
        status, body = err.code, err.read()
    try:
        return status, json.loads(body)
    except ValueError:
        return status, None


def _duration(s: float | None) -> str:
    if s is None or s < 0:
        return "?"
    s = int(s)
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def _mm(v: tuple[float, float, float] | None) -> str:
    return "?" if v is None else " ".join(f"{x * 1000:.1f}" for x in v) + " mm"


def _deg(v: tuple[float, float, float] | None) -> str:
    return "?" if v is None else " ".join(f"{x:.3f}" for x in v) + " deg"


def describe(h: Health, ready: bool) -> list[str]:
    """The few lines ``feednav status`` prints."""
    lines = [
        f"{h.instance}: {'READY' if ready else 'NOT READY'}, up {_duration(h.uptime_s)}",
    ]
    if h.role in ("primary", "standby"):
        pub = h.failover.get("publisher")
        who = pub.get("instance") if isinstance(pub, dict) else None
        lines[0] += (
            f"; {h.role}, {'PUBLISHING' if h.publishing else 'standing by'}"
            f" (publisher {who or 'none seen'})"
        )
    elif h.role == "gateway":
        lines[0] += "; gateway"
    for n in h.navigators:
        since = _duration(h.t - n.mode_since) if n.mode_since is not None else "?"
        sources = ",".join(n.sources) or "none"
        lines.append(
            f"  {n.body:<8} {n.mode:<9} for {since:<12} 1σ {_mm(n.sigma_position_m)}, "
            f"{_deg(n.sigma_attitude_deg)}; sources {sources}"
        )
    bad = [s for s in h.sensors if not s.ok or not s.connected]
    line = f"  sensors  {len(h.sensors) - len(bad)}/{len(h.sensors)} healthy"
    by_problem: dict[str, list[tuple[str, str]]] = {}
    for s in bad:
        why = s.problem or ("disconnected" if not s.connected else "unhealthy")
        # "silent for 1.2 s" and "silent for 1.3 s" are the same trouble: group them
        by_problem.setdefault(_AGE.sub("", why).strip() or why, []).append((s.name, why))
    if by_problem:
        groups = []
        for key, members in by_problem.items():
            reasons = {why for _, why in members}
            shown = reasons.pop() if len(reasons) == 1 else key
            groups.append(f"{_names([name for name, _ in members])} {shown}")
        line += "; " + "; ".join(groups)
    lines.append(line)
    z = h.zenoh
    if z:
        parts = [
            f"{k} {z[k]}" for k in ("mode", "open", "peers", "routers", "liveliness") if k in z
        ]
        if z.get("last_error"):
            parts.append(f"last error {z['last_error']}")
        lines.append("  zenoh    " + ", ".join(parts))
    # the service's problem list repeats the sensors' ones ("name: why"): print the others
    named = tuple(f"{s.name}: " for s in bad)
    extra = [p for p in h.problems if not p.startswith(named)] if named else list(h.problems)
    for p in extra[:MAX_PROBLEMS]:
        lines.append(f"  problem  {p}")
    if len(extra) > MAX_PROBLEMS:
        lines.append(f"  problem  ... and {len(extra) - MAX_PROBLEMS} more (see GET /health)")
    return lines


_AGE = re.compile(r"\s*(?:for\s+)?[-+]?\d+(?:\.\d+)?\s*s\b")


def _names(names: list[str]) -> str:
    if len(names) <= 3:
        return ", ".join(names)
    return f"{', '.join(names[:2])} and {len(names) - 2} more"


def main(args: argparse.Namespace) -> int:
    base = str(args.url).rstrip("/")
    try:
        status, body = fetch(base + "/health", args.timeout)
    except (OSError, TimeoutError) as err:
        reason = getattr(err, "reason", err)
        print(f"feednav status: {base} unreachable: {reason}", file=sys.stderr)
        return EXIT_UNREACHABLE
    if status != 200 or not isinstance(body, dict):
        print(f"feednav status: {base}/health answered {status}", file=sys.stderr)
        return EXIT_NOT_READY
    try:
        health = Health.model_validate(body)
    except ValueError as err:
        print(f"feednav status: {base}/health is not a health document: {err}", file=sys.stderr)
        return EXIT_NOT_READY
    ready = health.ready
    try:
        rstatus, _ = fetch(base + "/readyz", args.timeout)
        if rstatus != 404:
            ready = ready and rstatus == 200
    except (OSError, TimeoutError):
        ready = False
    if args.json:
        print(json.dumps(body, indent=2))
    else:
        print("\n".join(describe(health, ready)))
    return EXIT_READY if ready else EXIT_NOT_READY


if __name__ == "__main__":
    _p = argparse.ArgumentParser(prog="feednav status", description=__doc__)
    add_arguments(_p)
    sys.exit(main(_p.parse_args()))
