"""Shared fixtures: one truth of the paper scenario per session (building it takes ~1.5 s)."""

from __future__ import annotations

import pytest

from api_schema.defaults import default_config
from simulator.feed_support import FeedSupportTruth
from simulator.scenario import Scenario


@pytest.fixture(scope="session")
def paper() -> Scenario:
    return Scenario.load("paper")


@pytest.fixture(scope="session")
def truth(paper: Scenario) -> FeedSupportTruth:
    return FeedSupportTruth(paper, default_config(), seed=3)


SHORT = """
base = "paper"
name = "short"
description = "A 70 s cut of the paper scenario for tests"
[source]
duration_s = 60.0
[phases]
align_s = 10.0
changing_s = 30.0
[slew]
from_az_deg = 328.0
from_za_deg = 11.0
start_s = 2.0
end_s = 25.0
"""


@pytest.fixture(scope="session")
def short_path(tmp_path_factory: pytest.TempPathFactory) -> str:
    p = tmp_path_factory.mktemp("scn") / "short.toml"
    p.write_text(SHORT)
    return str(p)
