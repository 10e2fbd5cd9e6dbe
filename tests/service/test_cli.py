"""The feednav front end: every subcommand listed, a missing module reported, schema export."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from api_schema.export import SCHEMA_DIR, message_schemas, render
from api_schema.pose import Pose
from service import cli
from tests.service.netutil import run_feednav


def test_help_lists_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    for name in cli.COMMANDS:
        assert name in out


def test_missing_command_module_is_reported(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(cli, "COMMANDS", (*cli.COMMANDS, "not_written_yet"))
    assert cli.main(["not_written_yet"]) == 2
    assert "unavailable" in capsys.readouterr().err
    assert cli.main([]) == 2


def test_schema_files_are_current_and_describe_the_messages(tmp_path: Path) -> None:
    r = run_feednav("schema", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    for fname, schema in message_schemas().items():
        assert (tmp_path / fname).read_text() == render(schema)
        assert (SCHEMA_DIR / fname).read_text() == render(schema), "run feednav schema"
    pose = json.loads((tmp_path / "pose.schema.json").read_text())
    assert pose["$schema"].endswith("2020-12/schema")
    assert "fast/feed/cabin/pose" in pose["$comment"]
    assert set(pose["required"]) >= {"body", "seq", "t", "position", "attitude", "mode"}
    assert pose["properties"]["mode"]["enum"] == [
        "aligning",
        "gnss_ins",
        "ts_ins",
        "kinematic",
        "ins_only",
        "invalid",
    ]
    # a real message carries exactly the schema's properties
    example = Pose.model_validate(
        {
            "body": "cabin",
            "seq": 1,
            "t": 1.0,
            "position": {"x": 0, "y": 0, "z": 0},
            "velocity": {"x": 0, "y": 0, "z": 0},
            "attitude": {"yaw": 0, "pitch": 0, "roll": 0},
            "quaternion": {"w": 1, "x": 0, "y": 0, "z": 0},
            "sigma_position": {"x": 0, "y": 0, "z": 0},
            "sigma_attitude": {"yaw": 0, "pitch": 0, "roll": 0},
            "mode": "gnss_ins",
        }
    ).model_dump(mode="json")
    assert set(example) == set(pose["properties"])
    vec = pose["$defs"]["Vector3"]
    assert vec["required"] == ["x", "y", "z"]
