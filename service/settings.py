"""Load, validate, persist and render FeedNav's configuration.

One TOML file plus environment overrides (``FEEDNAV_<SECTION>__<FIELD>``, nested with ``__``,
values parsed as JSON when they look like JSON), validated whole by
``api_schema.config.FeedNavConfig``. Errors name the field (``sensors[gnss2].antenna_c_m``).
The API key comes from the environment variable named by ``rest.api_key_env``, else the
file ``rest.api_key_file``, else the inline ``rest.api_key``; it is never printed.
"""

from __future__ import annotations

import json
import os
import tempfile
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, get_args, get_origin

import tomli_w
from pydantic import BaseModel, ValidationError
from pydantic_settings import BaseSettings, EnvSettingsSource, SettingsConfigDict
from pydantic_settings.sources.utils import parse_env_vars

from api_schema.config import RESTART_FIELDS, FeedNavConfig

SECRET_MASK = "**********"
ENV_PREFIX = "FEEDNAV_"


class ConfigError(Exception):
    """A configuration that was refused; ``problems`` name each bad field."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = problems
        super().__init__(f"{source}: " + "; ".join(problems))


class _EnvOverrides(BaseSettings):
    """The sections an environment variable may override (sensors are file-only)."""

    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX, env_nested_delimiter="__", extra="ignore", case_sensitive=False
    )
    site: dict[str, Any] | None = None
    geometry: dict[str, Any] | None = None
    filter: dict[str, Any] | None = None
    output: dict[str, Any] | None = None
    rest: dict[str, Any] | None = None
    capture: dict[str, Any] | None = None


def _parse_leaf(v: Any) -> Any:
    if isinstance(v, dict):
        return {k.lower(): _parse_leaf(x) for k, x in v.items()}
    if isinstance(v, str) and (v[:1] in ("[", "{", '"') or v in ("true", "false", "null")):
        try:
            return json.loads(v)
        except ValueError:
            return v
    return v


class _MappingEnvSource(EnvSettingsSource):
    """The environment source of pydantic-settings, reading a given mapping."""

    def __init__(self, environ: Mapping[str, str]) -> None:
        self._environ = environ
        super().__init__(_EnvOverrides)

    def _load_env_vars(self) -> Mapping[str, str | None]:
        return parse_env_vars(self._environ, False, False, None)


def env_overrides(environ: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The overrides present in ``environ`` (default: the process environment)."""
    raw = _MappingEnvSource(os.environ if environ is None else environ)()
    return {k: _parse_leaf(v) for k, v in raw.items() if v is not None}


def deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _loc_name(loc: tuple[int | str, ...], raw: Mapping[str, Any]) -> str:
    parts: list[str] = []
    i = 0
    while i < len(loc):
        p = loc[i]
        if p == "sensors" and i + 1 < len(loc) and isinstance(loc[i + 1], int):
            idx = int(loc[i + 1])
            sensors = raw.get("sensors")
            name = None
            if isinstance(sensors, list) and idx < len(sensors) and isinstance(sensors[idx], dict):
                name = sensors[idx].get("name")
            parts.append(f"sensors[{name if name else idx}]")
            i += 2
            # a discriminated union adds the tag ("gnss", "imu", ...) to the location
            if i < len(loc) and loc[i] in ("imu", "gnss", "total_station", "weather", "actuators"):
                i += 1
            continue
        if isinstance(p, int) and parts:
            parts[-1] += f"[{p}]"
        else:
            parts.append(str(p))
        i += 1
    return ".".join(parts) if parts else "(root)"


def describe_errors(err: ValidationError, raw: Mapping[str, Any]) -> list[str]:
    """One line per problem, each starting with the field's dotted name."""
    out = []
    for e in err.errors(include_url=False):
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown field"
        out.append(f"{_loc_name(tuple(e['loc']), raw)}: {msg}")
    return out


def validate_config(raw: Mapping[str, Any], source: str = "config") -> FeedNavConfig:
    """Validate a whole configuration dict or raise ConfigError naming every bad field."""
    try:
        return FeedNavConfig.model_validate(dict(raw))
    except ValidationError as err:
        raise ConfigError(source, describe_errors(err, raw)) from None


