"""Collect mode (paper §2.3): record what a training set needs while the user moves the stylus freely.

``hapticalign collect --device URL --duration 120`` records, into one MCAP file with the session
recorder (``hapticalign.recording.writer.SessionRecorder``) and on the daemon's own topics and
schemas (``hapticalign.recording.topics``): the raw stylus states (``/stylus/state``), button
and connection events, the HMD and fingertip samples from zenoh (``/xr/hmd``, ``/xr/fingertip``)
and the ground-truth base pose from the XR app's QR tracking (``<prefix>/xr/ground_truth`` ->
``/xr/ground_truth``; shaped like an HMD sample, T_W_D in the configured world convention). XR
payloads go through the daemon's own validation (``payloads.parse_hmd`` / ``parse_fingertip``);
refused ones are counted, never recorded as data. World quantities are recorded in internal
{W} (metres), times as int64 ns: host CLOCK_MONOTONIC log times, device and source times kept.
The metadata record says ``"mode": "collect"`` so calibration replay refuses such a file and
``hapticalign dataset build --recordings DIR`` (``models/network/mcap_source.py``) takes it.

``hapticalign collect --simulate N`` writes N simulated collections (``physical.simulate_collection``)
through the same recorder and topics instead, for tests and for training from "recordings"
without hardware; ``/sim/truth`` then carries the true T_W_D beside the QR-measured label.
"""
from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from hapticalign.core import StylusState
from hapticalign.daemon import payloads
from hapticalign.daemon.config import DaemonConfig, load_config
from hapticalign.daemon.payloads import PayloadError
from hapticalign.daemon.streams import DeviceClock
from hapticalign.errors import ConfigError
from hapticalign.recording.metadata import session_metadata
from hapticalign.recording.topics import TOPICS, button_json, connection_json, state_json
from hapticalign.recording.writer import SessionRecorder

log = logging.getLogger("hapticalign.collect")
MODE = "collect"


