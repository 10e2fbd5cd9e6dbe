"""Configuration: TOML + environment, errors that name the field, key resolution, atomic save."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import pytest

from api_schema.defaults import default_config
from service.settings import (
    SECRET_MASK,
    ConfigError,
    changed_sections,
    env_overrides,
    load_config,
    redacted,
    render_toml,
    resolve_api_key,
    restart_needed,
    restore_secrets,
    save_config,
    validate_config,
    write_atomic,
)

REPO = Path(__file__).resolve().parents[2]


def test_rendered_defaults_round_trip(tmp_path: Path) -> None:
    cfg = default_config()
    p = tmp_path / "c.toml"
    p.write_text(render_toml(cfg))
    assert load_config(p, environ={}) == cfg
    assert "# chi-square gate on each innovation" in p.read_text()


def test_example_file_is_the_generated_one() -> None:
    example = REPO / "config" / "feednav.example.toml"
    assert example.read_text() == render_toml(default_config(), comments=True)


def test_environment_overrides_nested_fields(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    save_config(default_config(), p)
    env = {
        "FEEDNAV_OUTPUT__MODE": "client",
        "FEEDNAV_OUTPUT__CONNECT": '["tcp/127.0.0.1:7448"]',
        "FEEDNAV_REST__PORT": "8181",
        "FEEDNAV_API_KEY": "not-a-config-field",
        "UNRELATED": "x",
    }
    cfg = load_config(p, environ=env)
    assert cfg.output.mode == "client"
    assert cfg.output.connect == ["tcp/127.0.0.1:7448"]
    assert cfg.rest.port == 8181
    assert cfg.sensors == default_config().sensors
    assert env_overrides({}) == {}


def test_bad_file_names_the_field(tmp_path: Path) -> None:
    raw = tomllib.loads(render_toml(default_config()))
    raw["sensors"][3]["antenna_c_m"] = [1.0, "north", 2.0]
    raw["output"]["pose_rate_hz"] = -5
    raw["rest"]["colour"] = "blue"
    with pytest.raises(ConfigError) as err:
        validate_config(raw, "x.toml")
    text = str(err.value)
    assert "sensors[gnss2].antenna_c_m[1]" in text
    assert "output.pose_rate_hz" in text
    assert "rest.colour: unknown field" in text


def test_bad_env_value_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"rest\.port"):
        load_config(None, environ={"FEEDNAV_REST__PORT": "eighty"})


def test_missing_and_broken_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_config(tmp_path / "nope.toml", environ={})
    bad = tmp_path / "bad.toml"
    bad.write_text("[rest\nport = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad, environ={})


def test_api_key_sources_and_redaction(tmp_path: Path) -> None:
    raw = default_config().model_dump(mode="json")
    raw["rest"]["api_key"] = "inline-secret"
    cfg = validate_config(raw)
    assert resolve_api_key(cfg, environ={}) == "inline-secret"
    keyfile = tmp_path / "key"
    keyfile.write_text("file-secret\nignored\n")
    raw["rest"]["api_key_file"] = str(keyfile)
    cfg = validate_config(raw)
    assert resolve_api_key(cfg, environ={}) == "file-secret"
    assert resolve_api_key(cfg, environ={"FEEDNAV_API_KEY": "env-secret"}) == "env-secret"
    assert resolve_api_key(default_config(), environ={}) is None
    shown = redacted(cfg)
    assert shown["rest"]["api_key"] == SECRET_MASK
    assert "inline-secret" not in str(shown)
    # a client that PUTs back what GET showed keeps the secret
    back = restore_secrets(shown, cfg)
    assert validate_config(back).rest.api_key is not None
    assert validate_config(back).rest.api_key.get_secret_value() == "inline-secret"  # type: ignore[union-attr]


def test_saved_file_keeps_the_inline_secret(tmp_path: Path) -> None:
    raw = default_config().model_dump(mode="json")
    raw["rest"]["api_key"] = "s3"
    cfg = validate_config(raw)
    p = tmp_path / "c.toml"
    save_config(cfg, p)
    assert resolve_api_key(load_config(p, environ={}), environ={}) == "s3"


def test_changed_and_restart_sections() -> None:
    a = default_config()
    raw = a.model_dump(mode="json")
    raw["filter"]["gate_probability"] = 0.999
    raw["output"]["pose_rate_hz"] = 20.0
    b = validate_config(raw)
    ch = changed_sections(a, b)
    assert sorted(ch) == ["filter", "output"]
    assert restart_needed(ch) == ["output"]


def test_write_atomic_replaces_whole_and_leaves_no_temp(tmp_path: Path) -> None:
    p = tmp_path / "sub" / "c.toml"
    write_atomic(p, "a = 1\n")
    os.chmod(p, 0o600)
    write_atomic(p, "a = 2\n")
    assert p.read_text() == "a = 2\n"
    assert oct(p.stat().st_mode & 0o777) == oct(0o600)
    assert [x.name for x in p.parent.iterdir()] == ["c.toml"]


def test_configuration_reference_table_is_current() -> None:
    """docs/configuration.md holds every field of the schema, as rendered from it."""
    from service.settings import config_reference_markdown

    text = (REPO / "docs" / "configuration.md").read_text()
    a, b = "<!-- config-reference:start -->\n", "<!-- config-reference:end -->"
    assert text[text.index(a) + len(a) : text.index(b)] == config_reference_markdown()


SAVER = """
import sys
from api_schema.defaults import default_config
from service.settings import save_config, validate_config
raw = default_config().model_dump(mode="python")
i = 0
while True:
    raw["rest"]["port"] = 8000 + i % 2
    save_config(validate_config(raw), sys.argv[1])
    i += 1
    if i == 20:
        print("ready", flush=True)
"""


def test_kill_9_while_saving_leaves_a_whole_config(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    p = tmp_path / "c.toml"
    for delay in (0.05, 0.13, 0.31):
        proc = subprocess.Popen(
            [sys.executable, "-c", SAVER, str(p)], cwd=REPO, stdout=subprocess.PIPE
        )
        assert proc.stdout is not None and proc.stdout.readline().strip() == b"ready"
        time.sleep(delay)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        proc.stdout.close()
        assert load_config(p, environ={}).rest.port in (8000, 8001)
