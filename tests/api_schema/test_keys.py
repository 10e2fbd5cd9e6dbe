"""The Zenoh key expressions: every key under the prefix, and the publisher token's parse."""

from __future__ import annotations

import pytest

from api_schema.keys import DEFAULT_PREFIX, Keys


def test_every_key_is_under_the_prefix() -> None:
    k = Keys("site/a")
    keys = [
        k.cabin_pose,
        k.stewart_pose,
        k.health,
        k.actuators,
        k.liveliness("n1"),
        k.liveliness_all,
        k.instance_health("n1"),
        k.raw("imu_cabin"),
        k.raw_all,
        k.gateway("g1"),
        k.gateway_all,
        k.publisher(3, "n1"),
        k.publisher_all,
    ]
    assert all(key.startswith("site/a/") for key in keys)
    assert len(set(keys)) == len(keys)
    assert Keys().cabin_pose == f"{DEFAULT_PREFIX}/cabin/pose"


def test_publisher_token_round_trips() -> None:
    k = Keys()
    assert k.parse_publisher(k.publisher(12, "feednav-a")) == (12, "feednav-a")


@pytest.mark.parametrize(
    "key",
    [
        "other/prefix/publisher/1/a",
        f"{DEFAULT_PREFIX}/publisher/x/a",
        f"{DEFAULT_PREFIX}/publisher/1/",
        f"{DEFAULT_PREFIX}/publisher/1/a/b",
        f"{DEFAULT_PREFIX}/gateway/g1",
    ],
)
def test_other_keys_are_not_publisher_tokens(key: str) -> None:
    assert Keys().parse_publisher(key) is None
