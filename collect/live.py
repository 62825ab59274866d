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

``hapticalign collect --simulate N`` writes N simulated collections instead (``collect.simulated``);
``/sim/truth`` then carries the true T_W_D beside the QR-measured label.
"""
from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import zenoh

from hapticalign.core import StylusState
from hapticalign.daemon.wire import payloads
from hapticalign.daemon.wire.config import DaemonConfig
from hapticalign.daemon.wire.payloads import PayloadError
from hapticalign.daemon.core.streams import DeviceClock
from hapticalign.errors import ConfigError
from hapticalign.recording.metadata import session_metadata
from hapticalign.recording.topics import TOPICS, button_json, connection_json, state_json
from hapticalign.recording.writer import SessionRecorder
from hapticalign.zenoh_config import build_config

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