def load_config(path: str | Path | None, environ: Mapping[str, str] | None = None) -> FeedNavConfig:
    """Read ``path`` (TOML; None: defaults only), apply environment overrides, validate."""
    raw: dict[str, Any] = {}
    source = str(path) if path is not None else "defaults"
    if path is not None:
        try:
            raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(source, ["file not found"]) from None
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(source, [f"not valid TOML: {err}"]) from None
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(source, [f"unreadable: {err}"]) from None
    raw = deep_merge(raw, env_overrides(environ))
    return validate_config(raw, source)


def read_secret(env: Mapping[str, str], var: str, file: str | None) -> str | None:
    """A secret from the environment variable ``var``, else from the first line of ``file``
    (stripped); None when neither holds one or the file cannot be read."""
    v = env.get(var, "").strip()
    if v:
        return v
    if file:
        try:
            lines = Path(file).read_text(encoding="utf-8").splitlines()
        except OSError:
            return None
        if lines and lines[0].strip():
            return lines[0].strip()
    return None


def resolve_api_key(cfg: FeedNavConfig, environ: Mapping[str, str] | None = None) -> str | None:
    """The API key for write endpoints, or None (then writes are refused)."""
    rest = cfg.rest
    v = read_secret(os.environ if environ is None else environ, rest.api_key_env, rest.api_key_file)
    if v is not None:
        return v
    if rest.api_key is not None and rest.api_key.get_secret_value():
        return rest.api_key.get_secret_value()
    return None


def redacted(cfg: FeedNavConfig) -> dict[str, Any]:
    """The configuration as JSON with every secret masked (``GET /config``)."""
    out = cfg.model_dump(mode="json")
    if out["rest"].get("api_key") is not None:
        out["rest"]["api_key"] = SECRET_MASK
    return out


def restore_secrets(raw: dict[str, Any], current: FeedNavConfig) -> dict[str, Any]:
    """Put back secrets a client sent as the mask it got from ``GET /config``."""
    rest = raw.get("rest")
    if isinstance(rest, dict) and rest.get("api_key") == SECRET_MASK:
        rest = dict(rest)
        key = current.rest.api_key
        rest["api_key"] = key.get_secret_value() if key is not None else None
        raw = {**raw, "rest": rest}
    return raw


def changed_sections(old: FeedNavConfig, new: FeedNavConfig) -> list[str]:
    a, b = old.model_dump(mode="json"), new.model_dump(mode="json")
    ka, kb = old.rest.api_key, new.rest.api_key
    sa = ka.get_secret_value() if ka is not None else None
    sb = kb.get_secret_value() if kb is not None else None
    out = [k for k in type(old).model_fields if a.get(k) != b.get(k)]
    if sa != sb and "rest" not in out:
        out.append("rest")
    return out


def restart_needed(sections: list[str]) -> list[str]:
    return [s for s in sections if s in RESTART_FIELDS]


def plain_dict(cfg: FeedNavConfig) -> dict[str, Any]:
    """JSON-able dict with secrets in clear and None dropped (for writing TOML)."""
    out: dict[str, Any] = _drop_none(cfg.model_dump(mode="json"))
    if cfg.rest.api_key is not None:
        out["rest"]["api_key"] = cfg.rest.api_key.get_secret_value()
    return out


def _drop_none(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _drop_none(x) for k, x in v.items() if x is not None}
    if isinstance(v, list):
        return [_drop_none(x) for x in v]
    return v