class Collector:
    """Device reader + zenoh subscribers -> one collect-mode MCAP file. ``start()``, ``stop()`` (idempotent).

    ``reader`` (add_listener/start/stop) and ``zenoh_conf`` may be injected like the daemon's.
    """

    def __init__(self, cfg: DaemonConfig, path: str | Path, *, reader=None, zenoh_conf=None):
        self.cfg = cfg
        self.path = Path(path)
        self._reader = reader
        self._zconf = zenoh_conf
        self._zs = None
        self._decls: list = []
        self._rec: SessionRecorder | None = None
        self._lock = threading.Lock()
        self.counts = {"stylus": 0, "buttons": 0, "hmd": 0, "fingertip": 0, "ground_truth": 0, "malformed": 0}
        self.last_error: str | None = None
        self._stopped = False
        self._clock = DeviceClock()   # press_time_ns as the daemon records it: the device time on the host clock

    def start(self) -> "Collector":
        import zenoh

        from hapticalign.zenoh_config import build_config

        if self._reader is None:
            if not self.cfg.device.url:
                raise ConfigError("device.url: not set; give --device URL or [device] url in the config file")
            self._reader = self.cfg.device.make_reader()
        self._rec = SessionRecorder(self.path, session_metadata(self.cfg, mode=MODE), flush_interval_s=self.cfg.recording.flush_interval_s)
        conf = self._zconf if self._zconf is not None else build_config(
            self.cfg.zenoh.config_file or None, self.cfg.zenoh.connect, self.cfg.zenoh.listen, self.cfg.zenoh.mode)
        try:
            self._zs = zenoh.open(conf)
        except Exception as exc:
            self._rec.close()
            raise ConfigError(f"zenoh: cannot open a session with this configuration: {exc}") from None
        p = self.cfg.prefix
        self._decls = [
            self._zs.declare_subscriber(f"{p}/xr/hmd", lambda s: self._on_xr(s, "/xr/hmd", payloads.parse_hmd, "hmd")),
            self._zs.declare_subscriber(f"{p}/xr/fingertip", lambda s: self._on_xr(s, "/xr/fingertip", payloads.parse_fingertip, "fingertip")),
            self._zs.declare_subscriber(f"{p}/xr/ground_truth", lambda s: self._on_xr(s, "/xr/ground_truth", payloads.parse_hmd, "ground_truth")),
        ]
        self._reader.add_listener(self._on_device)
        self._reader.start()
        log.info("collecting to %s (station %s)", self.path, self.cfg.station)
        return self

    def _write(self, topic: str, msg: dict, t_ns: int) -> None:
        try:
            self._rec.write(topic, msg, int(t_ns), schema=TOPICS[topic])
        except Exception as exc:  # a failing disk must not kill the reader thread
            self.last_error = f"{topic}: {exc}"

    def _on_device(self, ev) -> None:
        try:
            if isinstance(ev, StylusState):
                self.counts["stylus"] += 1
                self._clock.observe(ev.device_time_ns, ev.host_time_ns)
                self._write("/stylus/state", state_json(ev), ev.host_time_ns)
            elif hasattr(ev, "button"):
                self.counts["buttons"] += 1
                t = self._clock.to_host(ev.device_time_ns, ev.host_time_ns)
                self._write("/stylus/button", button_json(ev, t), t)
            elif hasattr(ev, "connected"):
                t = int(getattr(ev, "host_time_ns", time.monotonic_ns()))
                if ev.connected:
                    self._clock.reset()
                self._write("/device/connection", connection_json(ev.connected, getattr(ev, "url", ""),
                                                                  getattr(ev, "reason", ""), t), t)
        except Exception as exc:
            self.last_error = f"device event: {exc}"

    def _on_xr(self, sample, topic: str, parse, name: str) -> None:
        now = time.monotonic_ns()
        try:
            ws = parse(sample.payload.to_bytes(), convention=self.cfg.xr.world_convention, host_time_ns=now,
                       max_bytes=self.cfg.xr.max_payload_bytes)
        except PayloadError as err:
            self.counts["malformed"] += 1
            self.last_error = f"{sample.key_expr}: {err.reason}: {err}"
            return
        except Exception as exc:
            self.last_error = f"{sample.key_expr}: {exc}"
            return
        self.counts[name] += 1
        self._write(topic, ws.to_json(), now)

    def stop(self) -> None:
        if self._stopped:
            return
        self._stopped = True
        if self._reader is not None:
            try:
                self._reader.stop()
            except Exception:
                log.exception("device reader stop failed")
        for d in self._decls:
            try:
                d.undeclare()
            except Exception:
                pass
        if self._zs is not None:
            self._zs.close()
        if self._rec is not None:
            self._rec.close()

    def __enter__(self) -> "Collector":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def write_collection(path: str | Path, col, *, metadata: dict | None = None, t0_ns: int = 1_000_000_000) -> Path:
    """Write a ``physical.Collection`` as a collect-mode recording, through the same recorder and topics.

    Every stream is stamped at the collection's sample times (+ ``t0_ns``) on one clock, as if
    each device's clock were the host's; the QR-measured T_W_D goes on ``/xr/ground_truth``
    (the label), the true one on ``/sim/truth``.
    """
    cfg = DaemonConfig()
    meta = session_metadata(cfg, mode=MODE, simulated=True, **(metadata or {}))
    times = np.asarray(col.time_ns, dtype=np.int64) + int(t0_ns)
    with SessionRecorder(Path(path), meta, flush_interval_s=1.0) as rec:
        for name, pose in (("/xr/ground_truth", col.truth_qr), ("/sim/truth", col.truth)):
            q = pose.quat_xyzw
            rec.write(name, {"source_time_ns": int(times[0]), "host_time_ns": int(times[0]),
                             "position": pose.translation.tolist(), "orientation": q.tolist(), "tracked": True},
                      int(times[0]), schema=TOPICS[name])
        for i, t in enumerate(times):
            t = int(t)
            rec.write("/stylus/state", {"device_time_ns": t, "host_time_ns": t, "position": col.pen_position_D[i].tolist(),
                                        "orientation": col.pen_quat_D[i].tolist(), "buttons": 0, "flags": 0, "sequence": i},
                      t, schema=TOPICS["/stylus/state"])
            rec.write("/xr/hmd", {"source_time_ns": t, "host_time_ns": t, "position": col.hmd_W[i].tolist(),
                                  "orientation": col.hmd_quat_W[i].tolist(), "tracked": True, "seq": i},
                      t, schema=TOPICS["/xr/hmd"])
            if col.tracked[i]:
                tip = {"source_time_ns": t, "host_time_ns": t, "position": col.fingertip_W[i].tolist(),
                       "orientation": col.fingertip_quat_W[i].tolist(), "tracked": True, "confidence": 1.0, "seq": i}
            else:
                tip = {"source_time_ns": t, "host_time_ns": t, "position": [0.0, 0.0, 0.0], "tracked": False,
                       "confidence": 0.0, "seq": i}
            rec.write("/xr/fingertip", tip, t, schema=TOPICS["/xr/fingertip"])
    return Path(path)


