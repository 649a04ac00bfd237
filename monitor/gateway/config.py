"""The gateway configuration: pydantic models loaded from TOML, with environment overrides.

``load_config("gateway.toml")`` reads the file, applies ``BEARING_MONITOR_<SECTION>__<KEY>=value``
environment overrides (pydantic-settings; they win over the file; lists and tables as JSON), and validates
everything at once. Every model forbids unknown keys, so a typo stops start-up with a `ConfigError` naming
the key, e.g. ``gateway.toml: bearings.0.geometry: unknown bearing '62O5' (close: 6205)``.

Example (the full schema is the models below)::

    [gateway]
    site = "site1"
    id = "gw1"

    [transport]
    kind = "zenoh"                        # zenoh | can | virtual | mcap
    [transport.zenoh]
    mode = "peer"
    listen = ["tcp/127.0.0.1:7447"]

    [[bearings]]
    id = "de"
    machine = "pump3"
    geometry = "6205"                     # catalogue name, or "balls=9,ball_mm=7.94,pitch_mm=39.04,angle_deg=0"
    axes = ["x"]                          # raw keys plant/site1/pump3/de/accel/x
    fs_hz = 51200
    can_ids = { x = 0x100 }               # only with transport.kind = "can"
    speed = { source = "fixed", rpm = 1797 }

    [windows]
    length_s = 1.0
    overlap = 0.5

    [recording]
    directory = "recordings"

    [alerting]
    raise_windows = 3

    [state]                               # learned limits, alert states, trends kept across restarts
    directory = "/var/lib/bearing-monitor"  # default: recording.directory
"""
from __future__ import annotations

import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict, SettingsError

from monitor import keys
from monitor.condition.alerts import AlertPolicy
from monitor.condition.condition import Iso20816Spec, OperatingStateSpec, check_operating_states
from simulator.errors import InputError

ENV_PREFIX = "BEARING_MONITOR_"


