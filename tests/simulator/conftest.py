"""Shared fixtures: one truth of the paper scenario per session (building it takes ~1.5 s)."""

from __future__ import annotations

import pytest

from api_schema.defaults import default_config
from simulator.feed_support import FeedSupportTruth
from simulator.scenario import Scenario
from tests.short_scenario import SHORT


@pytest.fixture(scope="session")
def paper() -> Scenario:
    return Scenario.load("paper")


@pytest.fixture(scope="session")
def truth(paper: Scenario) -> FeedSupportTruth:
    return FeedSupportTruth(paper, default_config(), seed=3)


@pytest.fixture(scope="session")
def short_path(tmp_path_factory: pytest.TempPathFactory) -> str:
    p = tmp_path_factory.mktemp("scn") / "short.toml"
    p.write_text(SHORT)
    return str(p)
