"""The daemon's configuration: one TOML file, then environment variables, then command-line flags.

Precedence (later wins): built-in defaults < TOML file < ``HAPTICALIGN_<SECTION>_<KEY>`` environment
variables < flags. The file is ``--config FILE``, else ``$HAPTICALIGN_CONFIG``, else
``/etc/hapticalign/hapticalign.toml`` when it exists. Every setting, its unit and its default are
documented once, here, in the dataclass field metadata (``hapticalign daemon --print-config``
prints the effective configuration). An unknown key, a value of the wrong type or an impossible
value raises ConfigError naming the key, before anything starts.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import os
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

from hapticalign.conventions import WORLD_CONVENTIONS
from hapticalign.drivers import DeviceReader
from hapticalign.drivers.reader_process import ProcessReader
from hapticalign.drivers.url import check_url
from hapticalign.errors import ConfigError

DEFAULT_CONFIG_PATH = Path("/etc/hapticalign/hapticalign.toml")
ENV_PREFIX = "HAPTICALIGN_"


def _opt(default, doc: str, *, lo=None, hi=None, choices=None, lo_open=False):
    meta = {"doc": doc, "lo": lo, "hi": hi, "choices": choices, "lo_open": lo_open}
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class DeviceConfig:
    url: str = _opt("", "stylus device URL for hapticalign.drivers.open_device (e.g. a serial port or pty path); required")
    debounce_ms: float = _opt(10.0, "button debounce (ms)", lo=0.0, hi=1000.0)
    ring_seconds: float = _opt(10.0, "how much stylus history the daemon keeps for captures (s)", lo=1.0, hi=600.0)
    read_period_ms: float = _opt(4.0, "serial/pty ports: read every this many ms, taking every frame buffered (fewer wake-ups: less CPU, frames up to this much later); 0: a wake-up per frame; a ?read_period_ms= in the URL wins", lo=0.0, hi=50.0)
    reader_process: bool = _opt(True, "read the device in a process of its own (drivers.reader_process), so a busy daemon never makes the device drop frames; false: a thread of the daemon")

    def make_reader(self):
        """The device reader these settings describe (not started)."""
        options = {"debounce_ms": self.debounce_ms, "reconnect_backoff": (0.1, 2.0),
                   "open_options": {"read_period_ms": self.read_period_ms}}
        if self.reader_process:
            return ProcessReader(self.url, **options)
        # no ring in the reader: the daemon files every state in its own history (ring_seconds long)
        return DeviceReader(self.url, ring_seconds=0, **options)


@dataclass
class ZenohConfig:
    config_file: str = _opt("", "zenoh config file (JSON5, zenoh's own format); empty: loopback-only peer")
    mode: str = _opt("peer", "zenoh mode", choices=("peer", "client", "router"))
    connect: list = _opt([], "zenoh endpoints to connect to, e.g. tcp/127.0.0.1:7447")
    listen: list = _opt([], "zenoh endpoints to listen on; empty and no config file: tcp/127.0.0.1:0 (loopback only)")
    insecure: bool = _opt(False, "start even though zenoh has no authentication (no keys, no mutual TLS), so that any local process can command the station and feed its streams: development and the demo only; off, such a daemon refuses to start")


@dataclass
class XrConfig:
    world_convention: str = _opt("openxr", "axes of every world quantity on zenoh", choices=tuple(c for c in WORLD_CONVENTIONS if c != "internal") + ("internal",))
    clock: str = _opt("estimate", "source clock of t_ns: 'estimate' (offset to host learned from arrivals) or 'host' (already host CLOCK_MONOTONIC)", choices=("estimate", "host"))
    hand_lag_ms: float = _opt(40.0, "hand tracking lag: the fingertip sample showing the hand at a press is stamped this much later (ms)", lo=0.0, hi=1000.0)
    hmd_lag_ms: float = _opt(0.0, "the same for the HMD pose (ms)", lo=0.0, hi=1000.0)
    max_payload_bytes: int = _opt(16384, "larger zenoh payloads are rejected unread (bytes)", lo=256, hi=16 * 1024 * 1024)
    min_confidence: float = _opt(0.5, "fingertip samples below this confidence count as untracked", lo=0.0, hi=1.0)
    buffer_seconds: float = _opt(10.0, "HMD / fingertip history kept for alignment and pre-roll (s)", lo=1.0, hi=600.0)


@dataclass
class CaptureConfig:
    align: str = _opt("before", "which samples stand for the fingertip at a press: 'centred' = those showing the hand around "
                      "the press (waits ≈ hand_lag + window/2 after it); 'before' = those stamped in the window before the "
                      "press, paired with the stylus hand_lag before their median stamp, the stylus still for hand_lag + "
                      "window before the press (no wait after it)",
                      choices=("centred", "before"))
    window_ms: float = _opt(100.0, "length of the fingertip / HMD median window (ms): before the press, or around press + lag (align)", lo=1.0, hi=2000.0)
    stale_ms: float = _opt(150.0, "no fingertip / HMD sample this close to the press time: stale, rejected (ms)", lo=1.0, hi=10000.0)
    max_wait_ms: float = _opt(1000.0, "longest wait for the samples after the window before judging them stale (ms)", lo=0.0, hi=10000.0)
    max_speed_m_s: float = _opt(0.05, "stylus faster than this around the press: rejected as moving (m/s)", lo=0.0, lo_open=True)
    speed_window_ms: float = _opt(100.0, "stylus speed is checked at least this long before the press, and after it with align = centred (ms)", lo=1.0, hi=5000.0)
    min_separation_m: float = _opt(0.032, "fingertip closer than this to an accepted press: rejected (m; paper §3.4: 3.2 cm)", lo=0.0, hi=1.0)
    speculate: bool = _opt(True, "align = before: capture and estimate a press at the button's first edge, while the debounce still "
                                 "confirms it; the result is used only if the confirmed press captures the same (pose sooner by about the debounce)")
    speculate_wait_ms: float = _opt(5.0, "speculate: how long the edge's capture may wait for XR samples stamped before the press "
                                         "still in flight (ms); one that comes later means estimating again; 0: capture at once", lo=0.0, hi=100.0)


@dataclass
class SessionConfig:
    method: str = _opt("geometric", "estimator name for hapticalign.models.estimators.get_estimator")
    tracker: str = _opt("hand-tracking", "tracker model of the fingertip error for geometric and deterministic: 'hand-tracking' "
                                         "(published headset figures: 5 mm session bias, 10 mm field) or 'white' (no systematic "
                                         "error); no session can measure the bias, so σ takes it from here (docs/estimators.md)",
                        choices=("hand-tracking", "white"))
    min_presses: int = _opt(6, "estimate from this many accepted presses on (a 6-DOF pose needs 6)", lo=6, hi=100)
    finish_count: int = _opt(9, "finish the session at this many accepted presses", lo=6, hi=100)
    sigma_target_mm: float = _opt(0.0, "finish as soon as every per-axis position σ is below this (mm); 0: off", lo=0.0, hi=1000.0)
    auto_start: bool = _opt(True, "a button-1 press while idle starts a session")
    cancel_hold_s: float = _opt(1.5, "button 2 held at least this long cancels the session (s)", lo=0.1, hi=30.0)
    depth_spread_target_m: float = _opt(0.08, "guidance: wanted spread of presses along {D} z, the depth (m; paper §4)", lo=0.0, hi=1.0)
    roll_spread_target_deg: float = _opt(60.0, "guidance: wanted spread of stylus roll between presses (deg; paper §4)", lo=0.0, hi=360.0)
    user: str = _opt("", "user id of the sessions when the start command names none (stored with the calibration, and the grip profile's key); empty: none")
    check_presses: bool = _opt(True, "after a calibration, a button-1 press outside a session is a check press for the drift watch, not a new session (until the watch raises its alarm or the pose is stale)")
    state_dir: str = _opt("", "where the last calibration and the grip profiles are stored; empty: $STATE_DIRECTORY (systemd StateDirectory=), else recording.dir")


@dataclass
class DriftConfig:
    refine: bool = _opt(True, "check presses the drift watch finds consistent refine the pose as further presses of its session, once confirm_checks later ones came with no alarm; the watch keeps the session's own pose as its reference (docs/daemon.md)")
    confirm_checks: int = _opt(4, "refine: a check press is folded into the pose once this many later check presses came with no alarm (4: as many as the watch needs after a move before it can test it)", lo=0, hi=100)
    jitter_across_mm: float = _opt(0.8, "drift watch's tracker model: a press's fingertip jitter across the view ray (mm, 1σ)", lo=0.0, hi=100.0)
    jitter_along_mm: float = _opt(1.0, "drift watch's tracker model: the same along the view ray (mm, 1σ)", lo=0.0, hi=100.0)
    grip_jitter_mm: float = _opt(1.5, "drift watch's tracker model: how much the fingertip moves on the stylus between presses, per axis (mm, 1σ)", lo=0.0, hi=100.0)
    bias_mm: float = _opt(6.0, "drift watch's tracker model: the hand tracker's bias shared by the presses of one use, per axis (mm, 1σ)", lo=0.0, hi=1000.0)
    field_rms_mm: float = _opt(10.0, "drift watch's tracker model: the tracker's smooth error field over the workspace, as a vector (mm RMS; per axis this / √3)", lo=0.0, hi=1000.0)
    field_length_min_m: float = _opt(0.1, "drift watch's tracker model: the field's correlation length, shortest (m)", lo=0.0, hi=10.0, lo_open=True)
    field_length_max_m: float = _opt(0.15, "drift watch's tracker model: the field's correlation length, longest (m; >= field_length_min_m)", lo=0.0, hi=10.0, lo_open=True)


@dataclass
class PublishConfig:
    stylus_rate_hz: float = _opt(100.0, "rate of <prefix>/stylus once calibrated (Hz)", lo=1.0, hi=1000.0)
    status_interval_s: float = _opt(1.0, "status is published on every change and at least this often (s)", lo=0.05, hi=60.0)


@dataclass
class RecordingConfig:
    enabled: bool = _opt(True, "record every session to MCAP")
    dir: str = _opt("records", "records directory (one MCAP file per calibration session)")
    pre_roll_s: float = _opt(5.0, "stream history written before the session's first message (s)", lo=0.0, hi=60.0)
    flush_interval_s: float = _opt(1.0, "MCAP chunks are flushed at least this often (s)", lo=0.05, hi=1.0)
    keep_days: float = _opt(0.0, "retention: remove the daemon's recordings older than this (days); never the live calibration's session or its check recordings; 0: keep all", lo=0.0, hi=36500.0)
    keep_max_bytes: int = _opt(0, "retention: beyond this many bytes of the daemon's recordings, remove the oldest (bytes); never the live calibration's; 0: no limit", lo=0, hi=2**62)
    warn_free_mb: float = _opt(1024.0, "status warns when the records directory's filesystem has less free space than this (MB)", lo=0.0, hi=1e9)


@dataclass
class FoxgloveConfig:
    listen: str = _opt("", "live Foxglove view: HOST:PORT for the foxglove-sdk WebSocket server serving what each session's MCAP gets, e.g. 127.0.0.1:8765 (needs hapticalign[foxglove]); empty: off")


@dataclass
class GatewayConfig:
    listen: str = _opt("127.0.0.1:8780", "`hapticalign gateway ws`: HOST:PORT of the WebSocket gateway for XR apps without zenoh (docs/clients.md); beyond loopback a token is required")
    token_file: str = _opt("", "a file whose first line is the token every client must send (?token= or Authorization: Bearer); required unless listen is loopback. A file, never the token itself: the configuration is recorded in every session's MCAP")
    rate_hz: float = _opt(300.0, "frames a connection may send per second on average (HMD 60-90 Hz + fingertip 30-90 Hz fit)", lo=1.0, hi=100000.0)
    burst: int = _opt(300, "frames a connection may send at once above rate_hz", lo=1, hi=100000)
    flood_close_after: int = _opt(1000, "a connection that had this many frames refused by the rate limit is closed (1008)", lo=1, hi=10**9)
    max_queue_bytes: int = _opt(1 << 20, "frames waiting to go out to one connection; more and it is closed as a slow reader (1008, bytes)", lo=1024, hi=1 << 30)
    max_queries: int = _opt(8, "queries (get, commands) one connection may have in flight at once", lo=1, hi=1000)
    send_buffer_bytes: int = _opt(65536, "the socket send buffer of each connection (bytes; bounds what the kernel holds for a slow reader)", lo=4096, hi=1 << 26)


@dataclass
class DaemonConfig:
    station: str = _opt("default", "station name: zenoh key prefix hapticalign/<station>")
    device: DeviceConfig = field(default_factory=DeviceConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    xr: XrConfig = field(default_factory=XrConfig)
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    session: SessionConfig = field(default_factory=SessionConfig)
    drift: DriftConfig = field(default_factory=DriftConfig)
    publish: PublishConfig = field(default_factory=PublishConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    foxglove: FoxgloveConfig = field(default_factory=FoxgloveConfig)
    gateway: GatewayConfig = field(default_factory=GatewayConfig)

    @property
    def prefix(self) -> str:
        return f"hapticalign/{self.station}"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _coerce(key: str, value, ftype, meta: dict, *, from_text: bool):
    """Check (and, for env/flag text, convert) one value; ConfigError names the key."""
    if from_text and isinstance(value, str):
        text = value.strip()
        try:
            if ftype is bool:
                if text.lower() in ("1", "true", "yes", "on"):
                    value = True
                elif text.lower() in ("0", "false", "no", "off"):
                    value = False
                else:
                    raise ValueError
            elif ftype is int:
                value = int(text)
            elif ftype is float:
                value = float(text)
            elif ftype is list:
                value = [s.strip() for s in text.split(",") if s.strip()]
        except ValueError:
            raise ConfigError(f"{key}: {value!r} is not a {ftype.__name__}") from None
    if ftype is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
    elif ftype is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
    elif ftype is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
    elif ftype is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
    elif ftype is list:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{key}: expected a list of strings, got {value!r}")
        value = list(value)
    lo, hi, choices = meta.get("lo"), meta.get("hi"), meta.get("choices")
    if lo is not None and (value <= lo if meta.get("lo_open") else value < lo):
        raise ConfigError(f"{key}: {value!r} is impossible; must be {'>' if meta.get('lo_open') else '>='} {lo}")
    if hi is not None and value > hi:
        raise ConfigError(f"{key}: {value!r} is impossible; must be <= {hi}")
    if choices is not None and value not in choices:
        raise ConfigError(f"{key}: {value!r} is not one of {', '.join(choices)}")
    return value


def _fields(cls) -> dict[str, tuple[type, dict]]:
    hints = typing.get_type_hints(cls)
    return {f.name: (hints[f.name], dict(f.metadata)) for f in dataclasses.fields(cls)}


def _nearest(key, valid) -> str:
    """" (did you mean 'x'?)" for the valid key nearest to a misspelt ``key``, else ""."""
    near = difflib.get_close_matches(str(key), list(valid), n=1, cutoff=0.6)
    return f" (did you mean {near[0]!r}?)" if near else ""


def apply_overrides(cfg: DaemonConfig, values: dict, *, source: str, from_text: bool = False) -> None:
    """Apply ``{"station": ..., "xr": {"hand_lag_ms": ...}}`` onto cfg, validating every key."""
    if not isinstance(values, dict):
        raise ConfigError(f"{source}: expected a table of settings")
    top = _fields(DaemonConfig)
    for name, value in values.items():
        if name not in top:
            raise ConfigError(f"{source}: unknown key {name!r}{_nearest(name, top)} (known: {', '.join(top)})")
        ftype, meta = top[name]
        if dataclasses.is_dataclass(ftype):
            if not isinstance(value, dict):
                raise ConfigError(f"{name}: expected a table [{name}], got {value!r}")
            sub = getattr(cfg, name)
            known = _fields(ftype)
            for key, v in value.items():
                if key not in known:
                    raise ConfigError(f"{source}: unknown key {name}.{key}{_nearest(key, known)} "
                                      f"(known in [{name}]: {', '.join(known)})")
                st, smeta = known[key]
                value_ok = _coerce(f"{name}.{key}", v, st, smeta, from_text=from_text)
                if (name, key) == ("device", "url") and value_ok:
                    # a URL that can never open is a configuration error, not a device to wait for
                    check_url(value_ok)
                setattr(sub, key, value_ok)
        else:
            setattr(cfg, name, _coerce(name, value, ftype, meta, from_text=from_text))


def env_overrides(environ: dict | None = None) -> dict:
    """``HAPTICALIGN_XR_HAND_LAG_MS=30`` -> ``{"xr": {"hand_lag_ms": "30"}}``; unknown names are errors."""
    environ = os.environ if environ is None else environ
    out: dict = {}
    top = _fields(DaemonConfig)
    sections = {n for n, (t, _) in top.items() if dataclasses.is_dataclass(t)}
    for var, text in environ.items():
        if not var.startswith(ENV_PREFIX) or var == ENV_PREFIX + "CONFIG":
            continue
        rest = var[len(ENV_PREFIX):].lower()
        section = next((s for s in sorted(sections, key=len, reverse=True) if rest.startswith(s + "_")), None)
        if section is not None:
            key = rest[len(section) + 1:]
            if key not in _fields(top[section][0]):
                raise ConfigError(f"environment variable {var}: no such setting {section}.{key}")
            out.setdefault(section, {})[key] = text
        elif rest in top:
            out[rest] = text
        else:
            raise ConfigError(f"environment variable {var}: no such setting")
    return out


def cross_field_errors(cfg: DaemonConfig) -> list[str]:
    """What no single key can make wrong, every one of them (empty when the whole is consistent)."""
    out = []
    if cfg.session.finish_count < cfg.session.min_presses:
        out.append(f"session.finish_count: {cfg.session.finish_count} is impossible; must be >= session.min_presses "
                   f"({cfg.session.min_presses})")
    d = cfg.drift
    if d.field_length_max_m < d.field_length_min_m:
        out.append(f"drift.field_length_max_m: {d.field_length_max_m!r} is impossible; must be >= "
                   f"drift.field_length_min_m ({d.field_length_min_m!r})")
    if d.jitter_across_mm + d.jitter_along_mm + d.grip_jitter_mm <= 0:
        out.append("drift.jitter_across_mm, drift.jitter_along_mm, drift.grip_jitter_mm: all 0 is impossible; "
                   "the drift watch needs some error new at each press")
    if not cfg.station or any(c in cfg.station for c in "/*$?# "):
        out.append(f"station: {cfg.station!r} is not a single zenoh key chunk (no / * $ ? # or spaces)")
    return out


def check(cfg: DaemonConfig) -> DaemonConfig:
    """Cross-field checks that no single key can make: ConfigError with the first that fails."""
    errors = cross_field_errors(cfg)
    if errors:
        raise ConfigError(errors[0])
    return cfg


def _read_toml(p: Path) -> dict:
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {p}: not found") from None
    except OSError as exc:
        raise ConfigError(f"config file {p}: cannot be read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {p}: not valid TOML: {exc}") from None


def every_error(path: str | os.PathLike, *, environ: dict | None = None) -> tuple[DaemonConfig, list[str]]:
    """(the configuration with every good setting applied, every error in it) for ``config check``:
    each key of the file and each environment variable is applied on its own, so one bad key does
    not hide the next; then the cross-field checks. A file that is not TOML is one error."""
    environ = os.environ if environ is None else environ
    cfg, errors = DaemonConfig(), []
    p = Path(path)
    data = _read_toml(p)

    def one(values: dict, source: str, from_text: bool, prefix: str = "") -> None:
        try:
            apply_overrides(cfg, values, source=source, from_text=from_text)
        except ConfigError as exc:
            errors.append(f"{prefix}{exc}")

    for name, value in data.items():
        if isinstance(value, dict) and name in _fields(DaemonConfig):
            for key, v in value.items():
                one({name: {key: v}}, str(p), False)
        else:
            one({name: value}, str(p), False)
    for var, text in environ.items():
        if not var.startswith(ENV_PREFIX) or var == ENV_PREFIX + "CONFIG":
            continue
        try:
            values = env_overrides({var: text})
        except ConfigError as exc:
            errors.append(str(exc))
            continue
        one(values, "environment", True, f"environment variable {var}: ")
    errors += cross_field_errors(cfg)   # on the good settings: a bad key keeps its default
    return cfg, errors


def load_config(path: str | os.PathLike | None = None, *, environ: dict | None = None, flags: dict | None = None) -> DaemonConfig:
    """The effective configuration: defaults < file < environment < flags (``{"device": {"url": ...}}``)."""
    environ = os.environ if environ is None else environ
    cfg = DaemonConfig()
    if path is None and environ.get(ENV_PREFIX + "CONFIG"):
        path = environ[ENV_PREFIX + "CONFIG"]
    if path is None and DEFAULT_CONFIG_PATH.is_file():
        path = DEFAULT_CONFIG_PATH
    if path is not None:
        p = Path(path)
        apply_overrides(cfg, _read_toml(p), source=str(p))
    for name, value in env_overrides(environ).items():
        items = value.items() if isinstance(value, dict) else [(None, value)]
        for key, text in items:
            var = ENV_PREFIX + (name if key is None else f"{name}_{key}").upper()
            try:
                apply_overrides(cfg, {name: text} if key is None else {name: {key: text}}, source="environment", from_text=True)
            except ConfigError as exc:
                raise ConfigError(f"environment variable {var}: {exc}") from None
    if flags:
        apply_overrides(cfg, flags, source="command line")
    return check(cfg)


def describe() -> list[tuple[str, object, str]]:
    """(key, default, doc) for every setting, in file order: the one place settings are documented."""
    rows = []
    for name, (ftype, meta) in _fields(DaemonConfig).items():
        if dataclasses.is_dataclass(ftype):
            for key, (_, smeta) in _fields(ftype).items():
                rows.append((f"{name}.{key}", getattr(ftype(), key), smeta["doc"]))
        else:
            rows.append((name, getattr(DaemonConfig(), name), meta["doc"]))
    return rows


def to_toml(cfg: DaemonConfig) -> str:
    """The configuration as TOML (what ``--print-config`` shows), with each key's doc as a comment."""
    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return repr(v)

    lines = []
    sections = []
    for name, (ftype, meta) in _fields(DaemonConfig).items():
        if dataclasses.is_dataclass(ftype):
            sections.append((name, ftype))
        else:
            lines.append(f"# {meta['doc']}\n{name} = {fmt(getattr(cfg, name))}")
    for name, ftype in sections:
        lines.append(f"\n[{name}]")
        for key, (_, smeta) in _fields(ftype).items():
            lines.append(f"# {smeta['doc']}\n{key} = {fmt(getattr(getattr(cfg, name), key))}")
    return "\n".join(lines) + "\n"