def write_atomic(path: str | Path, text: str) -> None:
    """Replace ``path`` by ``text`` so that a crash leaves the old or the new file, whole."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        if p.exists():
            os.chmod(tmp, p.stat().st_mode & 0o777)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dfd = os.open(p.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def save_config(cfg: FeedNavConfig, path: str | Path, comments: bool = False) -> None:
    write_atomic(path, render_toml(cfg, comments=comments))


# Meanings of the fields api_schema leaves undescribed (TOML comments, docs/configuration.md).
FIELD_NOTES: dict[str, str] = {
    "site.origin_ecef_m": "ECEF position of the F frame's origin (reflector sphere centre), m",
    "site.name": "site name (reports only)",
    "geometry.reflector_radius_m": "reflector sphere radius R, m",
    "geometry.focal_length_m": "focal length f, m (focal surface radius R - f)",
    "geometry.max_zenith_deg": "largest zenith angle the telescope points to, deg",
    "geometry.cabin_max_inclination_deg": "largest cabin tilt, deg",
    "geometry.ab_rotator.pivot_c_m": "A-B rotator pivot in the cabin frame c, m",
    "geometry.ab_rotator.a_limit_deg": "A axis travel limit, deg",
    "geometry.ab_rotator.b_limit_deg": "B axis travel limit, deg",
    "geometry.stewart.base_joints_m": "six base joints in the Stewart base frame, m",
    "geometry.stewart.platform_joints_m": "six platform joints in the Stewart frame s, m",
    "geometry.stewart.leg_min_m": "shortest leg, m",
    "geometry.stewart.leg_max_m": "longest leg, m",
    "geometry.stewart.max_inclination_deg": "largest platform tilt, deg",
    "filter.float_policy": "RTK float fixes: refuse, downweight (float_sigma_m) or accept",
    "filter.coarse_align_s": "coarse alignment time, s",
    "filter.fine_align_s": "fine alignment time after the coarse one (mode aligning), s",
    "filter.max_sigma_position_m": "1-sigma position above this: invalid",
    "filter.max_sigma_attitude_deg": "1-sigma attitude above this: invalid",
    "filter.nees_window": "innovations in the divergence test window",
    "output.mode": "Zenoh session mode: peer or client",
    "output.listen": "Zenoh endpoints to listen on",
    "output.connect": "Zenoh endpoints (routers or peers) to connect to",
    "output.multicast_scouting": "Zenoh multicast scouting (off: never touches the plant LAN)",
    "output.key_prefix": "prefix of every Zenoh key",
    "output.pose_rate_hz": "pose publications per second and body",
    "output.health_rate_hz": "health publications per second",
    "output.instance": "instance name: liveliness token <prefix>/service/<instance>",
    "rest.host": "REST bind address (loopback unless told otherwise)",
    "rest.port": "REST port (0: any free port)",
    "rest.max_body_bytes": "request bodies larger than this get 413",
    "rest.stream_rate_hz": "operator page updates per second (/stream)",
    "capture.enabled": "write a capture file of every byte exchanged",
    "capture.directory": "directory of the capture files",
    "capture.flush_interval_s": "fsync the capture this often, s",
    "capture.fsync": "fsync at all (off: a power cut may lose the page cache)",
    "name": "sensor name: capture stream, health row, measurement source",
    "enabled": "false: configured but not read",
    "kind": "imu, gnss, total_station, weather or actuators",
    "protocol": "wire protocol (fixed by kind)",
    "body": "body the sensor is on: cabin or stewart",
    "rate_hz": "nominal output rate, Hz",
    "spec.gyro_arw_deg_rt_h": "gyro angle random walk, deg/sqrt(h)",
    "spec.gyro_bias_instability_deg_h": "gyro bias instability, deg/h",
    "spec.gyro_bias_repeatability_deg_h": "gyro turn-on bias, deg/h",
    "spec.gyro_bias_corr_time_s": "gyro bias correlation time, s",
    "spec.gyro_scale_ppm": "gyro scale factor error, ppm",
    "spec.gyro_range_deg_s": "gyro range (frames beyond it are dropped), deg/s",
    "spec.accel_bias_ug": "accelerometer turn-on bias, ug",
    "spec.accel_bias_instability_ug": "accelerometer bias instability, ug",
    "spec.accel_bias_corr_time_s": "accelerometer bias correlation time, s",
    "spec.accel_scale_ppm": "accelerometer scale factor error, ppm",
    "spec.accel_range_g": "accelerometer range (frames beyond it are dropped), g",
    "instrument_delay_s": (
        "delay from a measurement to its first reply (DistTime: the shortest), s; "
        "calibrated online from here"
    ),
    "reply_timeout_s": (
        "a reply later than this is dropped (late); longer than the measuring cycle, s"
    ),
    "angle_sigma_arcsec": "angle 1-sigma, arcsec",
    "distance_sigma_mm": "distance 1-sigma, constant part, mm",
    "distance_sigma_ppm": "distance 1-sigma, proportional part, ppm",
    "time_sigma_s": "1-sigma of the observation time (reply latency jitter), s",
    "ab_sigma_arcsec": "A-B encoder 1-sigma, arcsec",
    "leg_sigma_mm": "leg encoder 1-sigma, mm",
}


# ---- TOML rendering (with the field descriptions as comments) ----


def _toml_value(v: Any) -> str:
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    line = tomli_w.dumps({"v": v}).strip()
    return line[len("v = ") :]


def _description(model: type[BaseModel], name: str) -> str | None:
    f = model.model_fields.get(name)
    return f.description if f is not None else None


def _submodel(model: type[BaseModel], name: str) -> type[BaseModel] | None:
    f = model.model_fields.get(name)
    if f is None:
        return None
    ann = f.annotation
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for a in get_args(ann):
        if isinstance(a, type) and issubclass(a, BaseModel):
            return a
    if get_origin(ann) is None:
        return None
    return None


def _note(header: str, name: str) -> str | None:
    if header == "sensors":
        return FIELD_NOTES.get(name)
    h = header.split(".", 1)[1] if header.startswith("sensors.") else header
    return FIELD_NOTES.get(f"{h}.{name}")


def _emit_table(
    lines: list[str],
    header: str,
    model: type[BaseModel] | None,
    data: dict[str, Any],
    comments: bool,
    array: bool = False,
) -> None:
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict) or k == "prisms_s_m"}
    tables = {k: v for k, v in data.items() if k not in scalars}
    lines.append("")
    if comments and model is not None and model.__doc__ and not array:
        doc = model.__doc__.strip().splitlines()[0]
        if not doc.startswith(("A base class", "Usage docs")):
            lines.append(f"# {doc}")
    lines.append(f"[[{header}]]" if array else f"[{header}]")
    for k, v in scalars.items():
        if k == "prisms_s_m":
            continue
        d = (_description(model, k) or _note(header, k)) if (comments and model) else None
        if d:
            lines.append(f"# {d}")
        lines.append(f"{k} = {_toml_value(v)}")
    if "prisms_s_m" in data:
        sub = f"{header}.prisms_s_m"
        lines.append("")
        if comments and model is not None:
            lines.append(f"# {_description(model, 'prisms_s_m')}")
        lines.append(f"[{sub}]")
        for k, v in data["prisms_s_m"].items():
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in tables.items():
        sm = _submodel(model, k) if model is not None else None
        _emit_table(lines, f"{header}.{k}", sm, v, comments)


def render_toml(cfg: FeedNavConfig, comments: bool = True) -> str:
    """The configuration as TOML; with ``comments``, each field's description above it."""
    from api_schema import config as schema

    data = plain_dict(cfg)
    lines: list[str] = []
    if comments:
        lines += [
            "# FeedNav configuration (DESIGN §6). Generated from api_schema.defaults.",
            "# Units are in the field names (_m, _deg, _s, _hz). Positions are in the FAST",
            "# frame F unless the name says c (cabin), s (Stewart platform) or base.",
            "# Environment overrides: FEEDNAV_<SECTION>__<FIELD>, e.g. FEEDNAV_REST__PORT=8081.",
            "# The API key: set the variable named by rest.api_key_env (FEEDNAV_API_KEY).",
        ]
    kinds: dict[str, type[BaseModel]] = {
        "imu": schema.ImuSensor,
        "gnss": schema.GnssSensor,
        "total_station": schema.TotalStationSensor,
        "weather": schema.WeatherSensor,
        "actuators": schema.ActuatorSensor,
    }
    for section in ("site", "geometry", "filter", "output", "rest", "capture"):
        _emit_table(lines, section, _submodel(FeedNavConfig, section), data[section], comments)
    seen: set[str] = set()
    for s in data["sensors"]:
        model = kinds.get(s.get("kind", ""))
        if comments:
            lines += ["", f"# sensor {s['name']} ({s['kind']})"]
        first = s["kind"] not in seen
        seen.add(s["kind"])
        _emit_table(lines, "sensors", model, s, comments and first, array=True)
    return "\n".join(lines).lstrip("\n") + "\n"


