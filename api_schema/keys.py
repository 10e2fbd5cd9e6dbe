"""Zenoh key expressions, all under one configurable prefix (default ``fast/feed``)."""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_PREFIX = "fast/feed"


@dataclass(frozen=True, slots=True)
class Keys:
    prefix: str = DEFAULT_PREFIX

    def pose(self, body: str) -> str:
        return f"{self.prefix}/{body}/pose"

    @property
    def cabin_pose(self) -> str:
        return self.pose("cabin")

    @property
    def stewart_pose(self) -> str:
        return self.pose("stewart")

    @property
    def health(self) -> str:
        return f"{self.prefix}/health"

    @property
    def actuators(self) -> str:
        return f"{self.prefix}/stewart/actuators"

    def liveliness(self, instance: str) -> str:
        return f"{self.prefix}/service/{instance}"

    @property
    def liveliness_all(self) -> str:
        return f"{self.prefix}/service/*"

    def instance_health(self, instance: str) -> str:
        """One instance's own health document (published by every instance of a pair)."""
        return f"{self.prefix}/health/{instance}"

    def raw(self, sensor: str) -> str:
        """A sensor's raw chunks as a gateway reads and writes them (``api_schema.raw``)."""
        return f"{self.prefix}/raw/{sensor}"

    @property
    def raw_all(self) -> str:
        return f"{self.prefix}/raw/**"

    def gateway(self, instance: str) -> str:
        """Liveliness token of a gateway while its Zenoh session is up."""
        return f"{self.prefix}/gateway/{instance}"

    @property
    def gateway_all(self) -> str:
        return f"{self.prefix}/gateway/*"

    def publisher(self, term: int, instance: str) -> str:
        """Liveliness token of the instance that publishes the poses, with its term."""
        return f"{self.prefix}/publisher/{term}/{instance}"

    @property
    def publisher_all(self) -> str:
        return f"{self.prefix}/publisher/*/*"

    def parse_publisher(self, key: str) -> tuple[int, str] | None:
        """(term, instance) of a publisher token's key; None for any other key."""
        head = f"{self.prefix}/publisher/"
        if not key.startswith(head):
            return None
        term, _, instance = key[len(head) :].partition("/")
        if not term.isdigit() or not instance or "/" in instance:
            return None
        return int(term), instance