def simulate_recordings(out_dir: str | Path, n: int, *, seed: int = 0, duration_s: float = 60.0, profile: str = "desk") -> list[Path]:
    """N simulated collections (the dataset builder's simulator source, same seed) as recordings in ``out_dir``."""
    from hapticalign.sim_devices.training_data import SimulatorSource

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for g, col in SimulatorSource(profile=profile, groups=n, seed=seed, duration_s=duration_s).collections():
        paths.append(write_collection(out / f"collect-sim-{seed}-{g:03d}.mcap", col,
                                      metadata={"group": g, "profile": profile, "seed": seed}))
    return paths


# --- `hapticalign collect` -----------------------------------------------------------------------


def add_arguments(parser) -> None:
    parser.add_argument("--config", metavar="FILE", help="the daemon's TOML configuration (device, zenoh, xr sections)")
    parser.add_argument("--device", metavar="URL", help="stylus device URL (device.url)")
    parser.add_argument("--station", metavar="S", help="station name: keys hapticalign/<S>/...")
    parser.add_argument("--connect", metavar="E", action="append", help="zenoh endpoint to connect to (repeatable)")
    parser.add_argument("--listen", metavar="E", action="append", help="zenoh endpoint to listen on (repeatable)")
    parser.add_argument("--convention", choices=("openxr", "unity", "internal"), help="world convention on zenoh")
    parser.add_argument("--out", metavar="PATH", default=None,
                        help="the recording (.mcap) or, with --simulate, a directory (default: records/collect-<time>.mcap)")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds (default: at SIGTERM/SIGINT)")
    parser.add_argument("--simulate", type=int, default=None, metavar="N", help="write N simulated collection recordings instead")
    parser.add_argument("--seed", type=int, default=0, help="--simulate: seed (as `dataset build --seed`)")
    parser.add_argument("--profile", choices=("desk", "paper"), default="desk", help="--simulate: placement profile")


def run(args) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if args.simulate is not None:
        if args.simulate < 1:
            raise ConfigError(f"--simulate: {args.simulate} recordings is impossible; give at least 1")
        paths = simulate_recordings(args.out or "records", args.simulate, seed=args.seed,
                                    duration_s=args.duration or 60.0, profile=args.profile)
        for p in paths:
            print(p)
        return 0
    flags: dict = {}
    for section, key, value in (("device", "url", args.device), ("zenoh", "connect", args.connect),
                                ("zenoh", "listen", args.listen), ("xr", "world_convention", args.convention)):
        if value is not None:
            flags.setdefault(section, {})[key] = value
    if args.station:
        flags["station"] = args.station
    cfg = load_config(args.config, flags=flags)
    path = Path(args.out or Path(cfg.recording.dir) / f"collect-{cfg.station}-{time.strftime('%Y%m%dT%H%M%S')}.mcap")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    col = Collector(cfg, path).start()
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop.wait(0.5):
            if deadline is not None and time.monotonic() >= deadline:
                break
    finally:
        col.stop()
    print(f"{path}: {col.counts}" + (f"; last error: {col.last_error}" if col.last_error else ""))
    return 0
