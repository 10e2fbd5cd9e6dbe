"""Security of the running service (``feednav run`` as a child process).

PUT /config: no key -> 401, wrong key -> 403, invalid body -> 422 with nothing changed (in
memory or on disk), no key configured -> every write 403; the key never appears in GET
/config, /health, /metrics, the operator stream, the capture header or the log; every
socket the service opens is bound to loopback by default; request bodies are size-limited
(413, with or without a Content-Length). The compose router's ACL (deploy/zenoh-router.json5)
is exercised end to end: the service connects as a Zenoh client with user "feednav" to a
Python router session running that very file, and only its messages reach a subscriber.
"""

from __future__ import annotations

import json
import os
import queue
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import zenoh

from service.settings import SECRET_MASK
from tests.faults.harness import API_KEY, ROOT, ServiceProcess, fault_config, wait_for
from tests.service.netutil import free_port

LIMIT = 50_000


@pytest.fixture(scope="module")
def svc(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceProcess]:
    tmp = tmp_path_factory.mktemp("sec")
    cfg = fault_config(tmp, rest={"max_body_bytes": LIMIT})
    with ServiceProcess(cfg, tmp) as s:
        yield s


def _put(
    s: ServiceProcess, body: Any = None, content: bytes | None = None, **headers: str
) -> httpx.Response:
    if content is not None:
        return s.http.put("/config", content=content, headers=headers)
    return s.http.put("/config", json=body, headers=headers)


def test_put_config_needs_the_key_and_a_valid_body(svc: ServiceProcess) -> None:
    cur = svc.http.get("/config").json()
    file_before = svc.config_path.read_bytes()
    good = json.loads(json.dumps(cur))
    good["filter"]["gate_probability"] = 0.9995
    assert _put(svc, good).status_code == 401
    assert _put(svc, good, **{"X-API-Key": "wrong"}).status_code == 403
    assert _put(svc, good, Authorization="Bearer wrong").status_code == 403
    assert _put(svc, good, Authorization=f"Basic {API_KEY}").status_code in (401, 403)
    auth = {"X-API-Key": API_KEY}
    invalid: list[Any] = []
    bad = json.loads(json.dumps(cur))
    bad["filter"]["gate_probability"] = 7.0
    invalid.append(bad)
    bad = json.loads(json.dumps(cur))
    bad["rest"]["port"] = 70000
    invalid.append(bad)
    bad = json.loads(json.dumps(cur))
    bad["surprise"] = {"x": 1}
    invalid.append(bad)
    bad = json.loads(json.dumps(cur))
    bad["sensors"].append(dict(bad["sensors"][0]))  # a duplicate sensor name
    invalid.append(bad)
    bad = json.loads(json.dumps(cur))
    bad["sensors"][0]["transport"] = "ftp://nowhere"
    invalid.append(bad)
    invalid.append([1, 2, 3])
    for body in invalid:
        r = _put(svc, body, **auth)
        assert r.status_code == 422, (r.status_code, r.text)
        assert r.json()["detail"]
    for raw in (b"{not json", b"", b"\xff\xfe"):
        assert _put(svc, content=raw, **auth).status_code == 422
    # nothing changed by the refused requests, in memory or on disk
    assert svc.http.get("/config").json() == cur
    assert svc.config_path.read_bytes() == file_before
    r = _put(svc, good, Authorization=f"Bearer {API_KEY}")
    assert r.status_code == 200, r.text
    assert svc.http.get("/config").json()["filter"]["gate_probability"] == 0.9995
    assert svc.config_path.read_bytes() != file_before
    leftovers = [p.name for p in svc.config_path.parent.iterdir() if p.name.startswith(".feednav")]
    assert leftovers == []


def test_key_is_never_shown(svc: ServiceProcess) -> None:
    texts = [
        svc.http.get("/config").text,
        svc.http.get("/health").text,
        svc.http.get("/metrics").text,
        svc.http.get("/openapi.json").text,
    ]
    with svc.http.stream("GET", "/stream") as r:
        got = b""
        for chunk in r.iter_bytes():
            got += chunk
            if got.count(b"\n\n") >= 2:
                break
    texts.append(got.decode())
    cap = next((Path(svc.cfg.capture.directory)).glob("*.jsonl"))
    texts.append(cap.read_bytes()[:200_000].decode())
    texts.append(svc.log())
    for t in texts:
        assert API_KEY not in t
    assert "event: config" in texts[4]  # the stream did send its configuration