# ---- command-line overrides (run, demo) ----


def add_override_arguments(p: Any) -> None:
    """The flags ``run`` and ``demo`` share (argparse parser ``p``)."""
    p.add_argument("--http-host", help="REST bind address (default from config: 127.0.0.1)")
    p.add_argument("--http-port", type=int, help="REST port (0: any free port)")
    p.add_argument("--zenoh-mode", choices=("peer", "client"), help="Zenoh session mode")
    p.add_argument(
        "--zenoh-listen",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh listen endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    p.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to (repeatable)",
    )
    p.add_argument("--zenoh-no-listen", action="store_true", help="do not listen (clients)")
    p.add_argument("--capture-dir", help="directory of the capture file")
    p.add_argument("--no-capture", action="store_true", help="do not write a capture file")
    p.add_argument("--instance", help="instance name (liveliness token)")


def apply_overrides(cfg: FeedNavConfig, args: Any) -> FeedNavConfig:
    """``cfg`` with the command-line flags applied, validated again as a whole."""
    raw = cfg.model_dump(mode="python")
    out, rest, cap = raw["output"], raw["rest"], raw["capture"]
    if getattr(args, "http_host", None):
        rest["host"] = args.http_host
    if getattr(args, "http_port", None) is not None:
        rest["port"] = args.http_port
    if getattr(args, "zenoh_mode", None):
        out["mode"] = args.zenoh_mode
    if getattr(args, "zenoh_listen", None):
        out["listen"] = list(args.zenoh_listen)
    if getattr(args, "zenoh_no_listen", False):
        out["listen"] = []
    if getattr(args, "zenoh_connect", None):
        out["connect"] = list(args.zenoh_connect)
    if getattr(args, "capture_dir", None):
        cap["directory"] = args.capture_dir
    if getattr(args, "no_capture", False):
        cap["enabled"] = False
    if getattr(args, "instance", None):
        out["instance"] = args.instance
    return validate_config(raw, "command line")


