"""The session configuration a ``ZenohOutput`` gives (``service.zenoh_session``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from api_schema.config import ZenohOutput
from service.zenoh_session import RECONNECT_RETRY, zenoh_config, zenoh_password


def _get(conf: object, key: str) -> object:
    return json.loads(conf.get_json(key))  # type: ignore[attr-defined]


def test_a_client_with_its_lease_and_retries() -> None:
    out = ZenohOutput(mode="client", listen=[], connect=["tcp/127.0.0.1:7447"], lease_ms=250)
    conf = zenoh_config(out, drop_wait_us=1234, queue_batches=16)
    assert _get(conf, "mode") == "client"
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(conf, "transport/link/tx/lease") == 250
    assert _get(conf, "transport/link/tx/queue/congestion_control/drop/wait_before_drop") == 1234
    assert _get(conf, "transport/link/tx/queue/size/data") == 16
    assert _get(conf, "scouting/multicast/enabled") is False
    retry = _get(conf, "connect/retry")
    assert isinstance(retry, dict) and retry["period_max_ms"] == 2000
    assert "period_max_ms: 2000" in RECONNECT_RETRY


def test_credentials_from_the_environment_before_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    secret = tmp_path / "pw"
    secret.write_text("from-file\nignored\n")
    out = ZenohOutput(username="feednav", password_env="FN_TEST_PW", password_file=str(secret))
    monkeypatch.delenv("FN_TEST_PW", raising=False)
    assert zenoh_password(out) == "from-file"
    monkeypatch.setenv("FN_TEST_PW", "from-env")
    assert zenoh_password(out) == "from-env"
    auth = _get(zenoh_config(out), "transport/auth/usrpwd")
    assert isinstance(auth, dict) and auth["user"] == "feednav"