def test_body_size_is_limited(svc: ServiceProcess) -> None:
    auth = {"X-API-Key": API_KEY}
    big = b"{" + b" " * (LIMIT + 10) + b"}"
    assert _put(svc, content=big, **auth).status_code == 413

    def chunks() -> Iterator[bytes]:
        for _ in range(LIMIT // 1000 + 5):
            yield b" " * 1000

    r = svc.http.put("/config", content=chunks(), headers=auth)  # chunked, no length
    assert r.status_code == 413
    # just under the limit is read (and refused as a config, not for its size)
    assert _put(svc, content=b"[" + b" " * (LIMIT - 10) + b"]", **auth).status_code == 422
    assert svc.http.get("/livez").status_code == 200


def _own_sockets(pid: int) -> list[tuple[str, str, int]]:
    """(proto, local address, port) of every INET socket the process holds."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = []
    for proto in ("tcp", "udp", "tcp6", "udp6"):
        with open(f"/proc/{pid}/net/{proto}") as f:
            next(f)
            for line in f:
                parts = line.split()
                local, state, inode = parts[1], parts[3], parts[9]
                if inode not in inodes:
                    continue
                if proto.startswith("tcp") and state != "0A":  # only listening TCP sockets
                    continue
                addr, port = local.split(":")
                if len(addr) == 8:
                    ip = socket.inet_ntop(socket.AF_INET, bytes.fromhex(addr)[::-1])
                else:
                    raw = bytes.fromhex(addr)
                    ip = socket.inet_ntop(
                        socket.AF_INET6, b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
                    )
                out.append((proto, ip, int(port, 16)))
    return out


def test_every_socket_binds_loopback_by_default(svc: ServiceProcess) -> None:
    from api_schema.config import RestConfig, ZenohOutput
    from api_schema.defaults import default_config

    assert RestConfig().host == "127.0.0.1"
    assert all(e.startswith("tcp/127.0.0.1:") for e in ZenohOutput().listen)
    assert not ZenohOutput().multicast_scouting
    assert all("127.0.0.1" in s.transport for s in default_config().sensors)
    assert svc.proc is not None
    socks = _own_sockets(svc.proc.pid)
    ports = {p for _, _, p in socks}
    assert svc.cfg.rest.port in ports  # the REST server
    assert int(svc.cfg.output.listen[0].rsplit(":", 1)[1]) in ports  # Zenoh
    assert sum(1 for proto, _, _ in socks if proto == "udp") >= 10  # the UDP sensors
    for proto, ip, port in socks:
        assert ip in ("127.0.0.1", "::1"), (proto, ip, port)


def test_no_key_configured_refuses_writes(tmp_path: Path) -> None:
    cfg = fault_config(tmp_path, sensors=[])
    with ServiceProcess(cfg, tmp_path, api_key=None) as s:
        cur = s.http.get("/config").json()
        assert cur["rest"]["api_key"] in (None, SECRET_MASK)
        for headers in ({}, {"X-API-Key": "anything"}, {"Authorization": "Bearer x"}):
            r = s.http.put("/config", json=cur, headers=headers)
            assert r.status_code in (401, 403), r.status_code
        r = s.http.put("/config", json=cur, headers={"X-API-Key": "anything"})
        assert r.status_code == 403 and "no API key" in r.json()["detail"]


def test_inline_and_file_keys_are_masked(tmp_path: Path) -> None:
    keyfile = tmp_path / "key.txt"
    keyfile.write_text("file-s3cret-0987\n")
    cfg = fault_config(
        tmp_path,
        sensors=[],
        rest={
            "api_key": "inline-s3cret-1234",
            "api_key_file": str(keyfile),
            "api_key_env": "FEEDNAV_NO_SUCH_VAR",
        },
    )
    with ServiceProcess(cfg, tmp_path, api_key=None) as s:
        text = s.http.get("/config").text
        assert "inline-s3cret-1234" not in text and "file-s3cret-0987" not in text
        assert s.http.get("/config").json()["rest"]["api_key"] == SECRET_MASK
        cur = s.http.get("/config").json()
        cur["filter"]["gate_probability"] = 0.9991
        # the file's key is the one in force (the file wins over the inline key)
        assert (
            s.http.put("/config", json=cur, headers={"X-API-Key": "file-s3cret-0987"}).status_code
            == 200
        )
        # the masked inline key written back was restored, not replaced by the mask
        assert "inline-s3cret-1234" in s.config_path.read_text()
        assert "inline-s3cret-1234" not in s.log() and "file-s3cret-0987" not in s.log()


def test_router_acl_end_to_end_with_the_service(tmp_path: Path) -> None:
    """The deploy ACL on a Python router; the service a client with user "feednav"."""
    users_file = ROOT / "deploy" / "zenoh-users.txt"
    users = dict(line.split(":", 1) for line in users_file.read_text().split())
    ep = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config.from_file(str(ROOT / "deploy" / "zenoh-router.json5"))
    conf.insert_json5("listen/endpoints", json.dumps([ep]))
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users_file)))
    router = zenoh.open(conf)
    opened = [router]

    def client(user: str) -> zenoh.Session:
        c = zenoh.Config()
        c.insert_json5("mode", '"client"')
        c.insert_json5("connect/endpoints", json.dumps([ep]))
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": users[user]}))
        s = zenoh.open(c)
        opened.append(s)
        return s

    cfg = fault_config(
        tmp_path,
        sensors=[],
        output={
            "mode": "client",
            "listen": [],
            "connect": [ep],
            "username": "feednav",
            "password_env": "FAULTS_ZENOH_PW",
        },
    )
    os.environ["FAULTS_ZENOH_PW"] = users["feednav"]
    try:
        viewer = client("operator")
        got: queue.Queue[tuple[str, bytes]] = queue.Queue()
        sub = viewer.declare_subscriber(
            "fast/feed/**", lambda s: got.put((str(s.key_expr), bytes(s.payload.to_bytes())))
        )
        with ServiceProcess(cfg, tmp_path) as svc:
            wait_for(lambda: svc.health()["zenoh"].get("open"), 10.0, 0.2, "service on the router")
            spoofer = client("cable-controller")
            time.sleep(1.5)
            for _ in range(3):
                spoofer.put("fast/feed/health", b'{"spoofed": true}')
                spoofer.put("fast/feed/cabin/pose", b'{"spoofed": true}')
                time.sleep(0.2)
            time.sleep(1.0)
        seen = []
        while not got.empty():
            seen.append(got.get())
        sub.undeclare()
        health = [json.loads(p) for k, p in seen if k == "fast/feed/health"]
        assert health, seen[:3]
        assert all(h.get("instance") == cfg.output.instance for h in health), health[:3]
        assert not any(b"spoofed" in p for _, p in seen)
    finally:
        os.environ.pop("FAULTS_ZENOH_PW", None)
        for s in reversed(opened):
            s.close()
