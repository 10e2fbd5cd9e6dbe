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