class ConfigError(InputError):
    """A configuration that does not validate; the message names the file, the key and the problem."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GatewaySection(_Model):
    site: str = Field(..., description="site id, first chunk of every key")
    id: str = Field("gw1", description="gateway id (status/alive keys)")

    @field_validator("site", "id")
    @classmethod
    def _ids(cls, v: str, info: ValidationInfo) -> str:
        return keys.validate_id(v, info.field_name)


class SpeedSource(_Model):
    """Where the shaft speed comes from."""

    source: Literal["fixed", "tacho", "estimated"] = "fixed"
    rpm: float | None = Field(None, description="fixed: the speed; tacho: until the first tacho reading; "
                                                 "estimated: the nominal speed the search starts from")
    tacho_key: str | None = Field(None, description="tacho: raw key of the once-per-rev pulse channel")
    pulses_per_rev: int = Field(1, ge=1, le=1000)
    rpm_min: float | None = Field(None, gt=0, description="estimated: lowest plausible speed")
    rpm_max: float | None = Field(None, gt=0, description="estimated: highest plausible speed")

    @field_validator("rpm")
    @classmethod
    def _rpm(cls, v: float | None) -> float | None:
        if v is not None and not (math.isfinite(v) and 0 < v <= 60_000):
            raise ValueError(f"rpm must be in (0, 60000], got {v}")
        return v

    @model_validator(mode="after")
    def _complete(self) -> "SpeedSource":
        if self.source in ("fixed", "estimated") and self.rpm is None:
            raise ValueError(f"speed source '{self.source}' needs 'rpm'")
        if self.source == "tacho":
            if not self.tacho_key:
                raise ValueError("speed source 'tacho' needs 'tacho_key'")
            keys.parse_raw_key(self.tacho_key)
        if self.rpm_min is not None and self.rpm_max is not None and self.rpm_min >= self.rpm_max:
            raise ValueError("rpm_min must be < rpm_max")
        return self


class BearingSection(_Model):
    """One monitored bearing and the channels (axes) that watch it."""

    id: str
    machine: str
    geometry: str = Field(..., description="catalogue name or balls=..,ball_mm=..,pitch_mm=..,angle_deg=..")
    axes: list[str] = Field(default_factory=lambda: ["x"], min_length=1)
    fs_hz: float | None = Field(None, gt=0, le=10e6, description="expected sample rate; other blocks are rejected")
    units: Literal["m/s^2", "g"] = "m/s^2"
    speed: SpeedSource
    can_ids: dict[str, int] = Field(default_factory=dict, description="axis -> CAN data id (CAN transport)")
    # Operating states (speed bands) with alarm limits, and the ISO 20816-3 class (monitor.condition.condition).
    operating_states: list[OperatingStateSpec] = Field(default_factory=list, description="none: no limit alerts")
    iso20816: Iso20816Spec | None = Field(None, description="machine group and support: ISO zone A-D per window")

    @field_validator("operating_states")
    @classmethod
    def _states(cls, v: list[OperatingStateSpec]) -> list[OperatingStateSpec]:
        return check_operating_states(v)

    @field_validator("id", "machine")
    @classmethod
    def _ids(cls, v: str, info: ValidationInfo) -> str:
        return keys.validate_id(v, info.field_name)

    @field_validator("axes")
    @classmethod
    def _axes(cls, v: list[str]) -> list[str]:
        for a in v:
            keys.validate_id(a, "axis")
        if len(set(v)) != len(v):
            raise ValueError("axes repeat")
        return v

    @field_validator("geometry")
    @classmethod
    def _geometry(cls, v: str) -> str:
        resolve_geometry(v)  # raises a ValueError subclass naming close catalogue matches
        return v

    @model_validator(mode="after")
    def _can_axes(self) -> "BearingSection":
        unknown = set(self.can_ids) - set(self.axes)
        if unknown:
            raise ValueError(f"can_ids name axes that are not in 'axes': {sorted(unknown)}")
        return self

    def raw_keys(self, site: str) -> list[str]:
        return [keys.raw_key(site, self.machine, self.id, a) for a in self.axes]

    @property
    def bearing_geometry(self):
        return resolve_geometry(self.geometry)


def resolve_geometry(text: str):
    """`BearingGeometry` from a catalogue name or a ``balls=..,ball_mm=..`` string."""
    from simulator import lookup_bearing, parse_geometry

    return parse_geometry(text) if "=" in text else lookup_bearing(text)


class WindowsSection(_Model):
    length_s: float = Field(1.0, gt=0, le=60, description="analysis window length")
    overlap: float = Field(0.5, ge=0, lt=1, description="fraction of a window shared with the next")

    @property
    def hop_s(self) -> float:
        return self.length_s * (1.0 - self.overlap)


class TransportSection(_Model):
    kind: Literal["zenoh", "can", "virtual", "mcap"] = "zenoh"
    zenoh: dict[str, Any] = Field(default_factory=lambda: {"mode": "peer", "listen": ["tcp/127.0.0.1:7447"]})
    can: dict[str, Any] = Field(default_factory=dict, description="CAN options except 'ids' (from bearings)")
    virtual: dict[str, Any] = Field(default_factory=dict)
    mcap: dict[str, Any] = Field(default_factory=dict)
    publish: dict[str, Any] | None = Field(
        None, description="zenoh options of a separate session for alerts/status (default: the ingest session "
                          "if zenoh, else a peer session per 'zenoh')")


class RecordingSection(_Model):
    enabled: bool = True
    directory: str = "recordings"
    prefix: str = "bearing-monitor"
    segment_max_mb: float = Field(256, gt=0)
    segment_max_age_s: float = Field(3600, gt=0)
    retention_max_mb: float | None = Field(10_240, gt=0)
    flush_interval_s: float = Field(1.0, gt=0, le=60)
    compression: Literal["zstd", "lz4", "none"] = Field(
        "lz4", description="of the MCAP chunks: lz4 (default) takes ~1/7 of zstd's CPU on sensor data and "
        "the float32 waveforms, for ~8 % more disk; zstd (level 3) saves those 8 % (docs/streaming.md, 'Foxglove')")
    record_raw: bool = True
    foxglove: bool = Field(True, description="each raw block recorded as its waveform (the only copy: readers "
                           "rebuild the wire bytes from it) and each window's envelope spectrum, in protobuf "
                           "(monitor.io.foxglove): what Foxglove plots; false: the raw channel (the wire bytes) "
                           "and no spectra, ~2 bytes a sample less on disk and less ingest CPU "
                           "(docs/streaming.md, 'One copy')")

    @field_validator("prefix")
    @classmethod
    def _prefix(cls, v: str) -> str:
        return keys.validate_id(v, "prefix")


class LimitsSection(_Model):
    """Resource bounds: what may queue before something is dropped (and counted)."""

    analysis_queue_windows: int = Field(64, ge=1, le=100_000, description="windows waiting for analysis")
    ingest_queue_messages: int = Field(8192, ge=1, le=1_000_000, description="transport inbox capacity")
    analysis_workers: int = Field(1, ge=1, le=64, description="analysis threads (each runs one window at a time)")
    analysis_processes: int = Field(0, ge=0, le=64, description="run the analysis in this many worker processes "
                                    "(0: in the analysis threads; >0 takes the analysis off the ingest's GIL)")
    analysis_timeout_s: float = Field(30.0, gt=0, le=3600, description="an analysis process that takes longer "
                                      "than this over one window is killed and replaced (the window is lost, "
                                      "counted): a hung worker must not take its share of the analysis with it")
    max_block_samples: int = Field(1 << 20, ge=1, le=1 << 22, description="larger blocks are rejected (counted) "
                                   "before they are decoded: 2**20 samples is 20 s at 51.2 kHz")
    max_channels: int = Field(256, ge=1, le=4096, description="raw channels one gateway may configure "
                              "(each holds a window buffer and a state machine)")
    silent_after_s: float = Field(10.0, gt=0, description="a channel without blocks this long is reported silent")


class LoggingSection(_Model):
    level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"


class LivePageSection(_Model):
    """The read-only live page (monitor.gateway.livepage): off unless enabled, bound to localhost by default."""

    enabled: bool = False
    host: str = Field("127.0.0.1", description="bind address; 0.0.0.0 exposes the page to the plant network")
    port: int = Field(8080, ge=0, le=65535, description="TCP port (0: any free port, logged at start)")
    refresh_s: float = Field(2.0, ge=0.2, le=3600, description="how often the page asks for a new snapshot")


class FoxgloveSection(_Model):
    """The live view (`monitor.gateway.foxglove`): the recording's Foxglove channels served over the Foxglove
    WebSocket protocol, read-only; off unless enabled, bound to loopback by default."""

    enabled: bool = False
    host: str = Field("127.0.0.1", description="bind address; 0.0.0.0 exposes the stream to the plant network")
    port: int = Field(8765, ge=0, le=65535, description="TCP port (0: any free port, logged at start)")
    queue_messages: int = Field(1024, ge=1, le=1_000_000, description="messages waiting to be sent to the "
                                "viewers; when full the newest are dropped (counted): ingest never waits")
    client_queue_messages: int = Field(256, ge=1, le=100_000, description="messages buffered per viewer; a "
                                       "slow viewer loses its oldest (foxglove-sdk's message_backlog_size)")
    waveform_max_hz: float = Field(1.0, gt=0, le=1000, description="waveforms sent a second per channel at "
                                   "most (block time; the others are thinned, counted): each took ~0.16 ms from "
                                   "the unpaced ingest (docs/streaming.md, 'Foxglove'); the recording keeps all")


class StateSection(_Model):
    """What the daemon keeps across restarts (`monitor.gateway.statefile`): learned limits, alert states, trends."""

    enabled: bool = Field(True, description="keep the daemon's state in a file and resume it at start-up")
    directory: str | None = Field(None, description="where the state file goes (default: recording.directory; "
                                  "with recording off and no directory, nothing is kept)")
    save_interval_s: float = Field(60.0, ge=1, le=3600, description="how often the state is written when only "
                                   "the trends changed (~270 kB per bearing with a full trend); an alert or a "
                                   "newly learned limit is written at once, and everything at a clean stop")


class GatewayConfig(BaseSettings):
    """The whole configuration of one gateway daemon."""

    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, env_nested_delimiter="__", extra="forbid",
                                      frozen=True)

    gateway: GatewaySection
    transport: TransportSection = Field(default_factory=TransportSection)
    bearings: list[BearingSection] = Field(..., min_length=1)
    windows: WindowsSection = Field(default_factory=WindowsSection)
    recording: RecordingSection = Field(default_factory=RecordingSection)
    alerting: AlertPolicy = Field(default_factory=AlertPolicy)
    limits: LimitsSection = Field(default_factory=LimitsSection)
    logging: LoggingSection = Field(default_factory=LoggingSection)
    live: LivePageSection = Field(default_factory=LivePageSection)
    foxglove: FoxgloveSection = Field(default_factory=FoxgloveSection)
    state: StateSection = Field(default_factory=StateSection)

    @classmethod
    def settings_customise_sources(cls, settings_cls, init_settings: PydanticBaseSettingsSource,
                                   env_settings: PydanticBaseSettingsSource, dotenv_settings, file_secret_settings):
        # The TOML arrives as init kwargs; the environment overrides it (FIELD_NOTES: TOML is not a default
        # source, and the default order would let init win over env).
        return (env_settings, init_settings)

    @model_validator(mode="after")
    def _consistent(self) -> "GatewayConfig":
        from monitor.transports import transport_class

        n_channels = sum(len(b.axes) for b in self.bearings)
        if n_channels > self.limits.max_channels:
            raise ValueError(f"{n_channels} channels configured, limits.max_channels is {self.limits.max_channels}")
        seen: dict[str, str] = {}
        for b in self.bearings:
            name = f"{b.machine}/{b.id}"
            if name in seen:
                raise ValueError(f"bearing {name} is configured twice")
            seen[name] = name
        ids = self.can_ids()
        if len(set(ids.values())) != len(ids):
            raise ValueError("two axes share one CAN id")
        if self.transport.kind == "can" and not ids:
            raise ValueError("transport 'can' needs can_ids on the bearings' axes")
        options = self.transport_options()
        try:
            transport_class(self.transport.kind).Options.model_validate(options)
        except ValidationError as exc:
            first = exc.errors()[0]
            loc = ".".join(str(p) for p in first["loc"])
            msg = first["msg"].removeprefix("Value error, ")
            raise ValueError(f"transport.{self.transport.kind}{'.' + loc if loc else ''}: {msg}") from None
        return self

    def can_ids(self) -> dict[str, int]:
        """Raw key -> CAN data id over all bearings."""
        site = self.gateway.site
        return {keys.raw_key(site, b.machine, b.id, axis): i for b in self.bearings for axis, i in b.can_ids.items()}

    def transport_options(self) -> dict[str, Any]:
        """Options for the ingest transport (`monitor.transports.make_transport`)."""
        opts = dict(getattr(self.transport, self.transport.kind))
        if self.transport.kind == "can":
            opts["ids"] = self.can_ids()
        if self.transport.kind in ("zenoh", "virtual"):
            opts.setdefault("queue_size", self.limits.ingest_queue_messages)
        return opts

    def raw_keys(self) -> dict[str, BearingSection]:
        """Every raw-block key this gateway ingests -> its bearing."""
        return {k: b for b in self.bearings for k in b.raw_keys(self.gateway.site)}

    def recording_metadata(self) -> dict[str, Any]:
        """The metadata record of every MCAP segment: enough for ``diagnose``/``replay`` to need no flags."""
        out = []
        for b in self.bearings:
            g = b.bearing_geometry
            out.append({
                "id": b.id, "machine": b.machine, "site": self.gateway.site, "geometry": b.geometry,
                "geometry_params": g.model_dump(mode="json"), "axes": b.axes,
                "keys": b.raw_keys(self.gateway.site), "fs_hz": b.fs_hz, "units": b.units,
                "speed": b.speed.model_dump(mode="json"),
            })
        return {"bearings": out, "gateway": self.gateway.model_dump(mode="json"),
                "windows": self.windows.model_dump(mode="json"), "alerting": self.alerting.model_dump(mode="json")}


def config_toml(data: dict[str, Any]) -> str:
    """The TOML text of a configuration as a dict (what `load_config` reads back the same): a table per
    section, ``[[bearings]]`` per bearing, nested tables and lists inline; None values are left out (TOML
    has no null). For scripts and tests that start ``bearing-monitor run --config``."""
    import json

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)  # a JSON string is a TOML basic string
        if isinstance(v, float) and not math.isfinite(v):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items() if x is not None) + " }"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    out = []
    for section, body in data.items():
        tables = body if isinstance(body, list) else [body]
        for t in tables:
            out.append(f"[[{section}]]" if isinstance(body, list) else f"[{section}]")
            out += [f"{k} = {value(v)}" for k, v in t.items() if v is not None]
    return "\n".join(out) + "\n"


def format_errors(source: str, exc: ValidationError) -> str:
    """One line per problem: ``<source>: <dotted.key>: <message> (got <value>)``."""
    lines = []
    for err in exc.errors():
        # A key that is not a plain name (spaces, newlines, empty) is shown quoted: the message stays one line.
        loc = ".".join(str(p) if isinstance(p, int) or re.fullmatch(r"[\w.-]+", str(p)) else repr(p)
                       for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        got = err.get("input")
        shown = "" if err["type"] in ("missing",) or isinstance(got, (dict, list)) else f" (got {got!r})"
        lines.append(f"{source}: {loc + ': ' if loc else ''}{msg}{shown}")
    return "; ".join(lines)


def load_config(path: str | os.PathLike | None = None, *, data: dict[str, Any] | None = None,
                environ: dict[str, str] | None = None) -> GatewayConfig:
    """Load and validate the gateway configuration.

    Parameters
    ----------
    path : TOML file (optional when ``data`` is given)
    data : dict, optional
        Configuration as a dict (instead of, or merged over, the file).
    environ : dict, optional
        Environment to take overrides from (default ``os.environ``); keys ``BEARING_MONITOR_A__B``.

    Raises `ConfigError` (an `InputError`: the CLI prints one line and exits 2) naming every bad key.
    """
    source = str(path) if path is not None else "config"
    raw: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        try:
            raw = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{source}: no such file") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{source}: not valid TOML: {exc}") from None
        except UnicodeDecodeError as exc:  # TOML is UTF-8 text
            raise ConfigError(f"{source}: not UTF-8 text (byte {exc.start}): not a TOML file") from None
        except OSError as exc:  # a directory, no permission...
            raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from None
    if data:
        raw = {**raw, **data}
    env = os.environ if environ is None else environ
    sections = set(GatewayConfig.model_fields)
    for name in env:
        if name.startswith(ENV_PREFIX):
            section = name[len(ENV_PREFIX):].split("__")[0].lower()
            if section not in sections:
                raise ConfigError(f"environment {name}: unknown section {section!r} "
                                  f"(sections: {', '.join(sorted(sections))})")
    saved = None
    if environ is not None:  # pydantic-settings reads os.environ: swap in the given one for the call
        saved = {k: v for k, v in os.environ.items() if k.startswith(ENV_PREFIX)}
        for k in saved:
            del os.environ[k]
        os.environ.update({k: v for k, v in env.items() if k.startswith(ENV_PREFIX)})
    try:
        return GatewayConfig(**raw)
    except ValidationError as exc:
        raise ConfigError(format_errors(source, exc)) from None
    except SettingsError as exc:  # an override that is not valid JSON for a list or table
        field = re.search(r'field "([^"]+)"', str(exc))
        name = f"{ENV_PREFIX}{field.group(1).upper()}" if field else f"{ENV_PREFIX}*"
        raise ConfigError(f"environment {name}: not valid JSON for a list or table ({exc.__cause__ or exc})") from None
    finally:
        if saved is not None:
            for k in [k for k in os.environ if k.startswith(ENV_PREFIX)]:
                del os.environ[k]
            os.environ.update(saved)
