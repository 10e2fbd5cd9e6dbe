"""docker-compose.yml, Dockerfile and the router ACL (the ACL checked on a real Zenoh router)."""

from __future__ import annotations

import json
import queue
import re
import time
from pathlib import Path
from typing import Any

import yaml
import zenoh

from service.settings import env_overrides, load_config
from tests.service.netutil import free_port

REPO = Path(__file__).resolve().parents[2]


def compose() -> dict[str, Any]:
    data = yaml.safe_load((REPO / "docker-compose.yml").read_text())
    assert isinstance(data, dict)
    return data


def test_compose_structure() -> None:
    c = compose()
    svcs = c["services"]
    assert set(svcs) == {"zenohd", "gateway", "feednav-a", "feednav-b", "simulator"}
    z = svcs["zenohd"]
    m = re.fullmatch(r"eclipse/zenoh:(\d+)\.(\d+)\.(\d+)", z["image"])
    assert m is not None
    import importlib.metadata

    binding = importlib.metadata.version("eclipse-zenoh").split(".")
    assert [m.group(1), m.group(2)] == binding[:2], "router pinned to the binding's minor"
    for name in ("zenohd", "gateway", "feednav-a", "feednav-b"):
        hc = svcs[name]["healthcheck"]
        assert hc["test"][0] == "CMD" and hc["interval"] and hc["retries"] > 0
    mounts = [v.split(":")[0] for v in z["volumes"]]
    for m_ in mounts:
        assert (REPO / m_).exists(), m_
    assert "./deploy/zenoh-router.json5" in mounts
    assert svcs["gateway"]["command"][0] == "gateway"
    roles = {}
    for name in ("gateway", "feednav-a", "feednav-b"):
        f = svcs[name]
        assert f["build"] == "." and f["depends_on"]["zenohd"]["condition"] == "service_healthy"
        for p in f["ports"]:
            assert p.startswith("127.0.0.1:"), "published on the host's loopback only"
        for v in f["volumes"]:
            src = v.split(":")[0]
            assert not src.startswith("./") or (REPO / src).exists(), src
            if not src.startswith("./"):
                assert src in c["volumes"], src  # each its own captures
        if name != "gateway":
            cmd = f["command"]
            assert cmd[0] == "run" and "--via-gateway" in cmd
            roles[name] = cmd[cmd.index("--role") + 1]
    assert roles == {"feednav-a": "primary", "feednav-b": "standby"}
    for p in z["ports"]:
        assert p.startswith("127.0.0.1:")
    sim = svcs["simulator"]
    assert sim["profiles"] == ["sim"] and sim["network_mode"] == "service:gateway"
    for v in sim["volumes"]:
        src = v.split(":")[0]
        assert not src.startswith("./") or (REPO / src).exists(), src


def test_compose_environment_makes_a_valid_config() -> None:
    users = dict(
        line.split(":", 1) for line in (REPO / "deploy" / "zenoh-users.txt").read_text().split()
    )
    instances = set()
    for name, user in (("gateway", "gateway"), ("feednav-a", "feednav"), ("feednav-b", "feednav")):
        env = {k: str(v) for k, v in compose()["services"][name]["environment"].items()}
        env = {k: v for k, v in env.items() if not v.startswith("${")}
        cfg = load_config(REPO / "config" / "feednav.example.toml", environ=env)
        assert cfg.output.mode == "client" and cfg.output.listen == []
        assert cfg.output.connect == ["tcp/zenohd:7447"] and cfg.output.username == user
        assert env["FEEDNAV_ZENOH_PASSWORD"] == users[user]
        assert cfg.rest.host == "0.0.0.0"
        assert "rest" in env_overrides(env)
        instances.add(cfg.output.instance)
        if name != "gateway":
            assert cfg.output.lease_ms <= 200  # a partitioned publisher gone within 200 ms
    assert len(instances) == 3