# ---- reference table (docs/configuration.md) ----


def _field_rows(model: type[BaseModel], prefix: str) -> list[tuple[str, str, str]]:
    rows: list[tuple[str, str, str]] = []
    for name, f in model.model_fields.items():
        sub = _submodel(model, name)
        if sub is not None and name != "sensors":
            rows += _field_rows(sub, f"{prefix}{name}.")
            continue
        if f.default_factory is not None:
            default: Any = f.default_factory()  # type: ignore[call-arg]
        else:
            default = f.default
        if isinstance(default, BaseModel):
            default = default.model_dump(mode="json")
        shown = "required" if f.is_required() else json.dumps(default, default=str)
        if len(shown) > 40:
            shown = shown[:37] + "..."
        key = f"{prefix}{name}"
        rows.append((key, shown, f.description or FIELD_NOTES.get(key, "")))
    return rows


def config_reference_markdown() -> str:
    """Every configuration field with its default and description, as Markdown tables."""
    from api_schema import config as schema

    out = ["| field | default | meaning |", "|---|---|---|"]
    for section in ("site", "geometry", "filter", "output", "rest", "capture"):
        sub = _submodel(FeedNavConfig, section)
        assert sub is not None
        for k, d, m in _field_rows(sub, f"{section}."):
            out.append(f"| `{k}` | `{d}` | {m} |")
    kinds: list[type[BaseModel]] = [
        schema.ImuSensor,
        schema.GnssSensor,
        schema.TotalStationSensor,
        schema.WeatherSensor,
        schema.ActuatorSensor,
    ]
    for model in kinds:
        kind = model.model_fields["kind"].default
        out += [
            "",
            f'`[[sensors]]` with `kind = "{kind}"`:',
            "",
            "| field | default | meaning |",
            "|---|---|---|",
        ]
        for k, d, m in _field_rows(model, ""):
            out.append(f"| `{k}` | `{d}` | {m} |")
    return "\n".join(out) + "\n"