def test_dockerfile_builds_the_cli() -> None:
    text = (REPO / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11", text, re.M)
    assert 'ENTRYPOINT ["feednav"]' in text and "USER feednav" in text
    for pkg in ("api_schema", "adapters", "fusion", "service", "simulator"):
        assert f"COPY {pkg} ./{pkg}" in text
    # the kernels compile at build time, as the service's user, into a cache it can read
    assert "ENV NUMBA_CACHE_DIR=" in text
    assert "python -m fusion.warmup" in text.split("USER feednav", 1)[1]


def _session(
    mode: str,
    endpoint: str,
    user: str | None = None,
    pw: str | None = None,
    router_file: Path | None = None,
    users: Path | None = None,
) -> zenoh.Session:
    if router_file is not None:
        conf = zenoh.Config.from_file(str(router_file))
        conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users)))
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if user is not None:
            conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": pw}))
    return zenoh.open(conf)


def test_router_acl_lets_only_the_instances_publish_poses_and_the_gateway_raw() -> None:
    users_file = REPO / "deploy" / "zenoh-users.txt"
    users = dict(line.split(":", 1) for line in users_file.read_text().split())
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = _session(
        "router", ep, router_file=REPO / "deploy" / "zenoh-router.json5", users=users_file
    )
    opened = [router]
    try:

        def client(user: str) -> zenoh.Session:
            s = _session("client", ep, user, users[user])
            opened.append(s)
            return s

        viewer = client("operator")
        got: queue.Queue[tuple[str, bytes]] = queue.Queue()
        subs = [
            viewer.declare_subscriber(k, lambda s: got.put((str(s.key_expr), s.payload.to_bytes())))
            for k in ("fast/feed/cabin/pose", "fast/feed/stewart/actuators", "fast/feed/raw/**")
        ]
        tokens: queue.Queue[str] = queue.Queue()
        subs.append(
            viewer.liveliness().declare_subscriber(
                "fast/feed/**", lambda s: tokens.put(str(s.key_expr)), history=True
            )
        )
        service = client("feednav")
        gateway = client("gateway")
        cable = client("cable-controller")
        stewart = client("stewart-controller")
        time.sleep(0.5)
        cable.put("fast/feed/cabin/pose", b"spoof")
        stewart.put("fast/feed/cabin/pose", b"spoof")
        gateway.put("fast/feed/cabin/pose", b"spoof")
        service.put("fast/feed/stewart/actuators", b"not-yours")
        gateway.put("fast/feed/stewart/actuators", b"not-yours")
        service.put("fast/feed/raw/imu_cabin", b"spoof")
        cable.put("fast/feed/raw/imu_cabin", b"spoof")
        service.put("fast/feed/cabin/pose", b"real")
        stewart.put("fast/feed/stewart/actuators", b"encoders")
        gateway.put("fast/feed/raw/imu_cabin", b"raw")
        held = [
            service.liveliness().declare_token("fast/feed/publisher/1/feednav-a"),
            gateway.liveliness().declare_token("fast/feed/gateway/gateway-1"),
            gateway.liveliness().declare_token("fast/feed/publisher/2/gateway-1"),
            service.liveliness().declare_token("fast/feed/gateway/feednav-a"),
            cable.liveliness().declare_token("fast/feed/service/spoof"),
        ]
        time.sleep(0.5)
        seen = []
        while not got.empty():
            seen.append(got.get())
        assert sorted(seen) == [
            ("fast/feed/cabin/pose", b"real"),
            ("fast/feed/raw/imu_cabin", b"raw"),
            ("fast/feed/stewart/actuators", b"encoders"),
        ]
        seen_tokens = set()
        while not tokens.empty():
            seen_tokens.add(tokens.get())
        assert seen_tokens == {"fast/feed/publisher/1/feednav-a", "fast/feed/gateway/gateway-1"}
        for t in held:
            t.undeclare()
        for s in subs:
            s.undeclare()
        # a session without valid credentials does not get in at all
        try:
            intruder = _session("client", ep, "operator", "wrong")
        except Exception:
            pass
        else:
            opened.append(intruder)
            raise AssertionError("router accepted a wrong password")
    finally:
        for s in reversed(opened):
            s.close()
